"""Start N agent processes on this machine, show their progress, and summarise their records.

Each agent is ``python -m swarm agent ...`` in its own process and process group; the launcher
only passes arguments, reads the agents' progress lines, stops them by their own pids, merges
their rerun recordings and reads back their JSON records.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm.exchange.config import local_endpoints
from swarm.exchange.credentials import ROSTER, provision

STOP_GRACE = 10.0       # wall seconds an agent gets to checkpoint after SIGTERM
LOG_PERIOD = 10.0       # wall seconds between progress lines when not on a terminal


@dataclass
class AgentProcess:
    robot: int
    proc: subprocess.Popen
    last: dict[str, Any] = field(default_factory=dict)
    log: list[str] = field(default_factory=list)


def agent_command(robot: int, args: dict[str, Any]) -> list[str]:
    """The command line of one agent process."""
    cmd = [sys.executable, "-m", "swarm", "agent", "--robot", str(robot)]
    for key, value in args.items():
        if value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        cmd += [flag] if value is True else [flag, str(value)]
    return cmd


def launch(
    robots: int,
    agent_args: dict[str, Any],
    out: Path,
    swarm_id: str,
    rerun: str = "",
    echo: bool = True,
    timeout: float | None = None,
    cancel: threading.Event | None = None,
    keys: Path | None = None,
) -> tuple[int, list[dict[str, Any]]]:
    """Run a swarm to the end (or until ``timeout`` wall seconds, or ``cancel`` is set: then its
    agents are stopped and it counts as failed); returns (exit code, the agents' records).

    Each robot signs with its key from ``keys`` (a folder of ``roster.json`` and ``robotI.key``,
    see :mod:`swarm.exchange.credentials`); without, new credentials are made in ``out/keys``."""
    out.mkdir(parents=True, exist_ok=True)
    if keys is None:
        keys = provision(out / "keys", [f"robot{i}" for i in range(robots)]).parent
    check_keys(keys, robots)
    endpoints = local_endpoints(robots)
    agents: list[AgentProcess] = []
    for robot in range(robots):
        args = {**agent_args, "swarm_id": swarm_id, "out": str(out), "expect_peers": robots - 1,
                "listen": endpoints[robot].listen, "connect": ",".join(endpoints[robot].connect),
                "key": str(keys / f"robot{robot}.key"), "roster": str(keys / ROSTER),
                "rerun": str(out / f"robot{robot}.rrd") if rerun else None}
        log = open(out / f"robot{robot}.log", "w")  # noqa: SIM115 - closed when the agent ends
        proc = subprocess.Popen(agent_command(robot, args), stdout=subprocess.PIPE, stderr=log,
                                text=True, start_new_session=True)
        agents.append(AgentProcess(robot, proc))
    (out / "launch.json").write_text(json.dumps(
        {"swarm_id": swarm_id, "pids": {f"robot{a.robot}": a.proc.pid for a in agents},
         "listen": {f"robot{i}": e.listen for i, e in enumerate(endpoints)}}))
    readers = [threading.Thread(target=_read_progress, args=(a,), daemon=True) for a in agents]
    for reader in readers:
        reader.start()
    deadline = time.monotonic() + timeout if timeout else None
    interrupted = False
    try:
        while any(a.proc.poll() is None for a in agents):
            if (deadline and time.monotonic() > deadline) or (cancel and cancel.is_set()):
                interrupted = True
                break
            if echo:
                _show(agents)
            time.sleep(0.5)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stop(agents)
    for reader in readers:
        reader.join(timeout=2.0)
    if echo:
        _show(agents, final=True)
    records = [_record(out, a) for a in agents]
    if rerun:
        merge_recordings([out / f"robot{a.robot}.rrd" for a in agents], Path(rerun))
    failed = interrupted or any(r["status"] in ("crashed", "missing") for r in records)
    return (1 if failed else 0), records


def check_keys(keys: Path, robots: int) -> None:
    """Raise FileNotFoundError unless ``keys`` has the roster and robot0..robot(N-1)'s keys."""
    for name in [ROSTER, *(f"robot{i}.key" for i in range(robots))]:
        if not (keys / name).is_file():
            raise FileNotFoundError(f"no {name} in {keys}")


def stop(agents: list[AgentProcess]) -> None:
    """SIGTERM every agent still running (it checkpoints), then SIGKILL after a grace period."""
    running = [a for a in agents if a.proc.poll() is None]
    for a in running:
        _signal(a.proc, signal.SIGTERM)
    end = time.monotonic() + STOP_GRACE
    for a in running:
        try:
            a.proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal(a.proc, signal.SIGKILL)
            a.proc.wait()


def _signal(proc: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)      # the agent's own group: it and nothing else


def _read_progress(agent: AgentProcess) -> None:
    for line in agent.proc.stdout:
        agent.log.append(line)
        try:
            item = json.loads(line)
        except ValueError:
            continue
        if isinstance(item, dict) and "goals" in item:   # not a membership line
            agent.last = item


def _record(out: Path, agent: AgentProcess) -> dict[str, Any]:
    path = out / f"robot{agent.robot}.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        record = {"robot": agent.robot, "status": "missing", "goal_times": [], "goals": 0}
    code = agent.proc.returncode
    record["exit_code"] = code
    if code not in (0, None) and record.get("status") != "finished":
        record["status"] = "crashed"
    return record


def _show(agents: list[AgentProcess], final: bool = False) -> None:
    """One status line: redrawn in place on a terminal, else printed every LOG_PERIOD seconds."""
    parts = []
    for a in agents:
        p = a.last
        state = "done" if a.proc.poll() is not None else f"t={p.get('t', 0):.0f}s"
        parts.append(f"robot{a.robot} {state} goals {p.get('goals', 0)}/{p.get('of', '?')}")
    line = " | ".join(parts)
    if sys.stderr.isatty():
        print("\r" + line[:200], end="\n" if final else "", file=sys.stderr, flush=True)
    elif final or time.monotonic() >= _show.next_line:
        print(line, file=sys.stderr, flush=True)
        _show.next_line = time.monotonic() + LOG_PERIOD


_show.next_line = 0.0


def merge_recordings(parts: list[Path], target: Path) -> None:
    """Join the agents' recordings into one file with ``rerun rrd merge``."""
    parts = [p for p in parts if p.exists() and p.stat().st_size > 0]
    if not parts:
        return
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    target.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([exe, "rrd", "merge", *map(str, parts), "-o", str(target)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)


def summary_table(records: list[dict[str, Any]]) -> str:
    """A per-robot Markdown table of what each agent did."""
    head = ("| robot | status | goals | last goal (sim s) | distance (m) | samples | "
            "trees sent/recv/adopted/culled | belief accuracy | max lag (s) |")
    rows = [head, "|" + "---|" * 9]
    for r in records:
        times = r.get("goal_times", [])
        acc = r.get("accuracy") or [[0, float("nan")]]
        rows.append(
            f"| {r.get('robot')} | {r.get('status')} | {len(times)}/{r.get('goals', '?')} | "
            f"{times[-1] if times else '-'} | {r.get('distance', 0):.1f} | {r.get('samples', 0)} | "
            f"{r.get('trees_sent', 0)}/{r.get('trees_received', 0)}/{r.get('trees_adopted', 0)}/"
            f"{r.get('trees_culled', 0)} | {acc[-1][1]:.3f} | {r.get('max_lag', 0):.2f} |")
    return "\n".join(rows)
