from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm.world import maps
from swarm.world.check import check_map
from swarm.world.maps import (
    HOME_GROUND,
    HOME_REGION,
    MAP_NAMES,
    UnknownMapError,
    load_map,
    random_map,
)
from swarm.world.terrain import KP_CLASSES, TYPE_INDEX

ALL_MAPS = [*MAP_NAMES, "random:0", "random:1", "random:42"]


@pytest.mark.parametrize("name", ALL_MAPS)
def test_check_map(name):
    check_map(load_map(name))


@pytest.mark.parametrize("name", ALL_MAPS)
def test_class_fractions_reasonable(name):
    m = load_map(name)
    inner = m.kp[1:-1, 1:-1]
    for k in KP_CLASSES:
        frac = float(np.mean(inner == k))
        assert 0.03 < frac < 0.8, f"class {k}: {frac:.2f} of the map"


def test_reference_names():
    assert MAP_NAMES == ("bands", "islands", "corridor")


@pytest.mark.parametrize("name", [*maps.REFERENCE_MAPS, "random:5"])
def test_every_registered_map_is_deterministic(name):
    a = load_map(name)
    maps._cache.clear()
    b = load_map(name)
    assert a is not b
    for attr in ("types", "kp", "height", "appearance", "traversable"):
        assert np.array_equal(getattr(a, attr), getattr(b, attr))
    assert a.task == b.task


def test_a_map_registers_once():
    with pytest.raises(ValueError, match="registered twice"):
        maps.reference_map("bands", "again", seed=1)(lambda rng, n: None)
    assert tuple(maps.REFERENCE_MAPS) == MAP_NAMES


def test_random_maps_differ():
    assert not np.array_equal(random_map(1).types, random_map(2).types)


@pytest.mark.parametrize("bad", ["nowhere", "random:x", "random:-1", ""])
def test_unknown_map_one_line(bad):
    with pytest.raises(UnknownMapError) as e:
        load_map(bad)
    msg = str(e.value)
    assert "\n" not in msg
    for name in MAP_NAMES:
        assert name in msg
    assert isinstance(e.value, ValueError)


def _quarter(x: float, y: float) -> int:
    return (1 if y >= 0 else 0) if x < 0 else (2 if y >= 0 else 3)


@pytest.mark.parametrize("name", MAP_NAMES)
def test_each_robot_tours_the_other_quarters_clockwise(name):
    m = load_map(name)
    for i, (start, goals) in enumerate(zip(m.task.starts, m.task.goals, strict=True)):
        home = HOME_REGION[i]
        assert _quarter(*start[:2]) == home
        assert [_quarter(*g) for g in goals] == [(home + k) % 4 for k in (1, 2, 3)]


@pytest.mark.parametrize("name", MAP_NAMES)
def test_every_start_is_a_pad_in_a_moat_of_its_home_ground(name):
    m = load_map(name)
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for i, (x, y, _) in enumerate(m.task.starts):
        home = TYPE_INDEX[HOME_GROUND[HOME_REGION[i]]]
        ring = np.stack([x + 2.5 * np.cos(angles), y + 2.5 * np.sin(angles)], axis=1)
        cells = m.cell_of(ring)
        assert np.all(m.types[cells[:, 0], cells[:, 1]] == home), f"robot {i}"
        r, c = m.cell_of(np.array([x, y]))
        assert m.kp[r, c] == 1.0


def test_cell_geometry():
    m = load_map("bands")
    assert m.cell_of(np.array([m.origin[0] + 0.01, m.origin[1] + 0.01])).tolist() == [0, 0]
    assert m.cell_of(np.array([m.origin[0] + 1.26, m.origin[1] + 0.76])).tolist() == [1, 2]
    assert m.cell_center(np.array([0]), np.array([0])).tolist() == [
        [m.origin[0] + 0.25, m.origin[1] + 0.25]
    ]
    assert m.in_bounds(np.array([[0, 0], [79, 79], [-1, 0], [0, 80]])).tolist() == [
        True,
        True,
        False,
        False,
    ]
    assert m.cell_of(np.zeros((3, 4, 2))).shape == (3, 4, 2)


def test_map_arrays_read_only():
    m = load_map("bands")
    with pytest.raises(ValueError):
        m.kp[1, 1] = 0.0


@pytest.mark.parametrize("name", MAP_NAMES)
def test_knowing_kp_pays_off(name):
    from swarm.world.check import knowledge_payoff

    blind, oracle = knowledge_payoff(load_map(name))
    assert blind > 1.5 * oracle, (blind, oracle)


def test_tasks_for_any_swarm_size_keep_each_robots_task():
    from swarm.config import MAX_ROBOTS

    assert maps.MAX_ROBOTS == MAX_ROBOTS
    m = load_map("islands")
    assert m.task_for(3) == dataclasses.replace(m.task, starts=m.task.starts[:3],
                                                goals=m.task.goals[:3])
    big, bigger = m.task_for(20), m.task_for(MAX_ROBOTS)
    assert bigger.starts[:20] == big.starts and bigger.goals[:20] == big.goals
    assert len(set(bigger.starts)) == MAX_ROBOTS               # no two robots on one spot
    assert len(set(bigger.goals)) > MAX_ROBOTS // 2             # tours of their own
    for i in (8, 21, 63):  # beside its neighbour, on its pad, touring from the same quarter
        j = i % maps.N_ROBOTS
        near = np.hypot(bigger.starts[i][0] - m.task.starts[j][0],
                        bigger.starts[i][1] - m.task.starts[j][1])
        assert near == pytest.approx(maps.EXTRA_RING)
        assert [_quarter(*g) for g in bigger.goals[i]] == [_quarter(*g) for g in m.task.goals[j]]
    with pytest.raises(ValueError, match="1 to 64"):
        m.task_for(MAX_ROBOTS + 1)
