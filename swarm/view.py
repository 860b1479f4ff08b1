"""Watching a swarm in rerun: the layout of every recording, and the viewer that shows it.

The layout (a rerun blueprint) is fixed, so that a recording opens the same way at every load:
the map with every robot's trajectory, planned path, pose, start and goals; under it the true
passability beside each robot's belief; on the right one plot per quantity with every robot on
it, and the event log. A viewer is rerun's native one where there is a display, else its web
viewer served on 127.0.0.1 (a URL to open in a browser). Both listen on 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from swarm.agent.telemetry import APPLICATION_ID, MAP_LAYERS, SERIES, TIMELINE
from swarm.exchange.config import free_ports
from swarm.world.maps import Map

RRD_MAGIC = b"RRF2"          # the first bytes of a rerun recording
VIEWER_START = 30.0          # wall seconds a viewer may take to listen
NATIVE_GRACE = 3.0           # wall seconds in which a native viewer that cannot draw stops
UNIT_RANGE = ("forest/best", "forest/mean", "accuracy")   # plotted on 0..1


class ViewerError(Exception):
    """A viewer that cannot start, or a file it cannot show: one line for the user."""


def blueprint(robot_ids: Sequence[str], m: Map):
    """The layout of a recording of ``robot_ids`` on map ``m``."""
    import rerun as rr
    import rerun.blueprint as rrb

    x0, x1, y0, y1 = m.extent
    bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])   # the view's y points down
    the_map = rrb.Spatial2DView(
        name="map: trajectory (thick), planned path (thin), pose (arrow), start (square), "
             "goals (large: next, faint: reached)",
        origin="/", visual_bounds=bounds,
        contents=["/terrain", *(f"/robots/{r}/{layer}" for layer in MAP_LAYERS
                                for r in robot_ids)])
    truth = rrb.Spatial2DView(name="true Kp", origin="/", visual_bounds=bounds,
                              contents=["/truth"])
    beliefs = [rrb.Spatial2DView(name=f"{r} belief", origin="/", visual_bounds=bounds,
                                 contents=[f"/robots/{r}/belief", f"/robots/{r}/trajectory",
                                           f"/robots/{r}/pose"])
               for r in robot_ids]
    whole_run = rrb.TimeAxis(view_range=rr.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()))
    plots = [rrb.TimeSeriesView(name=title, origin="/",
                                contents=[f"/robots/{r}/{name}" for r in robot_ids],
                                plot_legend=rrb.PlotLegend(corner="RightBottom", visible=True),
                                axis_x=whole_run,
                                axis_y=rrb.ScalarAxis(range=(0.0, 1.0)) if name in UNIT_RANGE
                                else None)
             for name, title in SERIES.items()]
    events = rrb.TextLogView(name="events", origin="/robots")
    legend = rrb.TextDocumentView(name="legend", origin="/legend")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(the_map, rrb.Grid(truth, *beliefs, grid_columns=min(4, len(beliefs) + 1)),
                         row_shares=[3, 1.2]),
            rrb.Vertical(rrb.Grid(*plots, grid_columns=2),
                         rrb.Horizontal(events, legend, column_shares=[3, 2]), row_shares=[3, 1]),
            column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def save_blueprint(path: Path, robot_ids: Sequence[str], m: Map) -> Path:
    """Write the layout as a rerun blueprint file (``.rbl``), to merge into a recording."""
    blueprint(robot_ids, m).save(APPLICATION_ID, str(path))
    return path


def send_blueprint(connect: str, recording_id: str, robot_ids: Sequence[str], m: Map) -> None:
    """Make the layout the active one of a viewer that a run streams to."""
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.connect_grpc(connect)
    rec.send_blueprint(blueprint(robot_ids, m), make_active=True, make_default=True)
    rec.flush()
    rec.disconnect()


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_exe() -> str:
    """The rerun viewer's own binary in the rerun-cli package that rerun-sdk installs (the
    ``rerun`` script is a Python wrapper that starts it as a child, which would outlive a stopped
    wrapper)."""
    spec = importlib.util.find_spec("rerun_cli")
    binary = Path(spec.origin).with_name("rerun") if spec and spec.origin else None
    if binary is None or not binary.exists():
        raise ViewerError("rerun-sdk's viewer (the rerun_cli package) is not installed")
    return str(binary)


@dataclass
class Viewer:
    """A running rerun viewer: ``connect`` is where SDKs stream to, ``url`` what a browser opens
    (empty for the native viewer)."""

    proc: subprocess.Popen
    connect: str
    url: str = ""
    log: Any = None         # the file that takes what the viewer prints

    def error(self) -> str:
        """The last line the viewer printed (why it stopped), without its colour codes."""
        self.log.seek(0)
        lines = self.log.read().decode(errors="replace").strip().splitlines()
        if not lines:
            return f"exit code {self.proc.poll()}"
        return re.sub(r"\x1b\[[0-9;]*m", "", lines[-1])

    def wait_for_port(self, port: int) -> None:
        end = time.monotonic() + VIEWER_START
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise ViewerError(f"the rerun viewer stopped: {self.error()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    return
            time.sleep(0.1)
        raise ViewerError(f"the rerun viewer did not listen on port {port} in "
                          f"{VIEWER_START:.0f} s")

    def announce(self, what: str) -> None:
        """Tell the user where to look."""
        if self.url:
            print(f"{what}: open {self.url} in a browser (a web viewer on 127.0.0.1; Ctrl-C "
                  "stops it)", flush=True)
        else:
            print(f"{what}: in the rerun viewer's window (close it to stop)", flush=True)

    def wait(self) -> None:
        """Until the viewer is closed (the native window) or Ctrl-C."""
        with contextlib.suppress(KeyboardInterrupt):
            self.proc.wait()

    def keep_open(self) -> None:
        """After a live run: the viewer stays until the user is done with it."""
        where = self.url or "the rerun viewer's window"
        print(f"the run is over; the viewer stays open at {where} until "
              f"{'Ctrl-C' if self.url else 'you close it'}", flush=True)
        self.wait()

    def stop(self) -> None:
        """Stop the viewer (SIGTERM, then SIGKILL after 10 s)."""
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def start_viewer(files: Sequence[Path] = (), web: bool | None = None) -> Viewer:
    """Start a viewer of ``files`` (and of what SDKs stream to it): native where there is a
    display, unless ``web``; the web viewer otherwise, or when the native one cannot draw there
    (it stops at once, e.g. on a graphics driver without what it needs). Returns once it listens.
    """
    if web or (web is None and not has_display()):
        return _start(files, web=True)
    try:
        native = _start(files, web=False)
        native.proc.wait(timeout=NATIVE_GRACE)
        reason = f"the native rerun viewer stopped: {native.error()}"
    except subprocess.TimeoutExpired:
        return native
    except ViewerError as exc:
        reason = str(exc)
    print(f"{reason}; serving the web viewer instead", file=sys.stderr, flush=True)
    return _start(files, web=True)


def _start(files: Sequence[Path], web: bool) -> Viewer:
    grpc, page = free_ports(2)
    connect = f"rerun+http://127.0.0.1:{grpc}/proxy"
    cmd = [rerun_exe(), "--bind", "127.0.0.1", "--port", str(grpc)]
    url = ""
    if web:
        cmd += ["--serve-web", "--web-viewer-port", str(page)]
        url = f"http://127.0.0.1:{page}/?url={quote(connect, safe='')}"
    cmd += [str(f) for f in files]
    log = tempfile.TemporaryFile()   # noqa: SIM115 - the viewer's chatter, read if it fails
    # in the caller's process group: whatever stops the caller's group stops its viewer too
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log)
    viewer = Viewer(proc, connect, url, log)
    try:
        for port in (grpc, page) if web else (grpc,):
            viewer.wait_for_port(port)
    except ViewerError:
        viewer.stop()
        raise
    return viewer


def check_recording(path: Path) -> None:
    """Refuse, in one line, a file that is missing or is no rerun recording."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(RRD_MAGIC))
    except OSError as exc:
        raise ViewerError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head != RRD_MAGIC:
        raise ViewerError(f"{path} is not a rerun recording (.rrd)")
