"""The map's grid as planners and checks see it: 8-connected moves, the cost of a path, and the
3x3 neighbourhood of every cell.

One cost model for everyone: a step from cell a to a neighbour b costs its length (1 or sqrt 2
cells) times the mean of the two cells' costs, a cell's cost being the time to cross it (1/Kp at
passability Kp). The agent's planner plans on believed costs, the map checks on true ones.

>>> import numpy as np
>>> float(path_cost(np.array([[1.0, 2.0], [1.0, 1.0]]), [(0, 0), (0, 1), (1, 1)]))
3.0
>>> int(dilate(np.eye(3, dtype=bool)).sum()), int(erode(np.ones((3, 3), dtype=bool)).sum())
(9, 1)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MOVES", "SQRT2", "dilate", "erode", "path_cost"]

SQRT2 = math.sqrt(2.0)
MOVES = ((-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
         (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2))
"""The 8 moves (d_row, d_col, length in cells): straight ones first."""


def path_cost(cost: np.ndarray, path: list[tuple[int, int]]) -> float:
    """The cost of a path of cells on ``cost`` (inf if it crosses a wall)."""
    total = 0.0
    for (r, q), (nr, nq) in zip(path, path[1:], strict=False):
        length = SQRT2 if (r != nr and q != nq) else 1.0
        total += length * 0.5 * (cost[r, q] + cost[nr, nq])
    return total


def _neighbourhood(mask: np.ndarray, outside: bool, combine) -> np.ndarray:
    p = np.pad(mask, 1, constant_values=outside)
    rows, cols = mask.shape
    out = mask.copy()
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            out = combine(out, p[dr : dr + rows, dc : dc + cols])
    return out


def dilate(mask: np.ndarray) -> np.ndarray:
    """True where the cell or one of its 8 neighbours is True."""
    return _neighbourhood(mask, False, np.logical_or)


def erode(mask: np.ndarray) -> np.ndarray:
    """True where the cell and all its 8 neighbours are True (outside the grid counts False)."""
    return _neighbourhood(mask, False, np.logical_and)
