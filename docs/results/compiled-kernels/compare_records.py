"""Agent records of two runs of the same launches, compared without their wall-time fields.

    python compare_records.py BEFORE AFTER   # folders holding bands/, islands/, corridor/
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

WALL_TIME = {"wall_time", "max_lag", "network", "peers"}


def comparable(path: Path) -> dict:
    """A record without its wall-time fields; an adoption (sim time, unix time) keeps its sim
    time."""
    record = {k: v for k, v in json.loads(path.read_text()).items() if k not in WALL_TIME}
    record["adoptions"] = [a[0] for a in record["adoptions"]]
    return record


def digest(record: dict) -> str:
    return hashlib.sha1(json.dumps(record, sort_keys=True).encode()).hexdigest()[:12]


def main() -> None:
    before, after = Path(sys.argv[1]), Path(sys.argv[2])
    print("| map | robot | record before | record after | samples | adopted | goal times "
          "| fields that differ |")
    print("|---|---|---|---|---|---|---|---|")
    same = True
    for m in ("bands", "islands", "corridor"):
        for robot in range(3):
            a, b = (comparable(d / m / f"robot{robot}.json") for d in (before, after))
            differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            same &= not differ
            print(f"| {m} | {robot} | {digest(a)} | {digest(b)} | {a['samples']} | "
                  f"{a['trees_adopted']} | {a['goal_times']} | {', '.join(differ) or 'none'} |")
    print("\nall identical" if same else "\nDIFFERENT")


if __name__ == "__main__":
    main()
