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

from swarm.agent.checkpoint import robot_path
from swarm.agent.kernels import warm
from swarm.agent.telemetry import recording_parts
from swarm.exchange.config import local_endpoints
from swarm.exchange.credentials import ROSTER, provision
from swarm.files import write_atomic

STOP_GRACE = 10.0       # wall seconds an agent gets to checkpoint after SIGTERM
LOG_PERIOD = 10.0       # wall seconds between progress lines when not on a terminal
REFUSED = 2             # an agent's exit code for input it refused: restarting cannot help


@dataclass(frozen=True)
class RestartPolicy:
    """``on-failure``: a robot that crashed (exit code other than 0 and 2, its record not
    finished) is started again with ``--resume``, at most ``max_restarts`` times."""

    mode: str = "off"
    max_restarts: int = 3

    def allows(self, agent: AgentProcess) -> bool:
        return self.mode == "on-failure" and len(agent.runs) < self.max_restarts


@dataclass
class AgentProcess:
    """One robot's process, restarted in place: ``runs`` holds how each earlier one ended."""

    robot: int
    command: list[str]
    log_path: Path
    listen: str = ""                # its zenoh endpoint (for a rogue peer under test)
    proc: subprocess.Popen | None = None
    reader: threading.Thread | None = None
    last: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    runs: list[dict[str, Any]] = field(default_factory=list)
    settled: bool = False           # its end was seen (and a restart considered)

    def start(self, extra: list[str] = ()) -> None:
        with open(self.log_path, "a" if self.runs else "w") as log:
            self.proc = subprocess.Popen([*self.command, *extra], stdout=subprocess.PIPE,
                                         stderr=log, text=True, start_new_session=True)
        self.error, self.settled = "", False
        self.reader = threading.Thread(target=_read_progress, args=(self, self.proc), daemon=True)
        self.reader.start()

    def crashed(self, status: str | None) -> bool:
        """Whether the process ended in failure (its record, if any, says ``status``)."""
        code = self.proc.returncode
        return code not in (0, None) and status != "finished"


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
    restart: RestartPolicy | None = None,
    keys: Path | None = None,
    extra_peers: int = 0,
) -> tuple[int, list[dict[str, Any]]]:
    """Run a swarm to the end (or until ``timeout`` wall seconds, or ``cancel`` is set: then its
    agents are stopped and it counts as failed); returns (exit code, the agents' records).

    Agents stop, checkpointing, when this process is gone (``--parent-pid``), and report a
    failure's reason on their progress pipe, which is printed even when their log's disk is
    full. Each robot signs with its key from ``keys`` (a folder of ``roster.json`` and
    ``robotI.key``, see :mod:`swarm.exchange.credentials`); without, new credentials are made in
    ``out/keys``. ``extra_peers``: members beyond its robots that each robot waits for before it
    starts (a test's silent member, say)."""
    out.mkdir(parents=True, exist_ok=True)
    if keys is None:
        keys = provision(out / "keys", [f"robot{i}" for i in range(robots)]).parent
    check_keys(keys, robots)
    ready = warm()  # compiled once here (the first run on a machine), not by every agent
    if echo and ready > 5.0:
        print(f"the learner's kernels compiled in {ready:.0f} s (once on this machine)",
              file=sys.stderr, flush=True)
    agents = _start_agents(robots, agent_args, out, swarm_id, keys, rerun, extra_peers)
    interrupted = _supervise(agents, out, swarm_id, restart or RestartPolicy(), echo, timeout,
                             cancel)
    for a in agents:
        a.reader.join(timeout=2.0)
    if echo:
        _show(agents, final=True)
    records = [_record(out, a) for a in agents]
    if rerun:
        _merge_recording(out, agents, agent_args["map"], Path(rerun))
    failed = interrupted or any(r["status"] in ("crashed", "missing") for r in records)
    return (1 if failed else 0), records


def _start_agents(robots: int, agent_args: dict[str, Any], out: Path, swarm_id: str, keys: Path,
                  rerun: str, extra_peers: int) -> list[AgentProcess]:
    """Start every robot's process on its own local endpoints; write their pids."""
    endpoints = local_endpoints(robots)
    agents: list[AgentProcess] = []
    try:
        for robot in range(robots):
            args = {**agent_args, "swarm_id": swarm_id, "out": str(out),
                    "expect_peers": robots - 1 + extra_peers, "listen": endpoints[robot].listen,
                    "connect": ",".join(endpoints[robot].connect),
                    "key": str(keys / f"robot{robot}.key"), "roster": str(keys / ROSTER),
                    "rerun": str(out / f"robot{robot}.rrd") if rerun else None,
                    "parent_pid": os.getpid()}
            agents.append(AgentProcess(robot, agent_command(robot, args),
                                       out / f"robot{robot}.log", endpoints[robot].listen))
            agents[-1].start()
        _write_pids(out, swarm_id, agents)
    except BaseException:              # a full disk, say: no agent is left running unwatched
        stop(agents)
        raise
    return agents


