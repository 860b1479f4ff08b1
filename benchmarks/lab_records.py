"""The lab records: a fixed grid of real `swarm launch` runs whose agent records a change that
should not change behaviour must leave as they were. Prints one hash per run and one for all.

    .venv/bin/python benchmarks/lab_records.py [--maps bands,corridor,islands]
        [--modes blind,solo,oracle,exchange] [--robots 3] [--seed 5] [--time-limit 60]

Run it before and after a change (for example in a worktree of the commit before) and compare
the lines. A record is hashed as sorted JSON without what depends on the machine's speed: the
wall time, the unix time of each adoption, the lag seen, the network counters (a replayed clock
that zenoh delivered out of order, say) and the determinism events (wall-time releases), and
without the peers' per-peer bookkeeping of join times (seen when the peer's token arrived).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

MACHINE_FIELDS = ("wall_time", "max_lag", "network", "determinism", "peers")


def behaviour(record: dict) -> dict:
    """A record without what depends on the machine's speed."""
    kept = {k: v for k, v in record.items() if k not in MACHINE_FIELDS}
    kept["adoptions"] = [t for t, _unix in record.get("adoptions", [])]
    return kept


def digest(records: list[dict]) -> str:
    text = json.dumps([behaviour(r) for r in records], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run(out: Path, map_name: str, mode: str, robots: int, seed: int, time_limit: float) -> str:
    """One launch's records, hashed (or why there are none)."""
    swarm = str(Path(sys.executable).with_name("swarm"))
    done = subprocess.run([swarm, "launch", "-n", str(robots), "--map", map_name, "--mode", mode,
                           "--seed", str(seed), "--time-limit", str(time_limit), "--out",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=1800)
    if done.returncode != 0:
        return f"failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}"
    records = [json.loads((out / f"robot{i}.json").read_text()) for i in range(robots)]
    return digest(records)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="bands,corridor,islands")
    parser.add_argument("--modes", default="blind,solo,oracle,exchange")
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--time-limit", type=float, default=60.0)
    args = parser.parse_args()
    hashes = []
    with tempfile.TemporaryDirectory() as folder:
        for map_name in args.maps.split(","):
            for mode in args.modes.split(","):
                h = run(Path(folder) / f"{map_name}-{mode}", map_name, mode, args.robots,
                        args.seed, args.time_limit)
                hashes.append(h)
                print(f"{map_name:10} {mode:9} {h}", flush=True)
    print(f"all {hashlib.sha256(' '.join(hashes).encode()).hexdigest()[:16]}")


if __name__ == "__main__":
    main()
