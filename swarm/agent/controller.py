"""Path following for a differential drive: pure pursuit within the wheel limits, and getting
unstuck (stuck detection, escape manoeuvres).

>>> c = PathFollower(wheel_base=0.4, max_wheel_speed=1.0)
>>> c.set_path([(0.0, 0.0), (5.0, 0.0)])
>>> left, right = c.command(0.0, 0.0, 0.0)
>>> left == right == 1.0
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

ESCAPES = (((-0.5, -0.5), 5.0), ((-0.6, 0.6), 2.0), ((0.6, -0.6), 2.0), ((0.5, 0.5), 2.0))
"""Escape manoeuvres (wheel speeds as shares of cruise speed, sim seconds at most): back off (it
ends early once RECOVERY_DISTANCE away), then spin left, then spin right, then drive forward (a
robot whose back is against a wall, caught turning on the spot, gets free only that way)."""
RECOVERY_DISTANCE = 0.3  # an escape ends this far (m) from where it began
AGAIN_RADIUS = 0.5       # stuck within this (m) of the last place it got stuck: the next escape
WINDOW = 16     # waypoints ahead searched for the nearest segment (paths are many cells long)
TURN_SHARE = 0.6  # wheel speed of a turn on the spot, as a share of the maximum


@dataclass
class PathFollower:
    """Pure pursuit along a polyline of waypoints (x, y) in metres.

    ``lookahead`` is the pursuit distance; a heading error beyond ``turn_in_place`` radians turns
    the robot on the spot until it is within ``turn_done`` radians (hysteresis, so that it does
    not flip between turning and driving). Wheel speeds never exceed ``max_wheel_speed`` (m/s).
    """

    wheel_base: float
    max_wheel_speed: float
    lookahead: float = 0.35
    turn_in_place: float = 1.0
    turn_done: float = 0.3
    off_path: float = 0.0
    """Distance (m) from the robot to the path ahead at the last :meth:`command`."""
    _path: np.ndarray = None  # type: ignore[assignment]
    _index: int = 0
    _turning: bool = False
    _points: list[tuple[float, float]] = field(default_factory=list)
    _segments: list[tuple[float, float, float, float, float]] = field(default_factory=list)

    def set_path(self, waypoints: list[tuple[float, float]]) -> None:
        self._path = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        self._points = [(float(px), float(py)) for px, py in self._path]
        self._segments = _segments(self._points)
        self._index = 0
        self.off_path = 0.0
        self._turning = False

    def state(self) -> dict[str, Any]:
        """Where it is along its path, as plain data (for a checkpoint)."""
        return {"path": self._path, "index": self._index, "turning": self._turning,
                "off_path": self.off_path}

    def load_state(self, state: dict[str, Any]) -> None:
        path = state["path"]
        if path is None:
            self._path, self._points = None, []
        else:
            self.set_path([tuple(p) for p in np.asarray(path, dtype=float).reshape(-1, 2)])
        self._index, self._turning = int(state["index"]), bool(state["turning"])
        self.off_path = float(state["off_path"])

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """Wheel surface speeds (left, right) that steer toward the lookahead point."""
        if self._path is None or len(self._path) == 0:
            return 0.0, 0.0
        self._advance(x, y)
        tx, ty = self._target(x, y)
        heading = math.atan2(ty - y, tx - x)
        alpha = wrap_angle(heading - yaw)
        v = self.max_wheel_speed
        self._turning = abs(alpha) > (self.turn_done if self._turning else self.turn_in_place)
        if self._turning:
            turn = math.copysign(TURN_SHARE * v, alpha)
            return -turn, turn
        distance = max(math.hypot(tx - x, ty - y), 1e-6)
        curvature = 2.0 * math.sin(alpha) / distance
        left = v * (1.0 - 0.5 * curvature * self.wheel_base)
        right = v * (1.0 + 0.5 * curvature * self.wheel_base)
        scale = max(abs(left), abs(right)) / v
        return left / scale, right / scale

    def turn_distance(self, x: float, y: float, yaw: float, tx: float, ty: float) -> float:
        """How far (m) the robot drives at full speed in the time it takes to turn on the spot
        from ``yaw`` to face (tx, ty), on ground that does not slow it."""
        heading = math.atan2(ty - y, tx - x)
        turn = abs(wrap_angle(heading - yaw))
        return turn * self.wheel_base / (2.0 * TURN_SHARE)

    def _advance(self, x: float, y: float) -> None:
        """Move the index to the nearest segment ahead (never back), within ``WINDOW`` points."""
        self.off_path, nearest = _nearest_segment(
            self._segments, self._points, self._index, self._index + WINDOW - 1, x, y)
        self._index += nearest

    def _target(self, x: float, y: float) -> tuple[float, float]:
        """First point of the path ahead at least ``lookahead`` away, else the path's end."""
        for px, py in self._points[self._index + 1:]:
            if math.hypot(px - x, py - y) >= self.lookahead:
                return px, py
        return self._points[-1]


