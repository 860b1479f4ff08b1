"""Make docs/viewer.png, the README's picture of the viewer: the demo run (`swarm demo`: 3 robots
with exchange on bands, seed 0) in rerun's web viewer, as headless Chromium shows it once every
robot's way is on the map and every plot has a curve per robot.

    .venv/bin/python docs/make_viewer_screenshot.py [--rrd FILE.rrd] [--out docs/viewer.png]

Without --rrd it runs the demo first (about 20 s). Needs Debian's chromium (apt-get install
chromium) and the test extras (pip install -e '.[test]': playwright, pillow).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from swarm.screenshot import robots_missing, screenshot
from swarm.view import start_viewer
from swarm.world.render import robot_colour

ROBOTS = 3


def demo_recording(folder: Path) -> Path:
    """Run `swarm demo` in ``folder``; the path of its recording."""
    subprocess.run([str(Path(sys.executable).with_name("swarm")), "demo", "--quiet"], check=True,
                   cwd=folder, stdout=subprocess.DEVNULL)
    return folder / "runs" / "demo" / "demo.rrd"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rrd", type=Path, help="a recording of 3 robots (default: run the demo)")
    p.add_argument("--out", type=Path, default=Path(__file__).with_name("viewer.png"))
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds for the page")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        rrd = args.rrd or demo_recording(Path(folder))
        viewer = start_viewer([rrd], web=True)
        colours = [robot_colour(i) for i in range(ROBOTS)]
        try:
            pixels, seconds = screenshot(viewer.url, args.out, timeout=args.timeout,
                                         ready=lambda shot: not robots_missing(shot, colours))
        finally:
            viewer.stop()
    problems = robots_missing(pixels, colours)
    print(f"wrote {args.out} ({pixels.shape[1]} x {pixels.shape[0]} px) in {seconds:.0f} s"
          + (f"; missing: {problems}" if problems else ""))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
