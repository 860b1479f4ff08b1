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


class Recorder:
    """Logs one robot to a rerun recording saved at ``path``."""

    def __init__(self, path: str | Path, recording_id: str, robot_id: str) -> None:
        import rerun as rr

        self._rr = rr
        self._id = robot_id
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self._rec.save(str(path))
        self._trajectory: list[tuple[float, float]] = []

    def terrain(self, colours: np.ndarray, origin: tuple[float, float], cell_size: float) -> None:
        """The map as a static image, in world coordinates (row 0 is the -y edge)."""
        rr = self._rr
        self._rec.log("terrain", rr.Image(np.ascontiguousarray(colours[::-1])), static=True)
        rows = colours.shape[0]
        self._rec.log("terrain", rr.Transform3D(
            translation=[origin[0], origin[1] + rows * cell_size, 0.0],
            scale=[cell_size, -cell_size, 1.0]), static=True)

    def pose(self, time: float, x: float, y: float, yaw: float) -> None:
        rr = self._rr
        self._rec.set_time(TIMELINE, duration=time)
        self._trajectory.append((x, y))
        base = f"robots/{self._id}"
        self._rec.log(f"{base}/pose", rr.Arrows2D(
            origins=[[x, y]], vectors=[[0.6 * np.cos(yaw), 0.6 * np.sin(yaw)]],
            labels=[self._id]))
        if len(self._trajectory) % TRAJECTORY_EVERY == 1:
            self._rec.log(f"{base}/trajectory", rr.LineStrips2D([self._trajectory]))

    def path(self, time: float, waypoints: np.ndarray) -> None:
        self._rec.set_time(TIMELINE, duration=time)
        self._rec.log(f"robots/{self._id}/path", self._rr.LineStrips2D([waypoints]))

    def belief(self, time: float, expected_kp: np.ndarray) -> None:
        """Expected passability of every cell as a grey image (white = Kp 1)."""
        self._rec.set_time(TIMELINE, duration=time)
        grey = (np.clip(expected_kp, 0.0, 1.0)[::-1] * 255).astype(np.uint8)
        self._rec.log(f"robots/{self._id}/belief", self._rr.Image(grey))

    def forest(self, time: float, best: float, mean: float, size: float) -> None:
        rr = self._rr
        self._rec.set_time(TIMELINE, duration=time)
        base = f"robots/{self._id}/forest"
        self._rec.log(f"{base}/best", rr.Scalars(best))
        self._rec.log(f"{base}/mean", rr.Scalars(mean))
        self._rec.log(f"{base}/size", rr.Scalars(size))

    def event(self, time: float, text: str) -> None:
        self._rec.set_time(TIMELINE, duration=time)
        self._rec.log(f"robots/{self._id}/events", self._rr.TextLog(text))

    def close(self) -> None:
        self._rec.flush()


class NullRecorder:
    """Telemetry off: every call does nothing."""

    def __getattr__(self, name: str):
        return lambda *args, **kwargs: None
