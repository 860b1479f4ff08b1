"""The physical world: a map's heightfield in MuJoCo and one differential-drive robot on it.

Passability is physics, and hidden: once per control period the cell under the robot sets the wheel
hinges' damping to ``kv * (1/Kp - 1)``, so that against the velocity actuators (gain ``kv``) the
steady wheel speed is Kp times the commanded one. The robot reads only its pose, its speed, its
wheel speeds, whether it is upright, and what cells look like.

Geometry: the heightfield carries only the small relief of passable ground. Kp = 0 cells are walls:
vertical, frictionless boxes ``RAISED_HEIGHT`` tall standing exactly on the cells' edges (runs of
wall cells merged into few boxes, ``wall_boxes``). A heightfield step would be a ramp 0.25 m wide
reaching into the neighbouring cells, which the robot climbs and flips on when it meets it at an
angle; a vertical wall without friction gives it nothing to climb, so it stops or slides along.
``Observation.upright`` reports whether the robot's body z axis points up (z component > 0.5); a
robot that is not upright has failed (it should not happen on any map: tests/world/test_walls.py).
The robot has a rear caster it rests on and a front one just clear of the ground, so that braking
or reversing hard cannot tip it onto its nose either.

>>> from swarm.world.maps import load_map
>>> w = World(load_map("bands"), start=0, seed=1)
>>> obs = w.reset()
>>> for _ in range(20):
...     obs = w.step((0.5, 0.5))
>>> round(obs.time, 2), obs.speed > 0.4
(1.0, True)
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import mujoco
import numpy as np

from swarm.world.maps import Map
from swarm.world.terrain import RAISED_HEIGHT, TYPE_RELIEF, look

WHEEL_RADIUS = 0.08
"""Wheel radius (m)."""
WHEEL_BASE = 0.30
"""Distance (m) between the two wheels' contact points."""
ROBOT_RADIUS = 0.2
"""Radius (m) of the circle around the robot's centre that holds its chassis and wheels."""
MAX_WHEEL_SPEED = 1.0
"""Largest wheel surface speed (m/s) a command may ask; larger commands are clipped to it."""
TIMESTEP = 0.003125
"""Physics step (s): 16 to a control period. Steady speeds, wall contacts and uprightness hold as at
2 ms (tests/world); at 5 ms the robot tipped against walls, and 4 ms does not divide 50 ms."""
CONTROL_PERIOD = 0.05
"""Sim time (s) advanced by one ``World.step``."""
KV = 0.4
"""Velocity actuator gain (N m s / rad)."""
MIN_DAMPING_KP = 0.1
"""Kp used for the wheels' damping should the robot's centre ever be over Kp = 0 ground (the walls
keep it out; a safeguard): the wall, not the damping, stops it."""
CHASSIS_Z = 0.0
"""Height (m) of the chassis box's centre above the wheel axles (low: a low centre of mass)."""
CASTER_GAP = 0.015
"""Clearance (m) of the front caster over flat ground. The rear caster carries the robot; the front
one touches only when the robot pitches forward (about 9 degrees), as when it brakes or reverses
hard: without it the wheels' reaction torque tips the robot onto its nose."""
UPRIGHT_MIN_Z = 0.5
"""The robot is upright while its body z axis has a world z component above this."""
WALL_DEPTH = 0.1
"""How far (m) the Kp = 0 wall boxes reach below the ground, so no gap opens under them."""
HFIELD_PER_CELL = 2
"""Heightfield samples per map cell along each axis (0.25 m apart: wider than a wheel)."""
RELIEF_SEED = 7
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # what a step depends on, for get/set_state
_INSTABILITY = [
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
]


class SimulationDiverged(RuntimeError):
    """The physics produced non-finite or absurd state; the world must be reset."""


