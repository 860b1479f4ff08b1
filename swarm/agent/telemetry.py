"""What an agent shows the rerun viewer, on a sim-time timeline.

Every agent of a run writes the same application and recording id to its own ``.rrd`` file (and,
when a run is watched live, to the viewer); the launcher merges the files into one recording with
the blueprint of :mod:`swarm.view`. Entity paths, in metres with north up:

- ``terrain`` and ``truth`` (static): the map as it looks and its true passability (greys);
- ``legend`` (static): what the colours, greys and marks mean, as Markdown;
- ``robots/{id}/``: ``trajectory``, ``path`` (the planned one), ``pose`` (an arrow), ``start``,
  ``goals`` (reached, next, later), ``belief`` (expected passability of every cell, in the greys
  of ``truth``), the time series of :data:`SERIES` and ``events`` (a text log).

Each robot has its own colour (:func:`swarm.world.render.robot_colour`) on everything it logs,
and its id as the name of its series. Calls are batched where they come often (poses, series,
belief images): one log call costs about 40 us alone, and several times that between physics
steps (the interpreter's caches run cold), against about 20 us an image sent in a batch of 10.
"""

from __future__ import annotations

import re
import time as wallclock
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from swarm.world.maps import Map
from swarm.world.render import kp_grey, robot_colour

APPLICATION_ID = "swarm"
TIMELINE = "sim_time"
TRAJECTORY_EVERY = 8        # poses between re-logs of the whole trajectory (its size grows)
BATCH = 100                 # points of a time series (poses, belief images) sent together ...
BATCH_WALL = 0.5            # ... or after this many wall seconds (a run watched at --pace 1)
ARROW_M = 2.0               # length of the pose arrow
SERIES = {
    "forest/best": "forest: best tree's fitness",
    "forest/mean": "forest: mean fitness of its trees",
    "forest/size": "forest: mean tree size (nodes)",
    "accuracy": "belief accuracy (share of cells right)",
    "samples": "samples learned",
    "adopted": "trees adopted from peers",
}
"""Time series under ``robots/{id}/``, with the title of their plot."""
MAP_LAYERS = ("trajectory", "path", "goals", "start", "pose")
"""What each robot shows on the map, under ``robots/{id}/``, bottom layer first."""
LEGEND = """\
**Map**: each robot in its own colour. Thick line: the way it went; thin line: the path it plans;
arrow: where it is and heads; square: its start; dots: its goals (large: the next one,
faint: reached).

**Greys** (true passability and each robot's belief of it): white Kp 1 (full speed),
light grey 0.5, dark grey 0.1, black 0 (a wall). A belief is the Kp the robot expects of each
cell from what its forest predicts.

**Plots**: one line per robot, in its colour, against sim time.
"""


class Telemetry(Protocol):
    """What the agent loop tells its telemetry; :class:`Recorder` and :class:`NullRecorder`."""

    def terrain(self, m: Map) -> None:
        """The map: its looks, its true passability, where the robot's belief is drawn."""

    def task(self, start: tuple[float, float], goals: Sequence[tuple[float, float]]) -> None:
        """The robot's start and goals, before it moves."""

    def goal_reached(self, time: float, reached: int) -> None:
        """The first ``reached`` goals are reached."""

    def pose(self, time: float, x: float, y: float, yaw: float) -> None: ...

    def path(self, time: float, waypoints: np.ndarray) -> None: ...

    def belief(self, time: float, expected_kp: np.ndarray) -> None: ...

    def forest(self, time: float, best: float, mean: float, size: float) -> None: ...

    def learning(self, time: float, accuracy: float, samples: int, adopted: int) -> None: ...

    def event(self, time: float, text: str) -> None: ...

    def close(self) -> None: ...


