"""Two runs of `swarm experiment` compared trial by trial and robot by robot: how many are the
same, leaving out what depends on the machine's speed (as `lab_records.py` does), and whether
every robot kept its determinism.

    .venv/bin/python benchmarks/protocol_identity.py RUN_A RUN_B

A trial record is compared without its wall time and the lag it saw; a robot record (each
trial's ``robotI.json``) by ``lab_records.behaviour``. The last lines count, per run, the robot
records that kept their determinism, the lockstep's events (releases), and the messages dropped
as forged (none, unless another swarm's messages reached it).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

from lab_records import behaviour

TRIAL_MACHINE_FIELDS = ("wall_time", "max_lag")


def trial_behaviour(record: dict) -> dict:
    kept = {k: v for k, v in record.items() if k not in TRIAL_MACHINE_FIELDS}
    kept["per_robot"] = [{k: v for k, v in r.items() if k not in TRIAL_MACHINE_FIELDS}
                         for r in record.get("per_robot", [])]  # fmt: skip
    return kept


def trials(run: Path) -> dict[tuple, dict]:
    lines = (run / "trials.jsonl").read_text().splitlines()
    return {(r["map"], r["robots"], r["mode"], r["trial"]): r for r in map(json.loads, lines)}


def robots(run: Path) -> dict[tuple[str, str], dict]:
    return {(p.parent.name, p.name): json.loads(p.read_text())
            for p in sorted((run / "trials").glob("*/robot*.json"))}  # fmt: skip


def same(a: dict, b: dict, key: Callable[[dict], dict]) -> tuple[list, list]:
    """The keys held by both whose records agree under ``key``; the keys of either alone."""
    both = a.keys() & b.keys()
    return [k for k in both if key(a[k]) == key(b[k])], sorted(a.keys() ^ b.keys())


def main() -> None:
    run_a, run_b = map(Path, sys.argv[1:3])
    trials_a, trials_b = trials(run_a), trials(run_b)
    equal, alone = same(trials_a, trials_b, trial_behaviour)
    print(f"trials: {len(equal)} of {len(trials_a)} and {len(trials_b)} identical; "
          f"in one run only: {alone or 'none'}")
    for k in sorted((trials_a.keys() & trials_b.keys()) - set(equal)):
        print("  differs:", k)
    robots_a, robots_b = robots(run_a), robots(run_b)
    equal, alone = same(robots_a, robots_b, behaviour)
    print(f"robot records: {len(equal)} of {len(robots_a)} and {len(robots_b)} identical; "
          f"in one run only: {len(alone)}")
    for name, records in ((run_a, robots_a), (run_b, robots_b)):
        kept = sum(bool(r["determinism"]["kept"]) for r in records.values())
        events = sum(len(r["determinism"]["events"]) for r in records.values())
        forged = sum(r["network"].get("dropped_auth", 0) for r in records.values())
        print(f"{name}: determinism kept in {kept} of {len(records)}, {events} lockstep events, "
              f"{forged} messages dropped as forged")


if __name__ == "__main__":
    main()