def _floats(values) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def wrap_angle(angle: float) -> float:
    """``angle`` (radians) in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _segments(points: list[tuple[float, float]]) -> list[tuple[float, float, float, float, float]]:
    """Each segment points[i] -> points[i+1] as (ax, ay, dx, dy, squared length, at least 1e-12)."""
    return [(ax, ay, bx - ax, by - ay, max((bx - ax) * (bx - ax) + (by - ay) * (by - ay), 1e-12))
            for (ax, ay), (bx, by) in zip(points, points[1:])]


def _nearest_segment(segments, points, start: int, stop: int, x: float, y: float
                     ) -> tuple[float, int]:
    """Distance from (x, y) to the nearest of segments[start:stop] (the first of equals), and
    its place from ``start``; to the one point ``points[start]`` when no segment is left.

    Plain floats and no calls but hypot: it runs every control period over a few segments."""
    if start >= len(segments):
        return math.hypot(points[start][0] - x, points[start][1] - y), 0
    best, nearest = math.inf, 0
    for k, (ax, ay, dx, dy, length2) in enumerate(segments[start:stop]):
        t = ((x - ax) * dx + (y - ay) * dy) / length2
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        distance = math.hypot(ax + t * dx - x, ay + t * dy - y)
        if distance < best:
            best, nearest = distance, k
    return best, nearest


@dataclass
class StuckDetector:
    """Commanded to move but going nowhere: for ``patience`` seconds of sim time the robot has
    stayed within ``radius`` metres of one spot and ``turn`` radians of one heading while its
    wheels were commanded to turn (slow ground still moves it, or turns it, by more)."""

    radius: float = 0.1
    turn: float = 0.3
    patience: float = 3.0
    _anchor: tuple[float, float, float, float] | None = None

    def update(self, time: float, x: float, y: float, yaw: float, commanding: bool) -> bool:
        a = self._anchor
        if (not commanding or a is None or math.hypot(x - a[1], y - a[2]) > self.radius
                or abs(wrap_angle(yaw - a[3])) > self.turn):
            self._anchor = (time, x, y, yaw)
            return False
        return time - a[0] >= self.patience

    def reset(self) -> None:
        self._anchor = None


class Recovery:
    """Getting free: stuck (:class:`StuckDetector`), or bumped while driving forward, the robot
    runs an escape from :data:`ESCAPES` for its time or until RECOVERY_DISTANCE away. Bumped, it
    backs off; stuck, it backs off too, and stuck again at the same spot it spins one way, then
    the other (a robot wedged in a pocket may be freed by turning), then drives forward."""

    def __init__(self, cruise_speed: float) -> None:
        self.cruise_speed = cruise_speed
        self.detector = StuckDetector()
        self.until = -1.0             # sim time the escape under way ends
        self.origin = (0.0, 0.0)      # where it began
        self.command = (0.0, 0.0)     # its wheel speeds
        self.escapes = 0              # escapes in a row at one spot
        self.last_stuck: tuple[float, float] | None = None

    def active(self, t: float) -> bool:
        return t < self.until

    def state(self) -> dict[str, Any]:
        """The escape under way and where it got stuck last, as plain data (for a checkpoint)."""
        return {"until": self.until, "origin": self.origin, "command": self.command,
                "escapes": self.escapes, "last_stuck": self.last_stuck,
                "anchor": self.detector._anchor}

    def load_state(self, state: dict[str, Any]) -> None:
        self.until, self.escapes = float(state["until"]), int(state["escapes"])
        self.origin = _floats(state["origin"])
        self.command = _floats(state["command"])
        self.last_stuck = None if state["last_stuck"] is None else _floats(state["last_stuck"])
        anchor = state["anchor"]
        self.detector._anchor = None if anchor is None else _floats(anchor)

    def update(self, t: float, x: float, y: float, yaw: float, bumped: bool,
               command: tuple[float, float]) -> str | None:
        """After a step driven by ``command``: "stuck" or "bump" when an escape starts (the
        robot should replan), else None."""
        forward = command[0] + command[1] > 0
        moving = max(abs(command[0]), abs(command[1])) > 0.1
        stuck = self.detector.update(t, x, y, yaw, moving)
        if t >= self.until and (stuck or (bumped and forward)):
            escape = self._next_escape(x, y) if stuck else ESCAPES[0]
            self.until, self.origin = t + escape[1], (x, y)
            self.command = tuple(self.cruise_speed * v for v in escape[0])
            return "stuck" if stuck else "bump"
        away = math.hypot(x - self.origin[0], y - self.origin[1])
        if t < self.until and away >= RECOVERY_DISTANCE:
            self.until = t
        return None

    def _next_escape(self, x: float, y: float) -> tuple[tuple[float, float], float]:
        last = self.last_stuck
        again = last is not None and math.hypot(x - last[0], y - last[1]) < AGAIN_RADIUS
        self.escapes = self.escapes + 1 if again else 0
        self.last_stuck = (round(x, 2), round(y, 2))  # as the record keeps it
        self.detector.reset()
        return ESCAPES[self.escapes % len(ESCAPES)]
