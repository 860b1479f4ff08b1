"""The attack table: three honest robots beside one rogue peer, every attack of
``swarm.exchange.rogue`` at 1x and 10x an honest robot's share rate, on two reference maps,
each run set beside the same seed without the rogue.

    .venv/bin/python benchmarks/attacks.py [--maps islands,bands] [--seed 1] [--time-limit 400]
        [--rates 1,10] [--attacks passable,walls,...] [--out runs/attacks] [--config FILE]
        [--outside]

Per run: each honest robot's last-goal time and final belief accuracy (with the rogue / without),
the largest change over the three, with its sign (target: time within 10%, accuracy within 2
points), the trees the honest robots took in from the rogue and adopted, and the drop counters
against what the rogue sent that every receiver must drop. Forging attacks stop 10 sim seconds
before the first honest robot's last goal without the rogue, so that every one of their
messages is in the robots' last counters; lies go on to the end. The rogue keeps the lockstep as
a member (``swarm.exchange.rogue --member``), so that every run of the table depends on its seed
only; with ``--outside`` it sends when its wall clock lets it, and a lie that gets in gets in
differently run for run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm import attack  # noqa: E402
from swarm.exchange.rogue import ATTACKS, LIES  # noqa: E402


def row(name: str, rate: float, honest: list[dict], attacked: list[dict], rogue: dict | None
        ) -> str:  # fmt: skip
    change = attack.compare(honest, attacked)
    times = " / ".join(f"{a['last_goal']:.1f} ({h['last_goal']:.1f})"
                       for h, a in zip(honest, attacked, strict=True))  # fmt: skip
    accuracy = " / ".join(f"{a['accuracy']:.3f} ({h['accuracy']:.3f})"
                          for h, a in zip(honest, attacked, strict=True))  # fmt: skip
    taken = "/".join(f"{a['rogue_adopted']} of {a['rogue_received']}" for a in attacked)
    auth = "/".join(str(a["dropped_auth"]) for a in attacked)
    replay = "/".join(str(a["dropped_replay"]) for a in attacked)
    sent = f"{rogue['auth']} / {rogue['replay']}" if rogue and "auth" in rogue else "-"
    ok = "yes" if abs(change["time"]) <= 0.10 and abs(change["accuracy_points"]) <= 2.0 else "NO"
    return (f"| {name} | {rate:g}x | {times} | {accuracy} | {change['time']:+.1%} | "
            f"{change['accuracy_points']:+.2f} | {ok} | {taken} | {auth} | {replay} | {sent} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", default="islands,bands")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--time-limit", type=float, default=400.0)
    parser.add_argument("--rates", default="1,10")
    parser.add_argument("--attacks", default=",".join(a for a in ATTACKS if a != "all"))
    parser.add_argument("--out", default="runs/attacks")
    parser.add_argument("--config", type=Path, help="TOML config for the honest robots")
    parser.add_argument("--outside", action="store_true",
                        help="the rogue stays outside the lockstep (runs vary with the wall clock)")
    args = parser.parse_args()
    out, limit = Path(args.out), args.time_limit
    rates = [float(r) for r in args.rates.split(",")]
    print("| attack | rate | honest last goal, s: with rogue (without), robot 0 / 1 / 2 | "
          "final belief accuracy | worst time change | worst accuracy change (points) | "
          "within 10% and 2 points | rogue trees adopted of taken in | dropped_auth | "
          "dropped_replay | rogue sent to be dropped (auth / replay) |")
    print("|" + "---|" * 11)
    for map_name in args.maps.split(","):
        started = time.monotonic()
        base = attack.run(out / f"{map_name}-none", map_name, args.seed, limit,
                          config=args.config)
        honest = attack.summary(base, limit)
        until = min(h["last_goal"] for h in honest) - 10.0
        print(f"| **{map_name}, seed {args.seed}, no rogue** | | "
              + " / ".join(f"{h['last_goal']:.1f}" for h in honest) + " | "
              + " / ".join(f"{h['accuracy']:.3f}" for h in honest) + " | | | | | "
              + "/".join(str(h["dropped_auth"]) for h in honest) + " | "
              + "/".join(str(h["dropped_replay"]) for h in honest) + " | |", flush=True)
        for name in args.attacks.split(","):
            for rate in rates:
                result = attack.run(out / f"{map_name}-{name}-{rate:g}", map_name, args.seed,
                                    limit, name, rate,
                                    until=float("inf") if name in LIES else until,
                                    config=args.config, member=not args.outside)  # fmt: skip
                print(row(name, rate, honest, attack.summary(result, limit), result["rogue"]),
                      flush=True)  # fmt: skip
        print(f"({map_name}: {time.monotonic() - started:.0f} s wall)", file=sys.stderr)
    (out / "done.json").write_text(json.dumps({"maps": args.maps, "seed": args.seed}))


if __name__ == "__main__":
    main()