class Observation(NamedTuple):
    """What the robot knows after a step. ``speed`` is the signed forward body speed (m/s).

    ``upright``: whether the robot's body z axis points up (its z component > ``UPRIGHT_MIN_Z``).
    False means the robot has tipped over: a failure (reset the world), not a state to drive on
    from. ``bump``: the (row, col) of the wall cell the robot touches at the end of the step, or
    None; it says that something stops the robot there, not what the ground there looks like.
    (A named tuple: one is made every control period, in 0.95 us against a frozen dataclass's
    2.2.)"""

    time: float
    x: float
    y: float
    yaw: float
    speed: float
    wheel_speeds: tuple[float, float]
    command: tuple[float, float]
    cell: tuple[int, int]
    upright: bool = True
    bump: tuple[int, int] | None = None


def heightfield(m: Map) -> np.ndarray:
    """Heights (m) of the heightfield samples: passable cell heights plus each type's small bumps.

    Kp = 0 cells are at ground level here (their walls are boxes, see ``wall_boxes``).
    """
    k = HFIELD_PER_CELL
    base = np.kron(np.where(m.kp > 0, m.height, 0.0), np.ones((k, k)))
    relief = np.kron(TYPE_RELIEF[m.types], np.ones((k, k)))
    rng = np.random.default_rng(RELIEF_SEED + m.seed)
    return base + relief * rng.uniform(0.0, 1.0, base.shape)


def wall_boxes(kp: np.ndarray) -> np.ndarray:
    """Rectangles (n, 4) of ``(row0, row1, col0, col1)`` (ends exclusive) covering exactly the
    Kp = 0 cells: horizontal runs of wall cells, merged down the rows while they repeat."""
    wall = np.pad(np.asarray(kp) == 0, ((0, 0), (1, 1))).astype(np.int8)
    edge = np.diff(wall, axis=1)
    starts, ends = np.argwhere(edge == 1), np.argwhere(edge == -1)  # both in row-major order
    if len(starts) == 0:
        return np.zeros((0, 4), dtype=int)
    row, c0, c1 = starts[:, 0], starts[:, 1], ends[:, 1]
    order = np.lexsort((row, c1, c0))
    row, c0, c1 = row[order], c0[order], c1[order]
    new = np.ones(len(row), dtype=bool)
    new[1:] = (c0[1:] != c0[:-1]) | (c1[1:] != c1[:-1]) | (row[1:] != row[:-1] + 1)
    first = np.flatnonzero(new)
    last = np.append(first[1:], len(row)) - 1
    return np.column_stack([row[first], row[last] + 1, c0[first], c1[first]])


def _wall_geoms(m: Map) -> str:
    """MJCF box geoms for the Kp = 0 cells: from below the ground to ``RAISED_HEIGHT``."""
    cs, (x0, y0) = m.cell_size, m.origin
    bottom = -WALL_DEPTH
    hz, cz = (RAISED_HEIGHT - bottom) / 2, (RAISED_HEIGHT + bottom) / 2
    lines = []
    for i, (r0, r1, c0, c1) in enumerate(wall_boxes(m.kp).tolist()):
        hx, hy = (c1 - c0) * cs / 2, (r1 - r0) * cs / 2
        cx, cy = x0 + (c0 + c1) * cs / 2, y0 + (r0 + r1) * cs / 2
        lines.append(
            f'    <geom name="wall{i}" class="wall" type="box" pos="{cx} {cy} {cz}" '
            f'size="{hx} {hy} {hz}"/>'
        )
    return "\n".join(lines)


