"""Honest robots beside a rogue peer: a real `swarm launch` of three robots and one
``python -m swarm.exchange.rogue`` process on 127.0.0.1, and what the honest robots made of it.

The robots and the rogue share one roster (``robot0..2`` and ``rogue``), made per run: the rogue
is a member that lies, and it claims the others' ids without their keys. ``compare`` sets each
attacked run beside the same seed without the rogue. The attack ``silent`` starts
``python -m swarm.exchange.silent`` instead: the rogue's key joins as a member that stops ticking
at sim ``until``.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarm.exchange.credentials import provision
from swarm.exchange.rogue import ROGUE
from swarm.launch import launch

ROBOTS = 3
SILENT = "silent"  # the attack of a member that joins and never ticks
WALL_LIMIT = 600.0  # wall seconds a run may take
REPORT = "rogue.json"  # the rogue's report, in the run's folder


def run(out: Path, map_name: str, seed: int, time_limit: float, attack: str | None = None,
        rate: float = 1.0, until: float = float("inf"),
        config: Path | None = None, pace: float | None = None,
        member: bool = False) -> dict[str, Any]:
    """One run (``attack`` None: the honest robots alone); its records and the rogue's report.
    ``config``: a TOML file for the robots (``swarm agent --config``); ``pace``: their sim s
    per wall s at most (``--pace``: the rogue joins a running swarm, and unpaced robots may run
    most of a short run while it starts); ``member``: the rogue keeps the lockstep as a member
    (``--member``: the robots wait for it from the start, and the run depends on seeds only)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "launch.json").unlink(missing_ok=True)
    keys = provision(out / "keys", [*(f"robot{i}" for i in range(ROBOTS)), ROGUE]).parent
    tag = hashlib.blake2b(str(attack).encode(), digest_size=4).hexdigest()  # ids are short
    swarm_id = f"attack-{map_name}-{seed}-{tag}-{rate:g}".replace(":", "_")
    agent_args = {"map": map_name, "mode": "exchange", "seed": seed, "time_limit": time_limit,
                  "quiet": True, "config": str(config) if config else None, "pace": pace}
    result: dict[str, Any] = {}

    def honest() -> None:
        result["code"], result["records"] = launch(ROBOTS, agent_args, out, swarm_id, echo=False,
                                                   timeout=WALL_LIMIT, keys=keys,
                                                   extra_peers=int(attack == SILENT or
                                                                   attack is not None and member))

    thread = threading.Thread(target=honest)
    thread.start()
    rogue = report = None
    try:
        if attack is not None:
            rogue = _start_rogue(out, swarm_id, keys, attack, rate, until, thread, member)
    finally:
        thread.join()
        if rogue is not None:
            code = _stop_rogue(rogue)
            report = None if attack == SILENT else _report(out, code)
    return {"records": result.get("records", []), "code": result.get("code", 1),
            "rogue": report}


def _start_rogue(out: Path, swarm_id: str, keys: Path, attack: str, rate: float, until: float,
                 honest: threading.Thread, member: bool = False) -> subprocess.Popen | None:
    plan = out / "launch.json"
    while not plan.exists() and honest.is_alive():
        time.sleep(0.02)
    if not plan.exists():
        return None
    endpoints = json.loads(plan.read_text())["listen"].values()
    common = ["--swarm-id", swarm_id, "--connect", ",".join(endpoints), "--keys", str(keys)]
    if attack == SILENT:
        argv = [sys.executable, "-m", "swarm.exchange.silent", *common, "--freeze-at", str(until)]
    else:
        (out / REPORT).unlink(missing_ok=True)
        argv = [sys.executable, "-m", "swarm.exchange.rogue", attack, *common, "--rate",
                str(rate), "--until", str(until), "--report", str(out / REPORT),
                *(["--member"] if member else [])]
    log = open(out / "rogue.log", "w")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)


def _stop_rogue(rogue: subprocess.Popen) -> int:
    """SIGTERM the rogue; its exit code. One still running 20 s later is sent SIGUSR1 (the
    rogue writes its threads' stacks to its log) and killed."""
    if rogue.poll() is None:
        rogue.send_signal(signal.SIGTERM)
    try:
        return rogue.wait(timeout=20)
    except subprocess.TimeoutExpired:
        rogue.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
        rogue.kill()
        return rogue.wait()


def _report(out: Path, code: int) -> dict[str, Any]:
    """The rogue's report, with its exit code (only that if it wrote none)."""
    path = out / REPORT
    return {**(json.loads(path.read_text()) if path.exists() else {}), "exit": code}


def summary(run_result: dict[str, Any], time_limit: float) -> list[dict[str, Any]]:
    """Per honest robot: last-goal time (the time limit if unfinished), final belief accuracy,
    drops, and what it took from the rogue."""
    rows = []
    for r in sorted(run_result["records"], key=lambda r: r.get("robot", 0)):
        times = r.get("goal_times") or []
        network = r.get("network") or {}
        rogue = (r.get("peers") or {}).get(ROGUE, {})
        rows.append({
            "robot": r.get("robot"), "status": r.get("status"),
            "last_goal": times[-1] if r.get("finished") else time_limit,
            "accuracy": (r.get("accuracy") or [[0, float("nan")]])[-1][1],
            "dropped_auth": network.get("dropped_auth", 0),
            "dropped_replay": network.get("dropped_replay", 0),
            "rogue_received": rogue.get("received", 0), "rogue_adopted": rogue.get("adopted", 0),
            "adopted": r.get("trees_adopted", 0),
        })  # fmt: skip
    return rows


def compare(honest: list[dict[str, Any]], attacked: list[dict[str, Any]]) -> dict[str, float]:
    """The worst change over the honest robots, with its sign: the last-goal time change of
    largest size (relative; + is later) and the accuracy change of largest size (points)."""
    pairs = list(zip(honest, attacked, strict=True))
    time_change = max(((a["last_goal"] - h["last_goal"]) / h["last_goal"] for h, a in pairs),
                      key=abs)
    accuracy_change = max(((a["accuracy"] - h["accuracy"]) * 100 for h, a in pairs), key=abs)
    return {"time": time_change, "accuracy_points": accuracy_change}
