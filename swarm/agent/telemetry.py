"""What an agent shows the rerun viewer, on a sim-time timeline.

Every agent of a run writes the same application and recording id to its own ``.rrd`` file; the
launcher merges them (``rerun rrd merge``) into the one recording ``rerun FILE.rrd`` opens.
Entity paths: ``terrain`` (static), ``robots/{id}/pose``, ``robots/{id}/trajectory``,
``robots/{id}/path``, ``robots/{id}/belief``, ``robots/{id}/forest/{best,mean,size}``,
``robots/{id}/events``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

APPLICATION_ID = "swarm"
TIMELINE = "sim_time"
TRAJECTORY_EVERY = 8        # poses between re-logs of the whole trajectory (its size grows)
POSE_BATCH = 20             # poses sent together (one columnar send costs about one log call)
FOREST_BATCH = 10           # forest fitness points sent together


class Recorder:
    """Logs one robot to a rerun recording saved at ``path``."""

    def __init__(self, path: str | Path, recording_id: str, robot_id: str) -> None:
        import rerun as rr

        self._rr = rr
        self._id = robot_id
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self._rec.save(str(path))
        self._trajectory: list[tuple[float, float]] = []
        self._poses: list[tuple[float, float, float, float]] = []
        self._forest: list[tuple[float, float, float, float]] = []

    def terrain(self, colours: np.ndarray, origin: tuple[float, float], cell_size: float) -> None:
        """The map as a static image, in world coordinates (row 0 is the -y edge)."""
        rr = self._rr
        self._rec.log("terrain", rr.Image(np.ascontiguousarray(colours[::-1])), static=True)
        rows = colours.shape[0]
        self._rec.log("terrain", rr.Transform3D(
            translation=[origin[0], origin[1] + rows * cell_size, 0.0],
            scale=[cell_size, -cell_size, 1.0]), static=True)

    def pose(self, time: float, x: float, y: float, yaw: float) -> None:
        """The robot's heading arrow (sent ``POSE_BATCH`` at a time) and its trajectory."""
        self._poses.append((time, x, y, yaw))
        self._trajectory.append((x, y))
        if len(self._poses) >= POSE_BATCH:
            self._send_poses()
        if len(self._trajectory) % TRAJECTORY_EVERY == 1:
            self._rec.set_time(TIMELINE, duration=time)
            strip = self._rr.LineStrips2D([self._trajectory])
            self._rec.log(f"robots/{self._id}/trajectory", strip)

    def _send_poses(self) -> None:
        if not self._poses:
            return
        rr = self._rr
        t, x, y, yaw = np.array(self._poses).T
        self._poses = []
        self._rec.send_columns(
            f"robots/{self._id}/pose",
            indexes=[rr.TimeColumn(TIMELINE, duration=t)],
            columns=rr.Arrows2D.columns(
                origins=np.stack([x, y], axis=1),
                vectors=0.6 * np.stack([np.cos(yaw), np.sin(yaw)], axis=1),
                labels=[self._id] * len(t)))

    def path(self, time: float, waypoints: np.ndarray) -> None:
        self._rec.set_time(TIMELINE, duration=time)
        self._rec.log(f"robots/{self._id}/path", self._rr.LineStrips2D([waypoints]))

    def belief(self, time: float, expected_kp: np.ndarray) -> None:
        """Expected passability of every cell as a grey image (white = Kp 1)."""
        self._rec.set_time(TIMELINE, duration=time)
        grey = (np.clip(expected_kp, 0.0, 1.0)[::-1] * 255).astype(np.uint8)
        self._rec.log(f"robots/{self._id}/belief", self._rr.Image(grey))

    def forest(self, time: float, best: float, mean: float, size: float) -> None:
        """Best and mean fitness and mean size of the forest (sent ``FOREST_BATCH`` at a time)."""
        self._forest.append((time, best, mean, size))
        if len(self._forest) >= FOREST_BATCH:
            self._send_forest()

    def _send_forest(self) -> None:
        if not self._forest:
            return
        rr = self._rr
        t, *series = np.array(self._forest).T
        self._forest = []
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        for name, values in zip(("best", "mean", "size"), series, strict=True):
            self._rec.send_columns(f"robots/{self._id}/forest/{name}", indexes=index,
                                   columns=rr.Scalars.columns(scalars=values))

    def event(self, time: float, text: str) -> None:
        self._rec.set_time(TIMELINE, duration=time)
        self._rec.log(f"robots/{self._id}/events", self._rr.TextLog(text))

    def close(self) -> None:
        self._send_poses()
        self._send_forest()
        self._rec.flush()


class NullRecorder:
    """Telemetry off: every call does nothing."""

    def __getattr__(self, name: str):
        return lambda *args, **kwargs: None