def _mjcf(m: Map, top: float) -> str:
    rows, cols = m.shape
    k = HFIELD_PER_CELL
    x0, x1, y0, y1 = m.extent
    # samples sit at the centres of sub-cells, so the field spans the map less half a sub-cell
    half = m.cell_size / (2 * k)
    rx, ry = (x1 - x0) / 2 - half, (y1 - y0) / 2 - half
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    r, b = WHEEL_RADIUS, WHEEL_BASE / 2
    return f"""
<mujoco model="swarm-{m.name}">
  <option timestep="{TIMESTEP}" integrator="implicitfast"/>
  <default>
    <!-- frictionless (condim 1, its priority wins) so that nothing pushes the robot up a wall -->
    <default class="wall">
      <geom condim="1" priority="2" rgba="0.5 0.5 0.5 1"/>
    </default>
  </default>
  <asset>
    <hfield name="terrain" nrow="{rows * k}" ncol="{cols * k}" size="{rx} {ry} {top} 0.2"/>
  </asset>
  <worldbody>
    <geom name="terrain" type="hfield" hfield="terrain" pos="{cx} {cy} 0"
          friction="1 0.005 0.0001"/>
{_wall_geoms(m)}
    <body name="robot" pos="0 0 {r + 0.01}">
      <freejoint name="robot"/>
      <geom name="chassis" type="box" size="0.14 0.10 0.035" pos="-0.03 0 {CHASSIS_Z}" mass="3"/>
      <geom name="caster" type="sphere" size="0.03" pos="-0.13 0 {0.03 - r}" mass="0.1"
            condim="1" priority="1"/>
      <geom name="front_caster" type="sphere" size="0.03" pos="0.08 0 {0.03 - r + CASTER_GAP}"
            mass="0.05" condim="1" priority="1"/>
      <body name="wheel_left" pos="0 {b} 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0" armature="0.001"/>
        <geom type="cylinder" size="{r} 0.015" quat="0.7071068 0.7071068 0 0" mass="0.3"/>
      </body>
      <body name="wheel_right" pos="0 {-b} 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0" armature="0.001"/>
        <geom type="cylinder" size="{r} 0.015" quat="0.7071068 0.7071068 0 0" mass="0.3"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left" joint="wheel_left" kv="{KV}"
              ctrlrange="{-MAX_WHEEL_SPEED / r} {MAX_WHEEL_SPEED / r}"/>
    <velocity name="right" joint="wheel_right" kv="{KV}"
              ctrlrange="{-MAX_WHEEL_SPEED / r} {MAX_WHEEL_SPEED / r}"/>
  </actuator>
</mujoco>
"""


def build_model(m: Map) -> mujoco.MjModel:
    """MuJoCo model of map ``m`` with one robot (its pose is set by ``World.reset``)."""
    h = heightfield(m)
    top = float(h.max()) if h.max() > 0 else 1.0
    model = mujoco.MjModel.from_xml_string(_mjcf(m, top))
    model.hfield_data[:] = (h / top).ravel().astype(np.float32)
    return model


