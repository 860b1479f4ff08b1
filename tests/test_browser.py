"""A real run's recording in rerun's web viewer, served by `swarm view` on 127.0.0.1 and looked at
in a real headless Chromium (Debian's package, which .ci/run installs; Playwright drives it)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.screenshot import chromium, robots_missing, screenshot
from swarm.world.render import robot_colour

ROBOTS = 3
SIZE = (1280, 800)      # a quarter of the pixels of 1600 x 1000 less: half the time when busy

if chromium() is None and not os.environ.get("CI"):
    pytest.skip("no chromium here (CI installs it): apt-get install chromium",
                allow_module_level=True)


@pytest.mark.timeout(360)  # 46 s idle; 159 s at load average 14, and CI's machine slows down
def test_the_web_viewer_shows_each_robots_way_on_the_map_and_one_curve_per_robot_per_plot(
        tmp_path):
    started = time.monotonic()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    swarm = str(Path(sys.executable).with_name("swarm"))
    rrd = tmp_path / "run.rrd"
    made = subprocess.run([swarm, "launch", "-n", str(ROBOTS), "--map", "bands", "--mode",
                           "exchange", "--seed", "1", "--time-limit", "90", "--out",
                           str(tmp_path / "run"), "--rerun", str(rrd), "--quiet"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert made.returncode == 0, made.stderr
    recorded = time.monotonic()
    proc = subprocess.Popen([swarm, "view", str(rrd), "--web"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert "open http://127.0.0.1:" in line, line + proc.stderr.read()
        url = line.split("open ", 1)[1].split()[0]
        colours = [robot_colour(i) for i in range(ROBOTS)]
        pixels, seconds = screenshot(url, tmp_path / "viewer.png", size=SIZE, settle=0,
                                     timeout=240, ready=lambda p: not robots_missing(p, colours))
        problems = robots_missing(pixels, colours)
        assert not problems, f"{tmp_path / 'viewer.png'}: {problems}"
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=20)
    print(f"recorded in {recorded - started:.0f} s ({rrd.stat().st_size / 1e6:.2f} MB), "
          f"shown in the browser in {seconds:.0f} s")
