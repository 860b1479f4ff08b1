"""A lockstep that degrades instead of stalling, with real processes: a member that holds its
token and stops ticking, and a robot stopped with SIGSTOP. The others go on to the end, and
their records say that the run lost its determinism, because of which peer and when."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

from swarm import attack
from swarm.config import AgentConfig
from swarm.exchange.rogue import ROGUE
from swarm.launch import launch

GRACE = 3.0  # wall seconds: shorter than zenoh's lease, so that a stopped robot is released first


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "grace.toml"
    path.write_text(f"[agent]\npeer_grace = {GRACE}\n")
    return path


def _released(record: dict) -> list[dict]:
    return [e for e in record["determinism"]["events"] if e["event"] == "released"]


def test_a_member_that_stops_ticking_is_released_and_the_others_run_to_the_end(tmp_path):
    frozen = 4.0
    result = attack.run(tmp_path / "run", "islands", 1, time_limit=30.0, attack=attack.SILENT,
                        until=frozen, config=_config(tmp_path))
    records = result["records"]
    assert result["code"] == 0 and len(records) == 3
    for r in records:
        assert r["status"] in ("finished", "time_limit") and r["sim_time"] >= 29.9, r["status"]
        assert ROGUE in r["peers"], "the silent member was a member"
        assert not r["determinism"]["kept"]
        # the robots wait for it to join at the start (it ticks in step), and it stops at
        # ``frozen``
        silent = [e for e in _released(r) if e["peer"] == ROGUE]
        assert "stood" in silent[-1]["why"], silent
        assert frozen - 1.0 <= silent[-1]["t"] <= frozen + 2.5, silent
        assert r["max_lag"] <= AgentConfig().lag_bound + 1e-6


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _wait_for(condition, what: str, deadline: float) -> None:
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.05)


def test_a_stopped_robot_holds_the_others_back_no_longer_than_the_grace(tmp_path):
    out = tmp_path / "run"
    args = {"map": "islands", "mode": "exchange", "seed": 1, "time_limit": 40.0, "quiet": True,
            "config": str(_config(tmp_path))}
    result: dict = {}
    swarm = threading.Thread(target=lambda: result.update(
        zip(("code", "records"), launch(3, args, out, "sigstop", echo=False, timeout=900))))
    swarm.start()
    deadline = time.monotonic() + 600
    try:
        _wait_for(lambda: _read(out / "robot1.json").get("sim_time", 0) >= 5.0,
                  "robot1 at sim 5", deadline)
        pid = json.loads((out / "launch.json").read_text())["pids"]["robot1"]
        os.kill(pid, signal.SIGSTOP)
        stopped_at = _read(out / "robot1.json")["sim_time"]
        try:  # sim-time events: the others go on well past the stopped robot
            _wait_for(lambda: min(_read(out / f"robot{i}.json").get("sim_time", 0)
                                  for i in (0, 2)) >= stopped_at + 15.0, "the others", deadline)
        finally:
            os.kill(pid, signal.SIGCONT)
    finally:
        swarm.join()
    records = {r["robot"]: r for r in result["records"]}
    assert result["code"] == 0 and len(records) == 3
    for robot in (0, 2):
        r = records[robot]
        assert r["status"] in ("finished", "time_limit"), r["status"]
        assert not r["determinism"]["kept"]
        first = next(e for e in _released(r) if e["peer"] == "robot1")
        assert stopped_at <= first["t"] <= stopped_at + 10.0, first
    assert records[1]["status"] in ("finished", "time_limit")
