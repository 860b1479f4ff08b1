from __future__ import annotations

import numpy as np
import pytest

from swarm.world.check import check_map
from swarm.world.maps import MAP_NAMES, UnknownMapError, load_map, random_map
from swarm.world.terrain import KP_CLASSES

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


def test_maps_are_deterministic():
    from swarm.world import maps

    a = load_map("islands")
    maps._cache.clear()
    b = load_map("islands")
    assert a is not b
    for attr in ("types", "kp", "height", "appearance"):
        assert np.array_equal(getattr(a, attr), getattr(b, attr))
    assert a.starts == b.starts and a.goals == b.goals
    assert load_map("random:5").goals == random_map(5).goals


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


def test_goals_cover_the_map():
    for name in MAP_NAMES:
        m = load_map(name)
        g = np.array([p for goals in m.goals for p in goals])
        x0, x1, y0, y1 = m.extent
        assert g[:, 0].max() - g[:, 0].min() > 0.7 * (x1 - x0)
        assert g[:, 1].max() - g[:, 1].min() > 0.6 * (y1 - y0)
        assert all(len(goals) == 3 for goals in m.goals)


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
