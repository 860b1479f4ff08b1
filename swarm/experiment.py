"""The paper's experiment: maps x robot counts x modes x trials, each trial a real launch.

Every trial is a `swarm launch` of its robots (their own processes, their own swarm id, their own
seed) and its record is appended to ``trials.jsonl`` as soon as it ends, so a stopped experiment
resumes where it stopped. :mod:`swarm.report` turns the records into the tables and figures.
Solo and exchange trials with the same index share their seed (paired runs).

``blind`` and ``oracle`` do not learn, and nothing else in their runs is random: every seed gives
the same run (tests/test_experiment.py checks it), so by default they run once per map and robot
count (``reference_trials``) instead of ``trials`` times.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from swarm.config import LEARNING, MODES
from swarm.files import write_atomic
from swarm.launch import launch
from swarm.world.maps import load_map

TRIAL_TIMEOUT = 900.0       # wall seconds before a trial is stopped and recorded as failed


@dataclass(frozen=True)
class Protocol:
    """What an experiment runs."""

    maps: tuple[str, ...] = ("bands", "islands", "corridor")
    robots: tuple[int, ...] = (2, 3)
    modes: tuple[str, ...] = MODES
    trials: int = 25
    reference_trials: int = 1
    seed: int = 0
    time_limit: float = 900.0
    config: str | None = None

    def trial_list(self) -> list[dict[str, Any]]:
        out = []
        for name in self.maps:
            for n in self.robots:
                for mode in self.modes:
                    count = self.trials if mode in LEARNING else self.reference_trials
                    for k in range(count):
                        out.append({"map": name, "robots": n, "mode": mode, "trial": k,
                                    "seed": self.seed * 100_000 + k})
        return out


QUICK = Protocol(maps=("bands",), robots=(2,), trials=5, time_limit=600.0)


def trial_key(trial: dict[str, Any]) -> str:
    return f"{trial['map']}-{trial['robots']}-{trial['mode']}-{trial['trial']}-{trial['seed']}"


def swarm_id(trial: dict[str, Any], out: Path) -> str:
    """The trial's swarm id: its key and a digest of its results folder, so that the same trial
    of two experiments run at once never shares a swarm id (their ports keep them apart too)."""
    folder = hashlib.sha256(str(out.resolve()).encode()).hexdigest()[:8]
    return f"exp-{trial_key(trial).replace(':', '_')}-{folder}"


def run_trial(trial: dict[str, Any], protocol: Protocol, out: Path,
              cancel: threading.Event | None = None) -> dict[str, Any]:
    """Launch one trial's robots and reduce their records to one line."""
    folder = out / "trials" / trial_key(trial)
    agent_args = {"map": trial["map"], "mode": trial["mode"], "seed": trial["seed"],
                  "time_limit": protocol.time_limit, "config": protocol.config, "quiet": True}
    started = time.monotonic()
    code, records = launch(trial["robots"], agent_args, folder, swarm_id(trial, out), echo=False,
                           timeout=TRIAL_TIMEOUT, cancel=cancel)
    return reduce_trial(trial, code, records, protocol.time_limit,
                        wall=time.monotonic() - started)


def reduce_trial(trial: dict[str, Any], code: int, records: list[dict[str, Any]],
                 time_limit: float, wall: float = 0.0) -> dict[str, Any]:
    """One trial's line: exploration time (every robot at all its goals) and what failed."""
    failures = [f"robot{r.get('robot')}: {r.get('status')}"
                + (f" ({r['reason']})" if r.get("reason") else "") for r in records
                if r.get("status") in ("crashed", "missing", "terminated", "running")]
    if code != 0 and not failures:
        failures.append(f"launcher exit code {code}")
    task = load_map(trial["map"]).task.with_limits(time_limit=time_limit)
    last = [task.robot_time(r.get("goal_times", []), bool(r.get("finished"))) for r in records]
    return {
        **trial,
        "status": "failed" if failures else "ok",
        "reason": "; ".join(failures),
        "finished": all(r.get("finished") for r in records) and not failures,
        "exploration_time": task.exploration_time(last),
        "mean_robot_time": sum(last) / len(last) if last else math.nan,
        "wall_time": round(wall, 2),
        "per_robot": [{k: r.get(k) for k in ("robot", "status", "goal_times", "distance",
                                             "samples", "stuck", "trees_sent", "trees_received",
                                             "trees_adopted", "trees_culled", "refused",
                                             "max_lag", "time_on", "ground_belief")}
                      for r in records],
        "accuracy": [r.get("accuracy", []) for r in records],
    }


def run(protocol: Protocol, out: Path, jobs: int | None = None, echo: bool = True) -> list[dict]:
    """Run every trial of ``protocol`` not yet in ``out/trials.jsonl``; returns all records."""
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "protocol.json", json.dumps(asdict(protocol), indent=1).encode())
    results_path = out / "trials.jsonl"
    _drop_torn(results_path)
    done = {trial_key(r): r for r in load(results_path)}
    todo = [t for t in protocol.trial_list() if trial_key(t) not in done]
    total = len(protocol.trial_list())
    lock = threading.Lock()
    started = time.monotonic()
    finished: list[dict[str, Any]] = []
    jobs = jobs or os.cpu_count() or 1
    if echo:
        print(f"{total} trials, {len(done)} already done, {len(todo)} to run, {jobs} at a time; "
              f"records in {results_path}", flush=True)

    cancel = threading.Event()

    def one(trial: dict[str, Any]) -> None:
        record = run_trial(trial, protocol, out, cancel)
        if cancel.is_set():
            return                     # stopped, not failed: it runs again on resume
        with lock:
            with results_path.open("a") as f:
                f.write(json.dumps(record) + "\n")
            finished.append(record)
            if echo:
                _progress(record, len(done) + len(finished), total, len(finished), len(todo),
                          time.monotonic() - started,
                          sum(r["status"] != "ok" for r in finished))

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(one, t) for t in todo]
        try:
            for future in futures:
                future.result()
        except BaseException:
            cancel.set()               # stop the running trials' agents, drop the queued ones
            for future in futures:
                future.cancel()
            raise
    return load(results_path)


def _progress(record, done, total, ran, to_run, elapsed, failures) -> None:
    left = elapsed / ran * (to_run - ran) if ran else 0.0
    print(f"[{done}/{total}] {record['map']} n={record['robots']} {record['mode']:8s} "
          f"#{record['trial']:<2d} {record['status']:6s} exploration "
          f"{record['exploration_time']:7.1f} s  (elapsed {elapsed / 60:.1f} min, "
          f"~{left / 60:.1f} min left, {failures} failed)", flush=True)


def _drop_torn(path: Path) -> None:
    """Rewrite the results file without a line torn by a kill mid-append: the next record
    appended after it would otherwise join it on one unreadable line and be lost."""
    if not path.exists():
        return
    text = path.read_text()
    kept = [line for line in text.splitlines() if _readable(line)]
    if text != "".join(line + "\n" for line in kept):
        write_atomic(path, "".join(line + "\n" for line in kept).encode())


def _readable(line: str) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


def load(path: Path) -> list[dict[str, Any]]:
    """The trial records of a results file (a torn last line from a kill is skipped)."""
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except ValueError:
            continue
    return records
