"""Goal times of a swarm whose robot was SIGKILLed mid-run and restarted from its checkpoint
(`swarm launch --restart on-failure`), beside the same run without the kill.

    .venv/bin/python benchmarks/resume_goal_times.py [--map islands] [--robots 3] [--seed 1]
        [--modes solo,exchange] [--kill-robot 1] [--kill-at 84] [--out runs/resume-bench]

Each mode runs twice with real `swarm launch` processes: once left alone, once with robot
``--kill-robot`` killed (SIGKILL) as soon as its record passes ``--kill-at`` sim seconds. It
prints every robot's goal times in both runs, where the killed one resumed from, how far its
peers had run on meanwhile, and whether each record (wall-clock fields aside) is the same.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

WALL_FIELDS = ("wall_time", "adoptions", "network", "resumed", "determinism", "max_lag")


def launch(out: Path, args: argparse.Namespace, mode: str, kill: bool) -> dict[int, dict]:
    cmd = [sys.executable, "-m", "swarm", "launch", "-n", str(args.robots), "--map", args.map,
           "--mode", mode, "--seed", str(args.seed), "--out", str(out), "--quiet",
           "--restart", "on-failure"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        if kill:
            record = out / f"robot{args.kill_robot}.json"
            while _sim_time(record) < args.kill_at:
                if proc.poll() is not None:
                    raise SystemExit(f"{mode}: the run ended before sim {args.kill_at}")
                time.sleep(0.02)
            pid = json.loads((out / "launch.json").read_text())["pids"][f"robot{args.kill_robot}"]
            os.kill(pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return {int(p.stem[5:]): json.loads(p.read_text()) for p in out.glob("robot*.json")}


def _sim_time(path: Path) -> float:
    try:
        return json.loads(path.read_text()).get("sim_time", 0.0)
    except (OSError, ValueError):
        return 0.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--map", default="islands")
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--modes", default="solo,exchange")
    p.add_argument("--kill-robot", type=int, default=1)
    p.add_argument("--kill-at", type=float, default=84.0)
    p.add_argument("--out", type=Path, default=Path("runs/resume-bench"))
    args = p.parse_args()
    for mode in args.modes.split(","):
        whole = launch(args.out / f"{mode}-whole", args, mode, kill=False)
        killed = launch(args.out / f"{mode}-killed", args, mode, kill=True)
        note = killed[args.kill_robot].get("resumed", [{}])
        print(f"{mode}, {args.robots} robots, {args.map}, seed {args.seed}: robot"
              f"{args.kill_robot} SIGKILLed after sim {args.kill_at}, resumed {note}")
        for robot in sorted(whole):
            same = ({k: v for k, v in whole[robot].items() if k not in WALL_FIELDS}
                    == {k: v for k, v in killed[robot].items() if k not in WALL_FIELDS})
            print(f"  robot{robot}: goal times {whole[robot]['goal_times']} without the kill, "
                  f"{killed[robot]['goal_times']} with it ({killed[robot]['status']}); "
                  f"record {'the same' if same else 'differs'}")


if __name__ == "__main__":
    main()