class NullRecorder:
    """Telemetry off: every call does nothing."""

    def terrain(self, m: Map) -> None:
        pass

    def task(self, start: tuple[float, float], goals: Sequence[tuple[float, float]]) -> None:
        pass

    def goal_reached(self, time: float, reached: int) -> None:
        pass

    def pose(self, time: float, x: float, y: float, yaw: float) -> None:
        pass

    def path(self, time: float, waypoints: np.ndarray) -> None:
        pass

    def belief(self, time: float, expected_kp: np.ndarray) -> None:
        pass

    def forest(self, time: float, best: float, mean: float, size: float) -> None:
        pass

    def learning(self, time: float, accuracy: float, samples: int, adopted: int) -> None:
        pass

    def event(self, time: float, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def image_transform(m: Map, north_up: bool):
    """Where an image of ``m`` (its top row the +y edge) lies in metres. ``north_up``: for an
    image at the root, drawn in the viewer's 2D space whose y axis points down; otherwise for an
    image under ``robots``, whose own transform already turns +y up."""
    import rerun as rr

    rows = m.shape[0]
    top = m.origin[1] + rows * m.cell_size
    if north_up:
        return rr.Transform3D(translation=[m.origin[0], -top, 0.0],
                              scale=[m.cell_size, m.cell_size, 1.0])
    return rr.Transform3D(translation=[m.origin[0], top, 0.0],
                          scale=[m.cell_size, -m.cell_size, 1.0])


def recording_parts(path: str | Path) -> list[Path]:
    """A robot's recording files: ``path`` and, after each resume, ``STEM.partK.rrd``.

    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> for _ in range(3): _ = next_recording_part(folder / "robot1.rrd").write_bytes(b"rrd")
    >>> [p.name for p in recording_parts(folder / "robot1.rrd")]
    ['robot1.rrd', 'robot1.part2.rrd', 'robot1.part3.rrd']
    """
    path = Path(path)
    return [path, *(p for _, p in _numbered_parts(path))]


def _numbered_parts(path: Path) -> list[tuple[int, Path]]:
    """``(K, STEM.partK.rrd)`` of every part there, by K."""
    part = re.compile(rf"{re.escape(path.stem)}\.part(\d+){re.escape(path.suffix)}")
    found = (part.fullmatch(p.name) for p in path.parent.glob(f"{path.stem}.part*"))
    return sorted((int(m[1]), path.with_name(m[0])) for m in found if m)


def next_recording_part(path: str | Path) -> Path:
    """Where a resumed robot records: ``path`` if it holds nothing yet, else its next part (a
    resume must not overwrite what the robot recorded before its stop)."""
    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return path
    last = max((k for k, _ in _numbered_parts(path)), default=1)
    return path.with_name(f"{path.stem}.part{last + 1}{path.suffix}")


class Recorder:
    """Logs one robot to a rerun recording saved at ``path`` (and streamed to ``connect``, a
    viewer's ``rerun+http://.../proxy`` URL, when given)."""

    def __init__(self, path: str | Path, recording_id: str, robot_id: str, robot: int = 0,
                 connect: str | None = None) -> None:
        import rerun as rr

        self._rr = rr
        self._id = robot_id
        self._root = f"robots/{robot_id}"
        self._colour = robot_colour(robot)
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        if connect:
            self._rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(connect))
        else:
            self._rec.save(str(path))
        self._goals: list[tuple[float, float]] = []
        self._trajectory: list[tuple[float, float]] = []
        self._time = 0.0                        # of the latest pose
        self._poses: list[tuple[float, float, float, float]] = []
        self._series: dict[str, list[tuple[float, float]]] = {name: [] for name in SERIES}
        self._beliefs: list[tuple[float, np.ndarray]] = []
        self._strips: dict[str, list[tuple[float, np.ndarray]]] = {"trajectory": [], "path": []}
        self._sent = wallclock.monotonic()
        self._style()

    def _log(self, entity: str, data, time: float | None = None) -> None:
        """Log under this robot's entity; static without a ``time``."""
        if time is None:
            self._rec.log(f"{self._root}/{entity}", data, static=True)
        else:
            self._rec.set_time(TIMELINE, duration=time)
            self._rec.log(f"{self._root}/{entity}", data)

    def _style(self) -> None:
        """Colours, widths and names, logged once: every later log is only positions or values."""
        rr, colour = self._rr, self._colour
        self._rec.log("robots", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        self._log("trajectory", rr.LineStrips2D.from_fields(colors=[colour], radii=[0.12]))
        self._log("path", rr.LineStrips2D.from_fields(colors=[[*colour, 150]], radii=[0.07]))
        self._log("pose", rr.Arrows2D.from_fields(colors=[colour], radii=[0.25],
                                                   labels=[self._id], show_labels=True))
        for name in SERIES:
            self._log(name, rr.SeriesLines(colors=[colour], names=[self._id], widths=[2.0]))

    def terrain(self, m: Map) -> None:
        """The map's looks and true passability (static, shared by every robot) and where this
        robot's belief is drawn."""
        rr = self._rr
        looks = np.clip(m.appearance[..., :3] * 255, 0, 255).astype(np.uint8)
        for entity, image in (("terrain", looks), ("truth", kp_grey(m.kp))):
            self._rec.log(entity, rr.Image(np.ascontiguousarray(image[::-1])), static=True)
            self._rec.log(entity, image_transform(m, north_up=True), static=True)
        self._rec.log("legend", rr.TextDocument(LEGEND, media_type="text/markdown"), static=True)
        self._log("belief", image_transform(m, north_up=False))

    def task(self, start: tuple[float, float], goals: Sequence[tuple[float, float]]) -> None:
        rr = self._rr
        self._log("start", rr.Boxes2D(centers=[start[:2]], half_sizes=[[0.6, 0.6]],
                                      colors=[self._colour], radii=[0.1]))
        # the label on a point: a box's label lands mirrored under the north-up flip (rerun 0.41)
        self._log("start", rr.Points2D([start[:2]], colors=[self._colour], radii=[0.1],
                                       labels=[f"{self._id} start"]))
        self._goals = [tuple(g) for g in goals]
        self.goal_reached(0.0, 0)

    def goal_reached(self, time: float, reached: int) -> None:
        """Goals drawn by state: reached (small, faint, no label), next (large), later."""
        states = ["reached" if k < reached else "next" if k == reached else "later"
                  for k in range(len(self._goals))]
        alpha = {"reached": 90, "next": 255, "later": 170}
        radius = {"reached": 0.35, "next": 0.8, "later": 0.5}
        self._log("goals", self._rr.Points2D(
            self._goals, colors=[[*self._colour, alpha[s]] for s in states],
            radii=[radius[s] for s in states],
            labels=[f"{self._id} goal {k + 1}: {s}" if s != "reached" else ""
                    for k, s in enumerate(states)]), time)

    def pose(self, time: float, x: float, y: float, yaw: float) -> None:
        """The robot's heading arrow (sent in batches) and its trajectory."""
        self._poses.append((time, x, y, yaw))
        self._trajectory.append((x, y))
        self._time = time
        if len(self._trajectory) % TRAJECTORY_EVERY == 1:
            self._strips["trajectory"].append((time, np.array(self._trajectory)))
        self._send_if_due()

    def path(self, time: float, waypoints: np.ndarray) -> None:
        self._strips["path"].append((time, np.array(waypoints, dtype=float).reshape(-1, 2)))
        self._send_if_due()

    def belief(self, time: float, expected_kp: np.ndarray) -> None:
        """Expected passability of every cell, in the greys of the true map."""
        self._beliefs.append((time, kp_grey(expected_kp)[::-1]))
        self._send_if_due()

    def forest(self, time: float, best: float, mean: float, size: float) -> None:
        """Best and mean fitness and mean tree size of the forest."""
        for name, value in (("forest/best", best), ("forest/mean", mean), ("forest/size", size)):
            self._series[name].append((time, value))
        self._send_if_due()

    def learning(self, time: float, accuracy: float, samples: int, adopted: int) -> None:
        """Belief accuracy, samples learned and trees adopted so far."""
        for name, value in (("accuracy", accuracy), ("samples", samples), ("adopted", adopted)):
            self._series[name].append((time, float(value)))
        self._send_if_due()

    def event(self, time: float, text: str) -> None:
        self._log("events", self._rr.TextLog(f"{self._id}: {text}", color=self._colour), time)

    def close(self) -> None:
        if self._trajectory:
            self._strips["trajectory"].append((self._time, np.array(self._trajectory)))
        self._send()
        self._rec.flush()

    def _send_if_due(self) -> None:
        longest = max(len(self._poses), len(self._beliefs),
                      *(len(v) for v in self._strips.values()),
                      *(len(v) for v in self._series.values()))
        if longest >= BATCH or wallclock.monotonic() - self._sent >= BATCH_WALL:
            self._send()

    def _send(self) -> None:
        """Send the poses, belief images, strips and series points gathered so far, one columnar
        send per entity."""
        rr = self._rr
        self._sent = wallclock.monotonic()
        if self._poses:
            t, x, y, yaw = np.array(self._poses).T
            self._poses = []
            self._rec.send_columns(
                f"{self._root}/pose", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                columns=rr.Arrows2D.columns(
                    origins=np.stack([x, y], axis=1),
                    vectors=ARROW_M * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)))
        if self._beliefs:
            times, images = zip(*self._beliefs, strict=True)
            self._beliefs = []
            height, width = images[0].shape
            form = rr.components.ImageFormat(width=width, height=height, color_model="L",
                                             channel_datatype="U8")
            self._rec.send_columns(
                f"{self._root}/belief", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                columns=rr.Image.columns(buffer=np.stack(images).reshape(len(images), -1),
                                         format=[form] * len(images)))
        for name, strips in self._strips.items():
            if strips:
                times, lines = zip(*strips, strict=True)
                strips.clear()
                self._rec.send_columns(
                    f"{self._root}/{name}", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                    columns=rr.LineStrips2D.columns(strips=lines).partition([1] * len(lines)))
        for name, points in self._series.items():
            if points:
                t, values = np.array(points).T
                points.clear()
                self._rec.send_columns(f"{self._root}/{name}",
                                       indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                                       columns=rr.Scalars.columns(scalars=values))
