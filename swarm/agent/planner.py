"""Planning over the map's grid, on what the robot believes about passability.

The cost of a cell is the time to cross it at the passability the belief expects there; cells
believed impassable are walls (the cost model of :mod:`swarm.world.grid`). Before any learning the
belief is optimistic (every cell Kp = 1). A :class:`Planner` plans, costs and replans paths;
:class:`AStar` is the first, chosen by ``[agent] planner = "astar"`` (see :data:`PLANNERS`).

>>> import numpy as np
>>> cost = np.ones((5, 5)); cost[1:4, 2] = np.inf          # a wall with gaps at both ends
>>> path = AStar().plan(cost, (2, 0), (2, 4))
>>> path[0], path[-1], all(np.isfinite(cost[r, c]) for r, c in path)
((2, 0), (2, 4), True)
"""

from __future__ import annotations

import heapq
from typing import Protocol

import numpy as np

from swarm.agent.kernels import jit
from swarm.world.grid import MOVES, SQRT2, dilate, path_cost

Cell = tuple[int, int]
GOAL_COST_CAP = 50.0  # the goal cell costs at most this: a goal believed slow or walled is a goal
THROUGH_WALL = 100.0  # what crossing a wall costs when no path avoids one


class NoPath(Exception):
    """The goal cannot be reached through cells believed passable."""


def cell_costs(
    proba: np.ndarray, kp_of_class: np.ndarray, blocked_above: float = 0.5,
    risk_penalty: float = 20.0,
) -> np.ndarray:
    """Crossing time of each cell, in units of a Kp = 1 cell; ``inf`` where believed impassable.

    ``proba`` is (..., n_classes) with classes of passability ``kp_of_class``. The expected time
    over passable classes is sum p_k / Kp_k; the chance of being blocked adds ``risk_penalty``
    times its probability, and a cell more likely blocked than ``blocked_above`` is a wall.
    """
    kp = np.asarray(kp_of_class, dtype=float)
    passable = kp > 0
    p_blocked = proba[..., ~passable].sum(axis=-1)
    slowness = (proba[..., passable] / kp[passable]).sum(axis=-1)
    p_pass = np.maximum(1.0 - p_blocked, 1e-9)
    cost = slowness / p_pass + risk_penalty * p_blocked
    return np.where(p_blocked > blocked_above, np.inf, np.maximum(cost, 1.0))


def with_clearance(cost: np.ndarray, penalty: float = 3.0) -> np.ndarray:
    """``cost`` with ``penalty`` added to every passable cell that touches a wall (8-neighbours),
    so that paths keep off walls where there is room and squeeze past them only where not."""
    near = dilate(~np.isfinite(cost))
    return np.where(near & np.isfinite(cost), cost + penalty, cost)


class Planner(Protocol):
    """What the agent needs of a planner. A stateful one (D* Lite, say) keeps its search between
    :meth:`replan` calls to the same goal; costs may change between them."""

    def plan(self, cost: np.ndarray, start: Cell, goal: Cell) -> list[Cell]:
        """The cheapest path of cells from ``start`` to ``goal`` (both included), or NoPath."""

    def replan(self, cost: np.ndarray, start: Cell, goal: Cell) -> list[Cell]:
        """:meth:`plan` again toward the same goal after ``cost`` or the start changed."""

    def cost(self, cost: np.ndarray, path: list[Cell]) -> float:
        """What ``path`` costs on ``cost``, in the units :meth:`plan` minimises."""


class AStar:
    """A* over 8-connected cells (:func:`a_star`); stateless, so a replan is a plan."""

    def plan(self, cost: np.ndarray, start: Cell, goal: Cell) -> list[Cell]:
        return a_star(cost, start, goal)

    replan = plan

    def cost(self, cost: np.ndarray, path: list[Cell]) -> float:
        return path_cost(cost, path)


PLANNERS: dict[str, type] = {"astar": AStar}
"""Planners by their ``[agent] planner`` name."""


