"""A testbed of network namespaces (deploy/netns/testbed.sh) for the multi-host tests.

Skipped, with the reason, where this machine cannot make network namespaces (not root, no
iproute2/openssl, or `ip netns add` refused, as in many containers), unless
``SWARM_REQUIRE_NETNS=1`` (set by .ci/run): then that reason is a failure, so that a CI that
cannot run them is never green without them.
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
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TESTBED = ROOT / "deploy" / "netns" / "testbed.sh"
HERE = Path(__file__).parent


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None if they can."""
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to make network namespaces"
    for tool in ("ip", "openssl", "setsid"):
        if shutil.which(tool) is None:
            return f"needs {tool}"
    probe = f"swprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` fails here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


_REASON = netns_unavailable()


class Child:
    """A process started on one testbed host; its JSON stdout lines are collected."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                      text=True, env=env, start_new_session=True)
        self.lines: list[dict] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            with contextlib.suppress(ValueError):
                self.lines.append(json.loads(line))

    def find(self, ev: str, after: float = 0.0, **match) -> dict | None:
        for item in list(self.lines):
            if item.get("ev") == ev and item.get("t", 0.0) >= after and all(
                    item.get(k) == v for k, v in match.items()):
                return item
        return None

    def wait_for(self, ev: str, timeout: float, after: float = 0.0, **match) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            found = self.find(ev, after, **match)
            if found:
                return found
            time.sleep(0.05)
        raise AssertionError(f"no {ev} {match} after {after} within {timeout} s: {self.lines}")

    def stop(self) -> int | None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        self._reader.join(2)
        return self.popen.returncode


class Testbed:
    """One testbed: its state folder, the script's subcommands, children, and the final check
    that nothing of it is left."""

    def __init__(self, state: Path) -> None:
        self.state = state
        self.children: list[Child] = []
        self.prefix = ""
        self.pids: list[int] = []

    def run(self, *args: str, env: dict[str, str] | None = None, timeout: float = 60) -> str:
        full = {**os.environ, "STATE": str(self.state), **(env or {})}
        done = subprocess.run(["bash", str(TESTBED), *args], capture_output=True, text=True,
                              env=full, timeout=timeout)
        assert done.returncode == 0, f"testbed {args}: {done.stdout}\n{done.stderr}"
        return done.stdout

    def up(self, **settings: object) -> None:
        self.run("up", env={k.upper(): str(v) for k, v in settings.items()})
        lines = (self.state / "state").read_text().split("\n")
        self.prefix = next(line.split()[1] for line in lines if line.startswith("prefix "))
        self.pids = [int(line.split()[2]) for line in lines if line.startswith("pid ")]

    def spawn(self, host: int, *argv: str) -> Child:
        env = {**os.environ, "STATE": str(self.state), "PYTHONPATH": str(ROOT)}
        child = Child(["bash", str(TESTBED), "exec", str(host), *argv], env)
        self.children.append(child)
        return child

    def python(self, host: int, script: str, *args: str) -> Child:
        return self.spawn(host, sys.executable, str(HERE / script), *args)

    @property
    def client_config(self) -> str:
        return str(self.state / "etc" / "client.json5")

    def link(self, host: int, up: bool) -> float:
        self.run("heal" if up else "cut", str(host))
        return time.time()

    def wait(self, timeout: float) -> str:
        return self.run("wait", str(int(timeout)), timeout=timeout + 10)

    def records(self) -> dict[int, dict]:
        return {int(p.stem[5:]): json.loads(p.read_text())
                for p in sorted((self.state / "out").glob("robot*.json"))}

    def progress(self, robot: int) -> list[dict]:
        """The agent's progress lines (its log), each {"robot", "t", "goals", ...}."""
        path = self.state / f"robot{robot}.log"
        lines = []
        for line in path.read_text().splitlines() if path.exists() else []:
            try:
                item = json.loads(line)
            except ValueError:
                continue
            if "t" in item:
                lines.append(item)
        return lines

    def wait_membership(self, robot: int, event: str, peer: str, timeout: float,
                        after: float = -1.0) -> float:
        """The sim time at which ``robot`` saw ``peer`` join or leave (``event``), after sim
        time ``after``: the agent's own view, from its log."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in self.progress(robot):
                if line.get("event") == event and line.get("peer") == peer and line["t"] > after:
                    return line["t"]
            time.sleep(0.05)
        raise AssertionError(f"robot{robot} did not see {peer} {event} in {timeout} s")

    def wait_sim_time(self, robot: int, t: float, timeout: float) -> float:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            lines = self.progress(robot)
            if lines and lines[-1]["t"] >= t:
                return time.time()
            time.sleep(0.05)
        raise AssertionError(f"robot{robot} did not reach sim time {t} in {timeout} s")

    def down_and_check(self) -> None:
        for child in self.children:
            child.stop()
        if (self.state / "state").exists():
            self.run("down", timeout=60)
        if not self.prefix:
            return
        netns = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert self.prefix not in netns, f"namespaces left: {netns}"
        links = subprocess.run(["ip", "-br", "link"], capture_output=True, text=True).stdout
        assert self.prefix not in links, f"interfaces left in the root namespace: {links}"
        for pid in self.pids + [c.popen.pid for c in self.children]:
            assert not Path(f"/proc/{pid}").exists() or _zombie(pid), f"process {pid} left"


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except OSError:
        return True


REQUIRED = os.environ.get("SWARM_REQUIRE_NETNS") == "1"


@pytest.fixture
def testbed(tmp_path):
    if _REASON is not None:
        if REQUIRED:
            pytest.fail(f"SWARM_REQUIRE_NETNS=1 but {_REASON}", pytrace=False)
        pytest.skip(_REASON)
    bed = Testbed(tmp_path / "testbed")
    try:
        yield bed
    finally:
        bed.down_and_check()