def _merge_recording(out: Path, agents: list[AgentProcess], map_name: str, to: Path) -> None:
    """Join the robots' recordings and the layout (blueprint) into one file."""
    from swarm.view import save_blueprint
    from swarm.world.maps import load_map

    layout = save_blueprint(out / "blueprint.rbl", [f"robot{a.robot}" for a in agents],
                            load_map(map_name))
    parts = [p for a in agents for p in recording_parts(out / f"robot{a.robot}.rrd")]
    merge_recordings(parts + [layout], to)


def check_keys(keys: Path, robots: int) -> None:
    """Raise FileNotFoundError unless ``keys`` has the roster and robot0..robot(N-1)'s keys."""
    for name in [ROSTER, *(f"robot{i}.key" for i in range(robots))]:
        if not (keys / name).is_file():
            raise FileNotFoundError(f"no {name} in {keys}")


def _supervise(agents: list[AgentProcess], out: Path, swarm_id: str, policy: RestartPolicy,
               echo: bool, timeout: float | None, cancel: threading.Event | None) -> bool:
    """Watch the agents until all have ended, restarting crashed ones as ``policy`` says;
    True if it was stopped (timeout, ``cancel``, Ctrl-C) before they ended."""
    deadline = time.monotonic() + timeout if timeout else None
    try:
        while True:
            for a in agents:
                if a.proc.poll() is None or a.settled:
                    continue
                a.settled = True
                if policy.allows(a) and _restartable(a, out):
                    _restart(a, agents, out)
                    _write_pids(out, swarm_id, agents)
            if all(a.proc.poll() is not None for a in agents):
                return False
            if (deadline and time.monotonic() > deadline) or (cancel and cancel.is_set()):
                return True
            if echo:
                _show(agents)
            time.sleep(0.5)
    except KeyboardInterrupt:
        return True
    finally:
        stop(agents)


def _restartable(agent: AgentProcess, out: Path) -> bool:
    if agent.proc.returncode == REFUSED:
        return False
    agent.reader.join(timeout=2.0)          # its last lines (an error) are read
    return agent.crashed(_saved_status(out, agent.robot))


def _restart(agent: AgentProcess, agents: list[AgentProcess], out: Path) -> None:
    """Start a crashed agent again, from its checkpoint if it has one, expecting only the peers
    that are still running (those that ended will not come back; one that ends while it starts
    holds a resumed robot no longer than ``peer_grace``)."""
    agent.runs.append({"exit_code": agent.proc.returncode, "reason": agent.error,
                       "sim_time": agent.last.get("t", 0.0)})
    live = sum(1 for a in agents if a is not agent and a.proc.poll() is None)
    extra = ["--expect-peers", str(live)]
    if robot_path(out, agent.robot).exists():
        extra.append("--resume")
    agent.start(extra)


def _write_pids(out: Path, swarm_id: str, agents: list[AgentProcess]) -> None:
    write_atomic(out / "launch.json", json.dumps(
        {"swarm_id": swarm_id, "pids": {f"robot{a.robot}": a.proc.pid for a in agents},
         "restarts": {f"robot{a.robot}": len(a.runs) for a in agents if a.runs},
         "listen": {f"robot{a.robot}": a.listen for a in agents}}).encode())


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


def _read_progress(agent: AgentProcess, proc: subprocess.Popen) -> None:
    for line in proc.stdout:
        try:
            item = json.loads(line)
        except ValueError:
            continue
        if not isinstance(item, dict):
            continue
        if "error" in item:
            agent.error = str(item["error"])
        elif "goals" in item:                            # not a membership line
            agent.last = item


def _saved_status(out: Path, robot: int) -> str | None:
    try:
        return json.loads((out / f"robot{robot}.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None


def _record(out: Path, agent: AgentProcess) -> dict[str, Any]:
    path = out / f"robot{agent.robot}.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        record = {"robot": agent.robot, "status": "missing", "goal_times": [], "goals": 0}
    record["exit_code"] = agent.proc.returncode
    if agent.crashed(record.get("status")):
        record["status"] = "crashed"
    if agent.error:
        record["reason"] = agent.error
    if agent.runs:
        record["restarts"] = agent.runs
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
    """Join the agents' recordings (and a blueprint) into one file with ``rerun rrd optimize``,
    which also packs the many small chunks the agents sent into fewer (a third smaller)."""
    parts = [p for p in parts if p.exists() and p.stat().st_size > 0]
    if not parts:
        return
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    target.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([exe, "rrd", "optimize", *map(str, parts), "-o", str(target)], check=True,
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
