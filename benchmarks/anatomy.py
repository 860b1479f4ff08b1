"""Where an experiment's time went and what its robots made of their peers' trees.

    .venv/bin/python benchmarks/anatomy.py RUN [RUN ...]

RUN is a `swarm experiment --out` folder (its trials.jsonl). Three tables, by map and robot count:

- the sim seconds a robot spent on each true ground type, per mode (mean over the trials'
  robots, counted until the robot stopped: a row sums to the mean sim time its robots ran), and
  under solo and exchange their excess over oracle's: where the gap to oracle is;
- the sim seconds each leg took (start to first goal, first to second, ...), per mode (mean
  over the robots that finished the leg), and under solo and exchange their excess over
  oracle's: on which leg the gap is, and so whether exchange can reach it (a robot's first
  adoption comes 30 to 50 s in on the reference maps, `docs/results/trust-timing`);
- the exchange robots' peers' trees received, adopted and refused by reason (the agent's
  per-peer quota, an origin not trusted (``swarm.agent.reputation``) and
  ``EvolutionaryForest.offer``'s reasons), as a mean per robot.

Records from before robots recorded ``time_on`` and ``refused`` are left out.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from swarm.agent import forest, reputation
from swarm.config import MODES
from swarm.experiment import load
from swarm.report import map_key
from swarm.world.terrain import TERRAIN_TYPES

REASONS = tuple(dict.fromkeys(("quota", *reputation.REFUSALS, *forest.REFUSALS)))


def time_by_ground(records: list[dict]) -> str:
    """Mean sim s per robot on each ground type; under each learning mode, its excess over
    oracle's."""
    by_cell: dict[tuple, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r["status"] == "ok":
            robots = [p["time_on"] for p in r["per_robot"] if p.get("time_on") is not None]
            by_cell[(r["map"], r["robots"])][r["mode"]] += robots
    kinds = [t for t in TERRAIN_TYPES
             if any(t.name in on for modes in by_cell.values() for rs in modes.values()
                    for on in rs)]
    names = [t.name for t in kinds]
    head = ["map", "robots", "mode", "robots x trials", *[f"{t.name} (Kp {t.kp:g})" for t in kinds],
            "all"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (name, n), modes in sorted(by_cell.items(), key=lambda c: (map_key(c[0][0]), c[0][1])):
        means = {m: {g: sum(on.get(g, 0.0) for on in rs) / len(rs) for g in names}
                 for m, rs in modes.items() if rs}
        for mode in [m for m in MODES if m in means]:
            row = means[mode]
            cells = [f"{row[g]:.1f}" for g in names] + [f"{sum(row.values()):.1f}"]
            lines.append(f"| {name} | {n} | {mode} | {len(modes[mode])} | "
                         + " | ".join(cells) + " |")
            if mode in ("solo", "exchange") and "oracle" in means:
                extra = {g: row[g] - means["oracle"][g] for g in names}
                cells = [f"{extra[g]:+.1f}" for g in names] + [f"{sum(extra.values()):+.1f}"]
                lines.append(f"| {name} | {n} | {mode} - oracle | | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def time_by_leg(records: list[dict]) -> str:
    """Mean sim s of each leg per robot that finished it; under solo and exchange, the excess
    over oracle's."""
    legs: dict[tuple, dict[str, list[list[float]]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r["status"] == "ok":
            for p in r["per_robot"]:
                times = [0.0, *p["goal_times"]]
                durations = [b - a for a, b in zip(times, times[1:])]
                cell = legs[(r["map"], r["robots"])][r["mode"]]
                for k, d in enumerate(durations):
                    if k == len(cell):
                        cell.append([])
                    cell[k].append(d)
    n_legs = max((len(c) for modes in legs.values() for c in modes.values()), default=0)
    head = ["map", "robots", "mode", *[f"leg {k + 1}" for k in range(n_legs)], "all"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (name, n), modes in sorted(legs.items(), key=lambda c: (map_key(c[0][0]), c[0][1])):
        means = {m: [sum(d) / len(d) for d in ds] for m, ds in modes.items()}
        for mode in [m for m in MODES if m in means]:
            row = means[mode]
            cells = [f"{v:.1f}" for v in row] + [""] * (n_legs - len(row))
            lines.append(f"| {name} | {n} | {mode} | " + " | ".join(cells)
                         + f" | {sum(row):.1f} |")
            if mode in ("solo", "exchange") and "oracle" in means:
                extra = [v - o for v, o in zip(row, means["oracle"])]
                cells = [f"{v:+.1f}" for v in extra] + [""] * (n_legs - len(extra))
                lines.append(f"| {name} | {n} | {mode} - oracle | " + " | ".join(cells)
                             + f" | {sum(extra):+.1f} |")
    return "\n".join(lines)


def refusals(records: list[dict]) -> str:
    """Mean trees per exchange robot: received, adopted, and refused by reason."""
    robots: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        if r["status"] == "ok" and r["mode"] == "exchange":
            robots[(r["map"], r["robots"])] += [p for p in r["per_robot"]
                                                if p.get("refused") is not None]
    head = ["map", "robots", "robots x trials", "received", "adopted", *REASONS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (name, n), rs in sorted(robots.items(), key=lambda c: (map_key(c[0][0]), c[0][1])):
        if not rs:
            continue
        counts = [[p["trees_received"] for p in rs], [p["trees_adopted"] for p in rs]]
        counts += [[p["refused"].get(k, 0) for p in rs] for k in REASONS]
        cells = [f"{sum(c) / len(rs):.1f}" for c in counts]
        lines.append(f"| {name} | {n} | {len(rs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    records = [r for run in args.runs for r in load(run / "trials.jsonl")]
    print("Sim seconds per robot on each ground type\n")
    print(time_by_ground(records))
    print("\nSim seconds per robot on each leg\n")
    print(time_by_leg(records))
    print("\nPeers' trees per exchange robot\n")
    print(refusals(records))


if __name__ == "__main__":
    main()
