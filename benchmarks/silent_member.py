"""The wall-time cost of a silent member: three honest robots alone, then beside a member that
holds its liveliness token and stops ticking at sim ``--freeze-at`` (``python -m
swarm.exchange.silent``), on one map and seed; and the cost in messages of the lockstep.

    .venv/bin/python benchmarks/silent_member.py [--map islands] [--seed 1] [--time-limit 900]
        [--freeze-at 10] [--out runs/silent-member]

Prints, for each run, its wall seconds (the launch, first start to last record), the robots'
last-goal times, whether each record kept its determinism and the releases it lists, and the
messages each robot received per sim second. Before peer_grace, such a member froze the swarm at
about one sim second per 120 wall seconds for as long as it stayed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm import attack  # noqa: E402


def show(name: str, result: dict, wall: float) -> None:
    print(f"{name}: {wall:.1f} wall s, exit {result['code']}")
    for r in sorted(result["records"], key=lambda r: r["robot"]):
        events = [f"{e['peer']} {e['event']} at {e['t']:g}" for e in r["determinism"]["events"]]
        rate = r["network"].get("received", 0) / max(r["sim_time"], 1e-9)
        print(f"  robot{r['robot']}: {r['status']}, goals at {r['goal_times']}, determinism "
              f"{'kept' if r['determinism']['kept'] else 'lost'} {events}, "
              f"{rate:.1f} messages received per sim s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", default="islands")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--time-limit", type=float, default=900.0)
    parser.add_argument("--freeze-at", type=float, default=10.0)
    parser.add_argument("--out", default="runs/silent-member")
    args = parser.parse_args()
    walls = {}
    for name, fault in (("alone", None), ("silent member", attack.SILENT)):
        start = time.monotonic()
        result = attack.run(Path(args.out) / name.replace(" ", "-"), args.map, args.seed,
                            args.time_limit, attack=fault, until=args.freeze_at)
        walls[name] = time.monotonic() - start
        show(name, result, walls[name])
    print(f"cost of the silent member: {walls['silent member'] - walls['alone']:+.1f} wall s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