class World:
    """One robot on one map. ``start`` is an index into ``map.task.starts`` or an (x, y, yaw)."""

    control_period = CONTROL_PERIOD
    wheel_radius = WHEEL_RADIUS
    wheel_base = WHEEL_BASE
    robot_radius = ROBOT_RADIUS
    max_wheel_speed = MAX_WHEEL_SPEED

    def __init__(self, map: Map, start: int | tuple[float, float, float] = 0, seed: int = 0):
        self.map = map
        if isinstance(start, int | np.integer):
            start = map.task_for(int(start) + 1).starts[int(start)]
        self.start = tuple(float(v) for v in start)
        self.seed = seed
        self.model = build_model(map)
        self.data = mujoco.MjData(self.model)
        self._nstep = int(round(CONTROL_PERIOD / TIMESTEP))
        self._hfield = heightfield(map)
        self._dof = np.array(
            [self.model.jnt_dofadr[self.model.joint(n).id] for n in ("wheel_left", "wheel_right")]
        )
        self._dof_left, self._dof_right = (int(v) for v in self._dof)
        self._qpos_wheel = np.array(
            [self.model.jnt_qposadr[self.model.joint(n).id] for n in ("wheel_left", "wheel_right")]
        )
        self._body = self.model.body("robot").id
        self._wall_boxes = {self.model.geom(f"wall{i}").id: tuple(int(v) for v in box)
                            for i, box in enumerate(wall_boxes(map.kp))}
        self.reset(seed)

    # ------------------------------------------------------------------ state

    def reset(self, seed: int | None = None) -> Observation:
        """Put the robot at its start, at rest; reseed the sensor noise when ``seed`` is given."""
        if seed is not None:
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)
        mujoco.mj_resetData(self.model, self.data)
        x, y, yaw = self.start
        cell = self.map.cell_of(np.array([x, y]))
        if not self.map.in_bounds(cell) or self.map.kp[cell[0], cell[1]] <= 0:
            raise ValueError(f"start ({x:.2f}, {y:.2f}) is not on passable ground")
        ground = self._ground_height(x, y)
        self.data.qpos[0:3] = (x, y, ground + WHEEL_RADIUS + 0.002)
        self.data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        self._command = (0.0, 0.0)
        self._damped_kp = None
        self._set_damping((int(cell[0]), int(cell[1])))
        mujoco.mj_forward(self.model, self.data)
        # settle onto the ground before the first command
        mujoco.mj_step(self.model, self.data, nstep=50)
        self.data.time = 0.0
        return self.observe()

    def get_state(self) -> dict[str, Any]:
        """Everything the next :meth:`step` depends on, as plain data: MuJoCo's integration
        state (time, qpos, qvel, act, ctrl, warm start), the wheels' damping that the ground
        under the robot set, the last command and the sensor noise's generator."""
        physics = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, physics, _STATE)
        return {"physics": physics, "damping": self.model.dof_damping[self._dof].copy(),
                "damped_kp": self._damped_kp, "command": list(self._command),
                "rng": self.rng.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> Observation:
        """Put the world back where :meth:`get_state` found it; stepping on from here gives the
        same observations as stepping on from there."""
        physics = np.asarray(state["physics"], dtype=np.float64)
        if physics.shape != (mujoco.mj_stateSize(self.model, _STATE),):
            raise ValueError(f"a physics state of {physics.size} numbers does not fit this world")
        mujoco.mj_setState(self.model, self.data, physics, _STATE)
        self.model.dof_damping[self._dof] = np.asarray(state["damping"], dtype=np.float64)
        kp = state["damped_kp"]
        self._damped_kp = None if kp is None else float(kp)
        self._command = tuple(float(v) for v in state["command"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = state["rng"]
        return self.observe()

    def _ground_height(self, x: float, y: float) -> float:
        """Highest heightfield sample within a robot's reach of (x, y)."""
        k = HFIELD_PER_CELL
        sub = self.map.cell_size / k
        x0, _, y0, _ = self.map.extent
        c, r = int((x - x0) / sub), int((y - y0) / sub)
        return float(self._hfield[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3].max())

    def _set_damping(self, cell: tuple[int, int]) -> None:
        """Wheel damping for the ground of ``cell``: steady speed ratio = Kp (written on change)."""
        r, c = cell
        rows, cols = self.map.shape
        kp = float(self.map.kp[r, c]) if 0 <= r < rows and 0 <= c < cols else 0.0
        kp = max(kp, MIN_DAMPING_KP)
        if kp != self._damped_kp:
            self.model.dof_damping[self._dof] = KV * (1.0 / kp - 1.0)
            self._damped_kp = kp

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        cs, (x0, y0) = self.map.cell_size, self.map.origin
        return (math.floor((y - y0) / cs), math.floor((x - x0) / cs))

    def observe(self) -> Observation:
        """The robot's current observation (no physics step)."""
        return self._observe(self.data.qpos.tolist(), self.data.qvel.tolist())

    def _observe(self, qpos: list[float], qvel: list[float]) -> Observation:
        d = self.data
        x, y, _, w, qx, qy, qz = qpos[0:7]
        vx, vy = qvel[0:2]
        # world z component of the body z axis, from the quaternion
        up = 1.0 - 2.0 * (qx * qx + qy * qy)
        yaw = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        wl, wr = qvel[self._dof_left], qvel[self._dof_right]
        return Observation(
            time=float(d.time),
            x=x,
            y=y,
            yaw=yaw,
            speed=vx * math.cos(yaw) + vy * math.sin(yaw),
            wheel_speeds=(wl * WHEEL_RADIUS, wr * WHEEL_RADIUS),
            command=self._command,
            cell=self._cell(x, y),
            upright=up > UPRIGHT_MIN_Z,
            bump=self._bump(),
        )

    def _bump(self) -> tuple[int, int] | None:
        """The wall cell the robot touches, if it does (at its first such contact).

        Plain Python over the few contacts of a step: numpy's per-call cost would dominate."""
        n = self.data.ncon
        if n == 0:
            return None
        contact = self.data.contact
        boxes = self._wall_boxes
        for k, pair in enumerate(contact.geom[:n].tolist()):
            box = boxes.get(pair[0]) or boxes.get(pair[1])
            if box is not None:
                r0, r1, c0, c1 = box
                row, col = self._cell(*contact.pos[k, :2].tolist())
                return (min(max(row, r0), r1 - 1), min(max(col, c0), c1 - 1))
        return None

    # ------------------------------------------------------------------ stepping

    def step(self, command: tuple[float, float]) -> Observation:
        """Apply wheel surface speeds (left, right) in m/s for one control period.

        Commands beyond ``MAX_WHEEL_SPEED`` are clipped; NaN or infinite ones raise ValueError.
        """
        try:
            left, right = command
            left, right = float(left), float(right)
        except (TypeError, ValueError):
            msg = f"command must be (left, right) wheel speeds, got {command!r}"
            raise ValueError(msg) from None
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"command must be finite, got {command!r}")
        left = min(max(left, -MAX_WHEEL_SPEED), MAX_WHEEL_SPEED)
        right = min(max(right, -MAX_WHEEL_SPEED), MAX_WHEEL_SPEED)
        self._command = (left, right)
        d = self.data
        qpos = d.qpos
        self._set_damping(self._cell(float(qpos[0]), float(qpos[1])))
        d.ctrl[0:2] = (left / WHEEL_RADIUS, right / WHEEL_RADIUS)
        bad_before = self._instability_warnings()
        mujoco.mj_step(self.model, d, nstep=self._nstep)
        qpos, qvel = qpos.tolist(), d.qvel.tolist()
        if (self._instability_warnings() != bad_before or not all(map(math.isfinite, qpos))
                or not all(map(math.isfinite, qvel))):
            raise SimulationDiverged(
                f"simulation diverged at t={d.time:.3f} s (map {self.map.name}); reset the world"
            )
        obs = self._observe(qpos, qvel)
        x0, x1, y0, y1 = self.map.extent
        if not (x0 <= obs.x < x1 and y0 <= obs.y < y1) or qpos[2] < -1.0:
            raise SimulationDiverged(f"robot left the map at t={d.time:.3f} s; reset the world")
        return obs

    def _instability_warnings(self) -> int:
        """MuJoCo's count of bad qpos/qvel/qacc events (it resets the data when one happens)."""
        number = self.data.warning.number
        return int(number[_INSTABILITY[0]] + number[_INSTABILITY[1]] + number[_INSTABILITY[2]])

    # ------------------------------------------------------------------ sensing

    def features(self, cells: np.ndarray) -> np.ndarray:
        """A noisy look (n, F) at the cells (n, 2) of (row, col); cells must be on the map."""
        cells = np.asarray(cells, dtype=int).reshape(-1, 2)
        if not np.all(self.map.in_bounds(cells)):
            raise ValueError("features asked for cells outside the map")
        return look(self.map.appearance[cells[:, 0], cells[:, 1]], self.rng)
