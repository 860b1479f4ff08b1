"""Kp = 0 walls: the robot meets them from any angle, or turning along them, and stays upright,
outside them, and free to back away (real MuJoCo, 20 s of sim time a run)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.world.check import wall_faces
from swarm.world.maps import MAP_NAMES, load_map, random_map
from swarm.world.world import World, heightfield, wall_boxes

SECONDS = 20.0
BACK_SECONDS = 1.0
BACK_SPEED = -0.5


def _face(name: str):
    m = load_map(name)
    faces = wall_faces(m)
    assert faces, f"no straight interior wall on {name}"
    return m, faces[0]


def _drive_at_wall(m, face, angle_deg: float, turn: float = 0.0, dist: float = 0.7):
    """Start ``dist`` m in front of the face heading into it, ``angle_deg`` off its normal; drive
    at full speed (or turning: the inner wheel ``turn`` slower) for SECONDS, then back off."""
    r, c, dr, dc = face
    cx, cy = m.cell_center(r, c)
    nx, ny = -dc, -dr  # the face's outward normal, toward the free side
    fx, fy = cx + nx * m.cell_size / 2, cy + ny * m.cell_size / 2
    a = math.radians(angle_deg)
    hx = -nx * math.cos(a) - ny * math.sin(a)
    hy = -ny * math.cos(a) + nx * math.sin(a)
    w = World(m, (fx + nx * dist, fy + ny * dist, math.atan2(hy, hx)), seed=0)
    obs = w.reset()
    cmd = (1.0, 1.0 - turn) if turn >= 0 else (1.0 + turn, 1.0)
    bumps = 0
    for _ in range(int(round(SECONDS / w.control_period))):
        obs = w.step(cmd)
        assert obs.upright, f"tipped over at t={obs.time:.2f} s"
        assert m.kp[obs.cell] > 0, f"centre inside a wall cell {obs.cell} at t={obs.time:.2f} s"
        if obs.bump is not None:
            bumps += 1
            assert m.kp[obs.bump] == 0, "a bump where there is no wall"
            centre = m.cell_center(*obs.bump)
            assert math.hypot(centre[0] - obs.x, centre[1] - obs.y) < 0.75, "a bump far away"
    if turn == 0 and angle_deg < 80:
        assert bumps > 0, "pushed a wall for 20 s and the bumper never felt it"
    x0, y0 = obs.x, obs.y
    for _ in range(int(round(BACK_SECONDS / w.control_period))):
        obs = w.step((BACK_SPEED, BACK_SPEED))
        assert obs.upright, f"tipped over backing off at t={obs.time:.2f} s"
        assert m.kp[obs.cell] > 0
    moved = math.hypot(obs.x - x0, obs.y - y0)
    # free: at least 30% of what backing off for 1 s would cover on this ground (the rest is the
    # transient from full speed forward to reverse)
    expect = abs(BACK_SPEED) * BACK_SECONDS * float(m.kp[obs.cell])
    assert moved > 0.3 * expect, f"wedged: backed off {moved:.3f} m (free ground: {expect:.2f} m)"
    return obs


@pytest.mark.parametrize("angle", [0, 30, 60, 80, -45])
@pytest.mark.parametrize("name", MAP_NAMES)
def test_wall_at_any_angle(name, angle):
    m, face = _face(name)
    _drive_at_wall(m, face, angle)


@pytest.mark.parametrize("turn", [0.3, -0.3])
@pytest.mark.parametrize("name", MAP_NAMES)
def test_turning_along_wall(name, turn):
    m, face = _face(name)
    _drive_at_wall(m, face, 45 if turn > 0 else -45, turn=turn)


def test_the_reported_run_stays_upright():
    """The agent loop's find: robot 2 on bands pushed north, then kept pushing while turning."""
    m = load_map("bands")
    w = World(m, 2, seed=1)
    for i in range(int(round(40.0 / w.control_period))):
        obs = w.step((1.0, 1.0) if i * w.control_period < 20 else (1.0, 0.7))
        assert obs.upright and m.kp[obs.cell] > 0


def test_upside_down_is_not_upright():
    w = World(load_map("bands"), 0)
    assert w.reset().upright
    w.data.qpos[2] += 0.3
    w.data.qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # half a turn about x: on its back
    assert not w.observe().upright
    w.data.qpos[3:7] = (math.cos(0.6), math.sin(0.6), 0.0, 0.0)  # rolled 69 degrees
    assert not w.observe().upright
    w.data.qpos[3:7] = (math.cos(0.4), 0.0, math.sin(0.4), 0.0)  # pitched 46 degrees
    assert w.observe().upright


@pytest.mark.parametrize("name", [*MAP_NAMES, "random:3"])
def test_wall_boxes_cover_exactly_the_kp0_cells(name):
    m = load_map(name) if name in MAP_NAMES else random_map(3)
    boxes = wall_boxes(m.kp)
    cover = np.zeros(m.shape, dtype=int)
    for r0, r1, c0, c1 in boxes:
        cover[r0:r1, c0:c1] += 1
    assert np.array_equal(cover, (m.kp == 0).astype(int))
    assert len(boxes) < 0.15 * int(np.sum(m.kp == 0))  # merged into few boxes
    # the heightfield has no ramps: wall cells are at ground level, relief stays small
    assert heightfield(m).max() < 0.05
    w = World(m, 0)
    assert sum(w.model.geom(i).name.startswith("wall") for i in range(w.model.ngeom)) == len(boxes)


def test_wall_boxes_edge_cases():
    assert wall_boxes(np.ones((3, 4))).shape == (0, 4)
    kp = np.ones((4, 5))
    kp[1:3, 1:4] = 0
    kp[3, 0] = 0
    assert sorted(wall_boxes(kp).tolist()) == [[1, 3, 1, 4], [3, 4, 0, 1]]


def test_no_bump_in_the_open():
    w = World(load_map("bands"), 3, seed=0)
    w.reset()
    assert all(w.step((0.8, 0.8)).bump is None for _ in range(40))
