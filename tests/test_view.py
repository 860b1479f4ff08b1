"""The layout of a recording and the viewer that shows it (real rerun processes on 127.0.0.1).

The viewer in a real browser is tests/test_browser.py."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from swarm.agent.telemetry import MAP_LAYERS, SERIES
from swarm.cli import main
from swarm.view import blueprint, start_viewer
from swarm.world.maps import load_map

ROBOTS = ["robot0", "robot1", "robot2"]


def views(node) -> list:
    """Every view under a blueprint or container, depth first."""
    if hasattr(node, "root_container"):
        return views(node.root_container)
    if hasattr(node, "class_identifier"):
        return [node]
    return [v for child in node.contents for v in views(child)]


def test_the_layout_shows_every_robot_on_the_map_its_belief_and_one_plot_per_quantity():
    found = views(blueprint(ROBOTS, load_map("bands")))
    spatial = [v for v in found if v.class_identifier == "2D"]
    (the_map,) = [v for v in spatial if "/terrain" in v.contents]
    for robot in ROBOTS:
        for layer in MAP_LAYERS:
            assert f"/robots/{robot}/{layer}" in the_map.contents
    assert [v.contents for v in spatial if "/truth" in v.contents] == [["/truth"]]
    beliefs = {v.name: v.contents for v in spatial if any("belief" in c for c in v.contents)}
    assert sorted(beliefs) == [f"{r} belief" for r in ROBOTS]
    for robot in ROBOTS:
        assert all(c.startswith(f"/robots/{robot}/") for c in beliefs[f"{robot} belief"])
    plots = {v.name: v.contents for v in found if v.class_identifier == "TimeSeries"}
    assert sorted(plots) == sorted(SERIES.values())
    for name, title in SERIES.items():
        assert plots[title] == [f"/robots/{r}/{name}" for r in ROBOTS]
    assert {v.class_identifier for v in found} >= {"TextLog", "TextDocument"}


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_a_web_viewer_serves_on_loopback_and_stops_with_its_children():
    viewer = start_viewer(web=True)
    try:
        page = int(viewer.url.split(":")[2].split("/")[0])
        grpc = int(viewer.connect.rsplit(":", 1)[1].split("/")[0])
        assert viewer.url.startswith("http://127.0.0.1:") and "rerun%2Bhttp" in viewer.url
        with urllib.request.urlopen(f"http://127.0.0.1:{page}/", timeout=10) as reply:
            assert reply.status == 200 and b"rerun" in reply.read().lower()
        assert listening(grpc)
    finally:
        viewer.stop()
    assert viewer.proc.poll() is not None
    assert not listening(page) and not listening(grpc)


def test_with_a_display_the_native_viewer_runs_and_where_it_cannot_the_web_viewer_does(
        monkeypatch, capsys):
    """A display that is no X server (nothing listens on :987): the native viewer stops at once,
    as it does on a graphics driver it cannot draw with, and the web viewer takes over."""
    assert not Path("/tmp/.X11-unix/X987").exists()
    monkeypatch.setenv("DISPLAY", ":987")
    viewer = start_viewer()
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        assert "serving the web viewer instead" in capsys.readouterr().err
    finally:
        viewer.stop()


@pytest.mark.parametrize("content, message", [(None, "cannot read"),
                                              (b"not a recording", "not a rerun recording")])
def test_view_refuses_what_is_no_recording_in_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "x.rrd"
    if content is not None:
        path.write_bytes(content)
    assert main(["view", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and str(path) in err


def test_swarm_view_prints_the_url_of_a_web_viewer_without_a_display_and_stops_on_sigterm(
        tmp_path):
    """The recording comes from a real launch (2 robots, 10 s of sim time)."""
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    swarm = str(Path(sys.executable).with_name("swarm"))
    made = subprocess.run([swarm, "launch", "-n", "2", "--map", "bands", "--mode", "solo",
                           "--time-limit", "10", "--out", str(out), "--rerun",
                           str(out / "run.rrd"), "--quiet"], capture_output=True, text=True,
                          timeout=120, env=env)
    assert made.returncode == 0, made.stderr
    assert f"swarm view {out / 'run.rrd'}" in made.stdout
    proc = subprocess.Popen([swarm, "view", str(out / "run.rrd")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert "open http://127.0.0.1:" in line, line + proc.stderr.read()
        url = line.split("open ", 1)[1].split()[0]
        with urllib.request.urlopen(url, timeout=10) as reply:
            assert reply.status == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        port = int(url.split(":")[2].split("/")[0])
        end = time.monotonic() + 10
        while listening(port) and time.monotonic() < end:
            time.sleep(0.1)
        assert not listening(port), "the viewer outlived `swarm view`"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def lines_until(proc: subprocess.Popen, text: str, timeout: float) -> list[str]:
    """The lines ``proc`` prints up to the first that contains ``text`` (read on a thread, so
    that the wait has a timeout)."""
    import queue
    import threading

    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout],
                     daemon=True).start()
    seen: list[str] = []
    end = time.monotonic() + timeout
    while not any(text in line for line in seen):
        try:
            seen.append(lines.get(timeout=max(0.0, end - time.monotonic())))
        except queue.Empty:
            raise AssertionError(f"no {text!r} in {seen} (exit code {proc.poll()})") from None
    return seen


def copy_of_stream(connect: str, path: Path) -> set[str]:
    """What a viewer at ``connect`` has: pulled into ``path`` by a second rerun (``--save``),
    stopped once the file stops growing; returns its entity paths and store kinds."""
    from rerun.chunk import RrdReader

    from swarm.exchange.config import free_ports
    from swarm.view import rerun_exe

    copier = subprocess.Popen([rerun_exe(), "--bind", "127.0.0.1", "--port", str(free_ports(1)[0]),
                               "--connect", connect, "--save", str(path), "--headless"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        size, end = -1, time.monotonic() + 60
        while time.monotonic() < end and not (size > 0 and path.stat().st_size == size):
            size = path.stat().st_size if path.exists() else -1
            time.sleep(1.0)
    finally:
        os.killpg(copier.pid, signal.SIGTERM)
        copier.wait(timeout=20)
    reader = RrdReader(path)
    kinds = {f"store:{s.kind}" for s in reader.recordings() + reader.blueprints()}
    return kinds | {chunk.entity_path for chunk in reader.stream()}


@pytest.mark.filterwarnings("ignore:RRD file has no footer")   # the copy is stopped, not closed
def test_launch_view_streams_the_run_and_its_layout_live_and_still_saves_the_recording(tmp_path):
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.Popen([str(Path(sys.executable).with_name("swarm")), "launch", "-n", "2",
                             "--map", "bands", "--mode", "solo", "--time-limit", "20", "--view",
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        seen = lines_until(proc, "the run is over", timeout=120)
        assert "watch the run live: open http://127.0.0.1:" in seen[0]
        url = seen[0].split("open ", 1)[1].split()[0]
        grpc = int(url.rsplit("%3A", 1)[1].split("%2F")[0])
        assert f"swarm view {out / 'swarm.rrd'}" in "".join(seen)
        assert (out / "swarm.rrd").read_bytes()[:4] == b"RRF2"
        live = copy_of_stream(f"rerun+http://127.0.0.1:{grpc}/proxy", tmp_path / "copy.rrd")
        assert {"store:recording", "store:blueprint", "/terrain", "/truth"} <= live
        for robot in ("robot0", "robot1"):
            assert {f"/robots/{robot}/{e}" for e in ("trajectory", "pose", "samples")} <= live
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        assert not listening(grpc), "the viewer outlived the launcher"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
