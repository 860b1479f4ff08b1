from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarm.agent.planner import NoPath, cell_costs, with_clearance
from swarm.agent.planner import a_star as plan
from swarm.world.grid import path_cost

KP = np.array([0.0, 0.1, 0.5, 1.0])


def brute_force_cost(cost, start, goal):
    """Dijkstra by repeated relaxation over the whole grid: the reference for A*."""
    rows, cols = cost.shape
    dist = np.full(cost.shape, np.inf)
    dist[start] = 0.0
    for _ in range(rows * cols):
        changed = False
        for r, c in itertools.product(range(rows), range(cols)):
            if not np.isfinite(dist[r, c]):
                continue
            for dr, dc in itertools.product((-1, 0, 1), repeat=2):
                nr, nc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= nr < rows and 0 <= nc < cols):
                    continue
                if not np.isfinite(cost[nr, nc]):
                    continue
                if dr and dc and not (np.isfinite(cost[r, nc]) and np.isfinite(cost[nr, c])):
                    continue
                step = (2**0.5 if dr and dc else 1.0) * 0.5 * (cost[r, c] + cost[nr, nc])
                if dist[r, c] + step < dist[nr, nc] - 1e-12:
                    dist[nr, nc] = dist[r, c] + step
                    changed = True
        if not changed:
            break
    return dist[goal]


@pytest.mark.parametrize("seed", range(5))
def test_astar_is_optimal_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    cost = rng.choice([1.0, 2.0, 10.0, np.inf], size=(9, 11), p=[0.5, 0.2, 0.15, 0.15])
    cost[0, 0] = cost[8, 10] = 1.0
    expected = brute_force_cost(cost, (0, 0), (8, 10))
    if not np.isfinite(expected):
        with pytest.raises(NoPath):
            plan(cost, (0, 0), (8, 10))
        return
    path = plan(cost, (0, 0), (8, 10))
    assert path[0] == (0, 0) and path[-1] == (8, 10)
    assert all(max(abs(a - c), abs(b - d)) == 1 for (a, b), (c, d) in zip(path, path[1:]))
    assert path_cost(cost, path) == pytest.approx(expected)


def test_slow_region_is_detoured_when_cheaper():
    cost = np.ones((21, 21))
    cost[:18, 8:13] = 10.0   # a wide slow band with a fast gap at the bottom: detour is cheaper
    path = plan(cost, (0, 0), (0, 20))
    assert all(cost[r, c] == 1.0 for r, c in path)
    assert max(r for r, _ in path) >= 18


def test_no_corner_cutting_between_walls():
    cost = np.ones((3, 3))
    cost[0, 1] = cost[1, 0] = np.inf       # (0, 0) touches (1, 1) only through a wall's corner
    with pytest.raises(NoPath):
        plan(cost, (0, 0), (2, 2))
    cost[1, 0] = 1.0
    assert plan(cost, (0, 0), (2, 2))[1] == (1, 0)


def test_start_inside_a_wall_still_plans_out():
    cost = np.ones((5, 5))
    cost[2, 2] = np.inf
    path = plan(cost, (2, 2), (0, 0))
    assert path[0] == (2, 2) and path[-1] == (0, 0)


def test_walled_off_or_impassable_goal_raises():
    cost = np.ones((5, 5))
    cost[:, 2] = np.inf
    with pytest.raises(NoPath):
        plan(cost, (0, 0), (0, 4))
    with pytest.raises(NoPath):
        plan(cost, (0, 0), (0, 2))


def test_cell_costs_from_beliefs():
    proba = np.array([
        [0.0, 0.0, 0.0, 1.0],    # surely Kp 1
        [0.0, 0.0, 1.0, 0.0],    # surely Kp 0.5
        [0.0, 1.0, 0.0, 0.0],    # surely Kp 0.1
        [0.9, 0.0, 0.0, 0.1],    # likely blocked
        [0.25, 0.25, 0.25, 0.25],
    ])
    cost = cell_costs(proba, KP)
    assert cost[:3] == pytest.approx([1.0, 2.0, 10.0])
    assert cost[3] == np.inf
    # 0.75 passable: (0.25/0.1 + 0.25/0.5 + 0.25) / 0.75 + 20 * 0.25
    assert cost[4] == pytest.approx((2.5 + 0.5 + 0.25) / 0.75 + 5.0)


def test_clearance_keeps_paths_off_walls_where_there_is_room():
    cost = np.ones((9, 12))
    cost[4, 2:10] = np.inf                           # a wall along the straight line
    padded = with_clearance(cost, penalty=3.0)
    assert padded[3, 5] == padded[5, 1] == 4.0 and padded[0, 0] == 1.0
    assert np.isinf(padded[4, 5])
    path = plan(padded, (4, 0), (4, 11))
    assert all(padded[r, c] == 1.0 for r, c in path[1:-1] if c in range(3, 9))


def test_every_configurable_planner_exists_and_plans_a_route():
    from swarm.agent.planner import PLANNERS, route
    from swarm.config import PLANNERS as CONFIGURABLE

    assert tuple(PLANNERS) == CONFIGURABLE
    cost = np.ones((5, 5))
    cost[:, 2] = np.inf                                   # a wall across the whole grid
    felt = np.zeros((5, 5), dtype=bool)
    for name in CONFIGURABLE:
        planner = PLANNERS[name]()
        cells, used = route(planner, cost, felt, (2, 0), (2, 4))
        assert cells[0] == (2, 0) and cells[-1] == (2, 4)
        assert planner.cost(used, cells) < np.inf          # through the believed wall
        felt[:, 2] = True                                  # a wall the bumper felt: any wall
        cells, used = route(planner, cost, felt, (2, 0), (2, 4))
        assert cells[-1] == (2, 4) and used[2, 2] == 100.0
