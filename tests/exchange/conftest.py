"""Spawning test processes (tests/exchange/node.py, `swarm router`) and cleaning them up by pid."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from swarm.exchange.credentials import provision

NODE = Path(__file__).with_name("node.py")
ROOT = Path(__file__).resolve().parents[2]
#: the members test agents may be (the flooder is none of them)
MEMBERS = ("a", "b", "c", "g", "v")


class Proc:
    """A child process whose JSON stdout lines are collected by a reader thread."""

    def __init__(self, argv: list[str]) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        # a file, so that a chatty child never blocks on a full pipe
        self._stderr = tempfile.TemporaryFile("w+")  # noqa: SIM115 - closed in stop()
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._stderr,
                                      text=True, env=env, start_new_session=True)  # fmt: skip
        self.lines: list[dict | str] = []
        self._new: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            try:
                item = json.loads(line)
            except ValueError:
                item = line.rstrip("\n")
            self.lines.append(item)
            self._new.put(item)

    def events(self, ev: str) -> list[dict]:
        return [x for x in list(self.lines) if isinstance(x, dict) and x.get("ev") == ev]

    def wait_for(self, predicate, timeout: float, what: str = "condition"):
        """Wait until ``predicate(self)`` is truthy; fail with the child's stderr otherwise."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            result = predicate(self)
            if result:
                return result
            if self.popen.poll() is not None and self._new.empty():
                result = predicate(self)
                if result:
                    return result
                break
            with contextlib.suppress(queue.Empty):
                self._new.get(timeout=0.05)
        raise AssertionError(f"timed out waiting for {what}; stderr:\n{self.stderr_tail()}")

    def stderr_tail(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read()[-3000:]

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, wait, SIGKILL if needed; returns the exit code."""
        self.signal(signal.SIGTERM)
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.popen.wait()
        self._reader.join(timeout=2.0)
        self._stderr.close()
        return self.popen.returncode


@pytest.fixture
def spawn(tmp_path):
    """``spawn(role, id=..., **options)`` starts node.py (an agent with its key of a roster of
    MEMBERS); ``spawn.router(port)`` a router."""
    procs: list[Proc] = []
    keys = provision(tmp_path / "keys", MEMBERS).parent

    def start(role: str, **options) -> Proc:
        argv = [sys.executable, str(NODE), role, "--keys", str(keys)]
        for key, value in options.items():
            if isinstance(value, list | tuple):
                value = ",".join(value)
            argv += [f"--{key}", str(value)]
        proc = Proc(argv)
        procs.append(proc)
        return proc

    def router(port: int) -> Proc:
        argv = [sys.executable, "-m", "swarm.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"]
        proc = Proc(argv)
        procs.append(proc)
        return proc

    start.router = router
    yield start
    for proc in procs:
        proc.stop(timeout=5.0)
