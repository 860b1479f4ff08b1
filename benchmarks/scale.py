"""What a swarm costs per robot as it grows: N exchange robots launched on this machine, for
N = 1, 8, 32 by default (64 with --sizes 1,8,32,64 if memory allows).

    .venv/bin/python benchmarks/scale.py [--sizes 1,8,32] [--seconds 120] [--map bands]

Per swarm size it prints:
- rate: aggregate robot-sim-seconds per wall second in the steady part of the run, and that
  rate against N = 1's (target at N = 32: >= 0.8). N = 1 runs before the first size and after
  each (3 runs a turn, the median kept), and a size is compared with the mean of the two turns
  beside it: the machine's speed moves between minutes. A rate is the sum over robots of each
  robot's sim seconds from its first saved record to its last, over the wall seconds between
  the two files' modification times (start-up excluded; a sampled wall clock would be off by up to
  its period, half a second, in an N = 1 run of about one wall second). On a machine shared
  with other work the wall-clock rate says more about the others than about the swarm, so it
  also prints each agent's sim seconds per CPU second of its process (from the moment all
  robots have saved a record) and that against N = 1's: with the machine to itself, the
  aggregate rate is the cores times that, as long as there are at least as many agents as
  cores;
- memory per agent: the mean over agents of each agent process's largest proportional set
  size (MB: a page shared by k processes counts 1/k; see process_stats);
- messages per robot per sim-second: messages a robot received (all kinds) over its sim time;
- exchange share: the CPU time an agent spent in the mesh (sending: encode, sign, put;
  receiving: decode, check, apply; zenoh's callbacks: size, signature, rate), from the mesh's
  busy_* counters, over its process's CPU time (target: <= 10%);
- the load average when the size finished (the machine is shared: a rate depends on it).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import tempfile
import threading
import time
from pathlib import Path

from swarm.launch import launch

ANCHOR_RUNS = 3  # N = 1 runs per turn
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_stats(pid: int) -> tuple[float, float] | None:
    """(proportional set size in MB, CPU seconds) of a live process, None once it is gone.

    The proportional set size counts a page shared by k processes as 1/k of a page: zenoh's
    shared-memory segments and the libraries, mapped by every agent, would otherwise count 32
    times at N = 32 (an agent's resident set was 840 MB there, 480 MB of it shared memory)."""
    try:
        rollup = Path(f"/proc/{pid}/smaps_rollup").read_text()
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    pss_kb = next((int(line.split()[1]) for line in rollup.splitlines()
                   if line.startswith("Pss:")), None)
    if pss_kb is None:  # a zombie: exited, not yet reaped
        return None
    return pss_kb / 1024, (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class Sampler(threading.Thread):
    """Every half second: each agent's memory and CPU time, and the robots' summed sim time."""

    def __init__(self, out: Path, robots: int) -> None:
        super().__init__(daemon=True)
        self.out, self.robots = out, robots
        self.pss: dict[int, float] = {}
        self.cpu: dict[int, float] = {}
        self.progress: list[tuple[float, float]] = []  # (wall, summed sim time) once all saved
        self.first: dict[Path, tuple[float, float]] = {}  # robot record: (its mtime, sim time)
        self.cpu_start: dict[int, float] = {}            # CPU times when all had saved
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.5):
            pids = self._pids()
            for pid in pids:
                stats = process_stats(pid)
                if stats is not None:
                    self.pss[pid] = max(self.pss.get(pid, 0.0), stats[0])
                    self.cpu[pid] = stats[1]
            sims = self._sim_times()
            if len(sims) == self.robots:
                self.progress.append((time.monotonic(), sum(sims)))
                self.cpu_start = self.cpu_start or dict(self.cpu)

    def _pids(self) -> list[int]:
        try:
            return list(json.loads((self.out / "launch.json").read_text())["pids"].values())
        except (OSError, ValueError, KeyError):
            return []

    def _sim_times(self) -> list[float]:
        sims = []
        for path in self.out.glob("robot*.json"):
            with contextlib.suppress(OSError, ValueError, KeyError):
                saved = saved_at(path)
                sims.append(saved[1])
                self.first.setdefault(path, saved)
        return sims


def saved_at(path: Path) -> tuple[float, float]:
    """(modification time, sim time) of a robot's record."""
    mtime = path.stat().st_mtime
    return mtime, float(json.loads(path.read_text())["sim_time"])


def record_rate(first: dict[Path, tuple[float, float]]) -> float:
    """Summed over robots: sim seconds per wall second from the first record seen to the last."""
    rates = []
    for path, (t0, s0) in first.items():
        t1, s1 = saved_at(path)
        if t1 > t0:
            rates.append((s1 - s0) / (t1 - t0))
    return sum(rates) if len(rates) == len(first) and rates else float("nan")


def measure(n: int, args: argparse.Namespace, folder: Path) -> dict[str, float]:
    out = folder / f"n{n}"
    sampler = Sampler(out, n)
    sampler.start()
    agent_args = {"map": args.map, "mode": "exchange", "seed": args.seed,
                  "time_limit": args.seconds, "quiet": True, "config": args.config}
    code, records = launch(n, agent_args, out, f"scale-{n}", echo=False)
    sampler.done.set()
    sampler.join()
    if code != 0:
        raise SystemExit(f"the {n}-robot launch failed (exit {code}); see {out}")
    (_, s0), (_, s1) = sampler.progress[0], sampler.progress[-1]
    ended = sum(r["sim_time"] for r in records)
    rate = record_rate(sampler.first)
    busy = [sum(v for k, v in r["network"].items() if k.startswith("busy_")) / 1e6
            for r in records]
    cpu = sum(sampler.cpu.values()) or float("nan")
    steady_cpu = sum(c - sampler.cpu_start.get(pid, 0.0) for pid, c in sampler.cpu.items())
    return {
        "n": n,
        "rate": rate,
        "pss": sum(sampler.pss.values()) / max(len(sampler.pss), 1),
        "messages": sum(r["network"].get("received", 0) / max(r["sim_time"], 1e-9)
                        for r in records) / n,
        "sim_per_cpu": (max(s1, ended) - s0) / max(steady_cpu, 1e-9),
        "exchange_cpu": 100 * sum(busy) / cpu,
        **{f"{part}_cpu": 100 * sum(r["network"].get(f"busy_{part}_us", 0) for r in records)
           / 1e6 / cpu for part in ("send", "receive", "callbacks")},
        "load": os.getloadavg()[0],
    }


def bracketed(sizes: list[int], args: argparse.Namespace, folder: Path) -> list[dict]:
    """Each size once, with N = 1 before the first and after each: the machine's speed moves
    between minutes (a robot's sim-s per CPU-s went from 97 to 47 in one hour), so each size is
    compared with the N = 1 runs on either side of it. N = 1 runs about one wall second, so
    each of its turns is the median of ``ANCHOR_RUNS`` runs. Rows: N = 1 (the median of all its
    turns), then each size with ``base_rate`` and ``base_cpu``, the means of the two beside it."""
    def run(n: int) -> dict:
        row = measure(n, args, folder / f"run{next(count)}")
        print(f"N={n} done: {row}", flush=True)
        return row

    def anchor() -> dict:
        return median([run(1) for _ in range(ANCHOR_RUNS)])

    count = itertools.count()
    before = anchor()
    rows, anchors = [], [before]
    for n in (n for n in sizes if n != 1):
        row, after = run(n), anchor()
        row["base_rate"] = (before["rate"] + after["rate"]) / 2
        row["base_cpu"] = (before["sim_per_cpu"] + after["sim_per_cpu"]) / 2
        rows.append(row)
        anchors.append(after)
        before = after
    rates = ", ".join(f"{r['rate']:.1f}" for r in anchors)
    print(f"N=1, before and after each size (each the median of {ANCHOR_RUNS} runs): {rates}")
    first = median(anchors)
    return [{**first, "base_rate": first["rate"], "base_cpu": first["sim_per_cpu"]}, *rows]


def median(runs: list[dict]) -> dict:
    """The run of median rate (the upper one of an even count)."""
    return sorted(runs, key=lambda r: r["rate"])[len(runs) // 2]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", default="1,8,32", help="comma-separated swarm sizes")
    p.add_argument("--seconds", type=float, default=120.0, help="sim seconds each swarm runs")
    p.add_argument("--map", default="bands")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--config", help="a TOML config for the agents (e.g. another clock_period)")
    args = p.parse_args()
    sizes = [int(v) for v in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as folder:
        rows = bracketed(sizes, args, Path(folder))
    print(f"\n{args.map}, exchange, {args.seconds:g} sim s, seed {args.seed}, "
          f"{os.cpu_count()} cores")
    print("| N | robot-sim-s per wall s | vs N=1 | sim-s per agent CPU-s | vs N=1 | memory per "
          "agent (PSS, MB) | messages per robot per sim-s | exchange % of agent CPU (send / "
          "receive / callbacks) | load average |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['n']} | {r['rate']:.1f} | {r['rate'] / r['base_rate']:.2f} | "
              f"{r['sim_per_cpu']:.1f} | {r['sim_per_cpu'] / r['base_cpu']:.2f} | {r['pss']:.0f} | "
              f"{r['messages']:.0f} | {r['exchange_cpu']:.1f} ({r['send_cpu']:.1f} / "
              f"{r['receive_cpu']:.1f} / {r['callbacks_cpu']:.1f}) | {r['load']:.1f} |")
    print("targets: at N = 32 the rate >= 0.8 of N = 1's; exchange <= 10% of an agent's time")


if __name__ == "__main__":
    main()
