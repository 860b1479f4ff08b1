"""What the forest remembers of the stream: each tree's sample reservoir S_i and the recent samples.

Reservoirs are "biased": once full, a new sample replaces a random one, so a reservoir holds its
tree's recent samples (exponentially fading) and the forest follows drift. Rows are in the
forest's global feature columns (NaN where a sample lacked a feature); labels are global class
indices. Each slot also remembers the tree-local leaf its sample sits in (for the split cache).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from swarm.agent.stream import Stream

__all__ = ["RecentSamples", "Reservoirs"]

FEW_PAIRS = 16  # (row, tree) pairs at most that are stored by a Python loop

Marks = tuple[list[int], list[int]]
"""(trees, leaves): the tree-local leaves whose samples changed, in the order they changed."""


class Reservoirs:
    """``size`` sample slots for each of ``n_trees`` trees; ``stream`` (the forest's
    :class:`swarm.agent.stream.Stream`) picks the slots evicted."""

    def __init__(self, n_trees: int, size: int, stream: Stream) -> None:
        self.size = size
        self.stream = stream
        self.X = np.zeros((n_trees, size, 0))
        self.y = np.zeros((n_trees, size), dtype=np.int64)
        self.n = np.zeros(n_trees, dtype=np.int64)
        self.leaf = np.zeros((n_trees, size), dtype=np.int64)

    def add_features(self, n: int) -> None:
        """``n`` more feature columns, NaN in every stored sample."""
        self.X = np.concatenate([self.X, np.full(self.X.shape[:2] + (n,), np.nan)], axis=2)

    def store(self, rows, trees, Xg: np.ndarray, yi: np.ndarray, leaves: np.ndarray) -> Marks:
        """Put rows ``rows`` of (Xg, yi) into the reservoirs of ``trees`` (pairs grouped by tree);
        ``leaves``: the tree-local leaf each reached. Returns the leaves evicted and filled."""
        R = self.size
        if not rows.size:
            return [], []
        if rows.size <= FEW_PAIRS:
            return self._store_few(rows, trees, Xg, yi, leaves)
        starts = np.r_[0, np.flatnonzero(trees[1:] != trees[:-1]) + 1]
        rank = np.arange(trees.size) - np.repeat(starts, np.diff(np.r_[starts, trees.size]))
        slot = self.n[trees] + rank
        full = slot >= R
        n_full = int(full.sum())
        marked_trees: list[int] = []
        marked_leaves: list[int] = []
        if n_full:
            slot[full] = self.stream.numpy.integers(0, R, size=n_full)
            # the evicted samples leave their leaves (an index may be stale: filtered on use)
            marked_trees += trees[full].tolist()
            marked_leaves += self.leaf[trees[full], slot[full]].tolist()
        marked_trees += trees.tolist()
        marked_leaves += leaves.tolist()
        self.X[trees, slot] = Xg[rows]
        self.y[trees, slot] = yi[rows]
        self.leaf[trees, slot] = leaves
        self.n = np.minimum(self.n + np.bincount(trees, minlength=self.n.size), R)
        return marked_trees, marked_leaves

    def _store_few(self, rows, trees, Xg: np.ndarray, yi: np.ndarray, leaves: np.ndarray) -> Marks:
        """``store`` for a few pairs, in Python (the same slots and random draws)."""
        R = self.size
        trees_l, rows_l, leaves_l = trees.tolist(), rows.tolist(), leaves.tolist()
        fill = self.n.tolist()
        slots, full = [], []
        for q, t in enumerate(trees_l):
            slot = fill[t]
            fill[t] += 1
            if slot >= R:
                full.append(q)
            slots.append(slot)
        marked_trees: list[int] = []
        marked_leaves: list[int] = []
        if full:
            drawn = self.stream.numpy.integers(0, R, size=len(full)).tolist()
            for q, slot in zip(full, drawn, strict=True):
                slots[q] = slot
                marked_trees.append(trees_l[q])
                marked_leaves.append(int(self.leaf[trees_l[q], slot]))
        for t, r, slot, leaf in zip(trees_l, rows_l, slots, leaves_l, strict=True):
            self.X[t, slot] = Xg[r]
            self.y[t, slot] = yi[r]
            self.leaf[t, slot] = leaf
        self.n = np.minimum(np.array(fill, dtype=np.int64), R)
        return marked_trees + trees_l, marked_leaves + leaves_l

    def fill(self, i: int, Xg: np.ndarray, yi: np.ndarray) -> None:
        """Tree ``i``'s reservoir becomes exactly (Xg, yi)."""
        m = yi.size
        self.X[i, :m] = Xg
        self.y[i, :m] = yi
        self.n[i] = m

    def state(self) -> dict[str, Any]:
        return {"res_X": self.X.copy(), "res_y": self.y.copy(), "res_n": self.n.copy()}

    def load_state(self, d: dict[str, Any], n_features: int) -> None:
        P, R = self.y.shape
        self.X = np.asarray(d["res_X"], np.float64).reshape(P, R, n_features).copy()
        self.y = np.asarray(d["res_y"], np.int64).reshape(P, R).copy()
        self.n = np.asarray(d["res_n"], np.int64).copy()


class RecentSamples:
    """The last ``size`` samples the forest learned, a ring (to judge and teach adopted trees)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.X = np.zeros((size, 0))
        self.y = np.zeros(size, dtype=np.int64)
        self.ring = np.zeros(2, dtype=np.int64)  # samples held, slot of the next

    @property
    def n(self) -> int:
        return int(self.ring[0])

    @property
    def pos(self) -> int:
        return int(self.ring[1])

    def add_features(self, n: int) -> None:
        self.X = np.concatenate([self.X, np.full((self.size, n), np.nan)], 1)

    def serials(self, slots: np.ndarray, last: int) -> np.ndarray:
        """The serials (how many samples were learned before each) of the samples in ``slots``,
        ``last`` being the newest one's: a sample keeps its serial as the ring turns."""
        return last - (self.pos - 1 - np.asarray(slots, dtype=np.int64)) % self.size

    def slots(self, serials: np.ndarray, last: int) -> np.ndarray:
        """Where the samples of these ``serials`` (still held) are in the ring."""
        return (self.pos - 1 - (last - np.asarray(serials, dtype=np.int64))) % self.size

    def oldest_first(self) -> np.ndarray:
        """Indices of the samples held, oldest first."""
        return (self.pos + np.arange(self.n)) % self.n

    def state(self) -> dict[str, Any]:
        return {"buf_X": self.X.copy(), "buf_y": self.y.copy(), "buf_n": self.n,
                "buf_pos": self.pos}

    def load_state(self, d: dict[str, Any], n_features: int) -> None:
        self.X = np.asarray(d["buf_X"], np.float64).reshape(self.size, n_features).copy()
        self.y = np.asarray(d["buf_y"], np.int64).copy()
        self.ring[:] = int(d["buf_n"]), int(d["buf_pos"])