def route(planner: Planner, cost: np.ndarray, felt: np.ndarray, start: Cell, goal: Cell,
          again: bool = False) -> tuple[list[Cell], np.ndarray]:
    """A path to ``goal`` and the costs it was planned on: on ``cost`` (the goal cell capped at
    GOAL_COST_CAP); if walled off, through walls only believed (not ``felt`` by the bumper) at
    THROUGH_WALL; then through any wall; at last the straight step. ``again``: a replan."""
    cost = cost.copy()
    cost[goal] = min(cost[goal], GOAL_COST_CAP) if np.isfinite(cost[goal]) else GOAL_COST_CAP
    search = planner.replan if again else planner.plan
    attempts = (cost, np.where(np.isinf(cost) & ~felt, THROUGH_WALL, cost),
                np.where(np.isinf(cost), THROUGH_WALL, cost))
    for attempt in attempts:
        try:
            return search(attempt, start, goal), attempt
        except NoPath:
            continue
    return [start, goal], attempts[-1]


def a_star(cost: np.ndarray, start: Cell, goal: Cell) -> list[Cell]:
    """Cheapest 8-connected path of cells from ``start`` to ``goal`` (both included).

    A step costs its length (1 or sqrt 2 cells) times the mean cost of the two cells; a diagonal
    step may not cut the corner of a wall. The start cell is always allowed (the robot is there);
    an impassable goal raises :class:`NoPath`, as does a goal walled off.
    """
    rows, cols = cost.shape
    sr, sc = start
    gr, gc = goal
    if not (0 <= gr < rows and 0 <= gc < cols) or not np.isfinite(cost[gr, gc]):
        raise NoPath(f"goal cell {goal} is believed impassable")
    free = np.isfinite(cost)
    c = np.where(free, cost, 0.0)
    if not free[sr, sc]:
        free[sr, sc] = True
        c[sr, sc] = c.max()
    floor = float(c[free].min())
    # flat indices into the grid padded with a ring of wall: no bounds checks, and ties in the
    # heap break in the same (row, col) order as tuples would
    width = cols + 2
    path = _search(np.pad(c, 1).ravel(), np.pad(~free, 1, constant_values=True).ravel(),
                   _STEPS[0] * width + _STEPS[1], _STEPS[0] * width, _STEPS[1], _LENGTHS,
                   (sr + 1) * width + sc + 1, (gr + 1) * width + gc + 1,
                   _octile(rows + 2, width, goal, floor))
    if path.size == 0:
        raise NoPath(f"no path from {start} to {goal} through cells believed passable")
    return [(i // width - 1, i % width - 1) for i in path.tolist()]


_STEPS = np.array([[dr for dr, _, _ in MOVES], [dq for _, dq, _ in MOVES]], dtype=np.int64)
_LENGTHS = np.array([length for _, _, length in MOVES])


@jit
def _search(costs, walls, offsets, downs, acrosses, lengths, source, target, heuristic):
    """A* on the flat padded grid: the cells of the cheapest path from ``source`` to
    ``target`` (empty if there is none). A step costs its length times the mean cost of its
    two cells; a diagonal step may not cut a wall's corner. Compiled: Python's heapq did the
    same pops in the same order, a few times slower."""
    best = np.full(costs.size, np.inf)
    best[source] = 0.0
    parent = np.full(costs.size, -1, np.int64)
    frontier = [(0.0, 0.0, source)]
    while len(frontier):
        _, g, here = heapq.heappop(frontier)
        if here == target:
            n = 1
            while parent[here] >= 0:
                here = parent[here]
                n += 1
            path = np.empty(n, np.int64)
            here = target
            for i in range(n - 1, -1, -1):
                path[i] = here
                here = parent[here]
            return path
        if g > best[here]:
            continue
        here_cost = costs[here]
        for s in range(offsets.size):
            there = here + offsets[s]
            down, across = downs[s], acrosses[s]
            if walls[there] or (down != 0 and across != 0
                                and (walls[here + across] or walls[here + down])):
                continue
            ng = g + lengths[s] * 0.5 * (here_cost + costs[there])
            if ng < best[there]:
                best[there] = ng
                parent[there] = here
                heapq.heappush(frontier, (ng + heuristic[there], ng, there))
    return np.empty(0, np.int64)


def _octile(rows: int, width: int, goal: Cell, floor: float) -> list[float]:
    """The octile distance to ``goal`` at the cheapest cell cost ``floor``, for every cell of the
    padded grid (``rows`` x ``width``, flat)."""
    dy, dx = np.abs(np.arange(rows) - 1 - goal[0]), np.abs(np.arange(width) - 1 - goal[1])
    far, near = np.maximum.outer(dy, dx), np.minimum.outer(dy, dx)
    return (floor * (far + (SQRT2 - 1.0) * near)).ravel()
