"""Labels: the passability class of a cell, measured from how fast the robot moved across it.

While the robot is in a cell, the labeler integrates its speed ratio — forward body speed over the
commanded forward speed — over the time that counts: the command is forward enough, has been
steady, and the robot has been in the cell past the transient. The robot stalled against something
(ratio near 0), or its wheels slipping (body slower than the wheels' surface speed, as when it
scrapes along a wall), is not terrain and does not count. When the robot leaves the cell, the mean
ratio becomes a sample: the class of KP_CLASSES nearest on a log scale (among the passable ones:
0 only comes from ``blocked``). On slow ground the sample comes sooner: once ``label_after``
seconds have counted in a cell, its sample is given while the robot is still in it (one sample
per visit), so that a robot deep in mud knows it before it has crawled out of the cell.

>>> from swarm.world.maps import load_map
>>> from swarm.world.world import World
>>> w = World(load_map("bands"), start=3, seed=0)
>>> lab, samples = Labeler(), []
>>> obs = w.reset()
>>> for _ in range(60):
...     samples += lab.update(w.step((0.8, 0.8)))
>>> [(kp, float(w.map.kp[cell])) for cell, kp in samples]  # off the pad into the scrub moat
[(1.0, 1.0), (1.0, 1.0), (0.5, 0.5)]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm.world.terrain import KP_CLASSES

_PASSABLE = np.array([k for k in KP_CLASSES if k > 0])
_LOG = np.log(_PASSABLE)


def ratio_class(ratio: float) -> float:
    """The passable class nearest to ``ratio`` on a log scale."""
    r = max(float(ratio), 1e-3)
    return float(_PASSABLE[np.argmin(np.abs(_LOG - np.log(r)))])


class Labeler:
    """Turns a stream of observations into ``((row, col), kp_class)`` samples.

    min_command: smallest forward command (m/s) whose time counts.
    settle: time (s) after entering a cell or changing the command before time counts.
    min_time: counted time (s) a cell needs to give a sample.
    stall_ratio: ratios below it mean the robot is held by an obstacle, not slowed by ground.
    command_tolerance: relative change of the forward command that counts as a new command.
    max_slip: largest relative shortfall of body speed against wheel surface speed that counts.
    label_after: counted time (s) after which a cell's sample is given without leaving it.
    """

    def __init__(
        self,
        min_command: float = 0.15,
        settle: float = 0.2,
        min_time: float = 0.1,
        stall_ratio: float = 0.03,
        command_tolerance: float = 0.1,
        max_slip: float = 0.15,
        label_after: float = 0.5,
    ):
        self.min_command = min_command
        self.settle = settle
        self.min_time = min_time
        self.stall_ratio = stall_ratio
        self.command_tolerance = command_tolerance
        self.max_slip = max_slip
        self.label_after = label_after
        self.reset()

    def reset(self) -> None:
        """Forget the cell in progress."""
        self._cell: tuple[int, int] | None = None
        self._entered = 0.0
        self._last_time: float | None = None
        self._command = 0.0
        self._command_since = 0.0
        self._time = 0.0
        self._ratio_time = 0.0
        self._given = False

    _STATE = ("_cell", "_entered", "_last_time", "_command", "_command_since", "_time",
              "_ratio_time", "_given")

    def state(self) -> dict[str, Any]:
        """The cell in progress, as plain data (for a checkpoint)."""
        return {name[1:]: getattr(self, name) for name in self._STATE}

    def load_state(self, state: dict[str, Any]) -> None:
        for name in self._STATE:
            setattr(self, name, state[name[1:]])
        if self._cell is not None:
            self._cell = (int(self._cell[0]), int(self._cell[1]))

    def update(self, obs) -> list[tuple[tuple[int, int], float]]:
        """Take one observation; return the samples of the cells completed (left) by it."""
        samples: list[tuple[tuple[int, int], float]] = []
        forward = 0.5 * (obs.command[0] + obs.command[1])
        if abs(forward - self._command) > self.command_tolerance * max(abs(self._command), 1e-9):
            self._command, self._command_since = forward, obs.time
        if obs.cell != self._cell:
            sample = self.flush()
            if sample is not None:
                samples.append(sample)
            self._cell, self._entered = tuple(obs.cell), obs.time
        elif self._last_time is not None:
            dt = obs.time - self._last_time
            settled = obs.time - max(self._entered, self._command_since) >= self.settle
            if settled and forward >= self.min_command:
                ratio = obs.speed / forward
                wheels = 0.5 * (obs.wheel_speeds[0] + obs.wheel_speeds[1])
                rolling = obs.speed >= (1.0 - self.max_slip) * wheels
                if ratio >= self.stall_ratio and rolling:
                    self._time += dt
                    self._ratio_time += ratio * dt
                    if self._time >= self.label_after and not self._given:
                        samples.append((self._cell, ratio_class(self._ratio_time / self._time)))
                        self._given = True
        self._last_time = obs.time
        return samples

    def flush(self) -> tuple[tuple[int, int], float] | None:
        """The sample of the cell in progress (or None if too little counted), then forget it."""
        sample = None
        if self._cell is not None and self._time >= self.min_time and not self._given:
            sample = (self._cell, ratio_class(self._ratio_time / self._time))
        self._time = self._ratio_time = 0.0
        self._cell = None
        self._given = False
        return sample

    @staticmethod
    def blocked(cell: tuple[int, int]) -> tuple[tuple[int, int], float]:
        """A class-0 sample for a cell the robot tried and failed to enter."""
        return (tuple(int(v) for v in cell), 0.0)
