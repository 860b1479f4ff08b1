"""The task on a map, apart from its physics: where robots start, the goals they visit, the limits,
and how a run is scored (as dm_control keeps ``Task`` apart from ``Physics``).

This is also the one place that reads a map's true passability for anything but physics: the
``oracle`` reference plans on :func:`oracle_costs`, and :func:`belief_accuracy` scores what a
robot believes. Nothing here decides anything for a learning robot.

>>> task = Task(starts=((0.0, 0.0, 0.0),), goals=(((3.0, 4.0), (6.0, 0.0)),))
>>> task.reached(0, 0, 3.5, 4.0), task.reached(0, 1, 3.5, 4.0)
(True, False)
>>> task.robot_time([10.0, 21.5], finished=True), task.robot_time([10.0], finished=False)
(21.5, 900.0)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Task", "belief_accuracy", "oracle_costs"]

Pose = tuple[float, float, float]
Point = tuple[float, float]


@dataclass(frozen=True)
class Task:
    """Robot ``i`` starts at ``starts[i]`` (x, y, yaw) and must reach ``goals[i]`` in order,
    each within ``goal_radius`` metres, in ``time_limit`` sim seconds."""

    starts: tuple[Pose, ...]
    goals: tuple[tuple[Point, ...], ...]
    goal_radius: float = 0.8
    time_limit: float = 900.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "starts", tuple(tuple(map(float, s)) for s in self.starts))
        object.__setattr__(self, "goals", tuple(tuple(tuple(map(float, g)) for g in tour)
                                                for tour in self.goals))

    @property
    def n_robots(self) -> int:
        return len(self.starts)

    def with_limits(self, goal_radius: float | None = None,
                    time_limit: float | None = None) -> Task:
        """This task with the run's limits (None keeps one)."""
        limits = {"goal_radius": goal_radius, "time_limit": time_limit}
        return dataclasses.replace(self, **{k: v for k, v in limits.items() if v is not None})

    def reached(self, robot: int, goal: int, x: float, y: float) -> bool:
        """Whether (x, y) is within reach of ``robot``'s goal number ``goal``."""
        gx, gy = self.goals[robot][goal]
        return math.hypot(x - gx, y - gy) <= self.goal_radius

    def robot_time(self, goal_times: list[float], finished: bool) -> float:
        """A robot's time: its last goal's sim time if it reached all, else the time limit."""
        return goal_times[-1] if finished else self.time_limit

    def exploration_time(self, times: list[float]) -> float:
        """A run's exploration time: until every robot has reached all its goals."""
        return max(times) if times else math.nan


def oracle_costs(world_map) -> np.ndarray:
    """Crossing time of every cell at its true passability (inf where Kp = 0)."""
    kp = np.asarray(world_map.kp, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(kp > 0, 1.0 / np.maximum(kp, 1e-12), np.inf)


def belief_accuracy(world_map, believed_kp: np.ndarray) -> float:
    """Fraction of cells whose believed passability class is the true one."""
    return float(np.mean(np.isclose(believed_kp, np.asarray(world_map.kp))))
