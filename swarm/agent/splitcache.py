"""The split cache: directed mutation without re-searching what did not change.

For every tree it keeps the leaf each reservoir sample sits in (``Reservoirs.leaf``), each leaf's
best split, and the leaves whose samples changed since (a sample arrived or was evicted, the leaf
is new, the tree gained a feature or class). A grow re-searches only those leaves and finds the
split a full search would; the trees due to grow at one step are searched in one vectorized pass
(:meth:`SplitCache.prefetch`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.agent.builder import TreeBuilder, split_search
from swarm.agent.reservoir import Marks, Reservoirs
from swarm.agent.tree import Tree

__all__ = ["SplitCache", "TreeSlot"]


@dataclass(frozen=True)
class TreeSlot:
    """Tree ``i`` of a population with its global feature columns ``cols`` and classes
    ``classes``, and ``local``: each global class's column in the tree (-1: it lacks it)."""

    i: int
    tree: Tree
    cols: np.ndarray
    classes: np.ndarray
    local: np.ndarray
    knows_all: bool

    def lacks_classes(self, y: np.ndarray) -> bool:
        """Whether one of the global labels ``y`` is of a class the tree lacks."""
        return not self.knows_all and bool((self.local[y] < 0).any())


class SplitCache:
    """Cached best splits of ``n_trees`` trees whose samples are in ``res``."""

    def __init__(self, n_trees: int, res: Reservoirs, builder: TreeBuilder) -> None:
        self.res = res
        self.builder = builder
        self.best: list[dict[int, tuple]] = [{} for _ in range(n_trees)]
        self.dirty: list[set[int]] = [{0} for _ in range(n_trees)]
        self.version = [-1] * n_trees  # the tree's renumberings its leaves were found at

    def mark(self, marks: Marks) -> None:
        """The leaves whose samples changed (from :meth:`Reservoirs.store`)."""
        dirty = self.dirty
        for t, leaf in zip(*marks, strict=True):
            dirty[t].add(leaf)

    def invalidate(self, i: int, tree: Tree) -> None:
        """Forget tree i's cached splits (its features or classes changed)."""
        self.best[i] = {}
        self.dirty[i] = set(tree.leaves().tolist())

    def forget(self, i: int) -> None:
        """Tree i is new or was changed outside the cache: find its leaves again when used."""
        self.version[i] = -1

    def sync(self, s: TreeSlot) -> None:
        """Recompute the tree's reservoir leaves if its nodes were renumbered or it is new."""
        tree = s.tree
        if self.version[s.i] == tree.renumberings:
            return
        n = int(self.res.n[s.i])
        if n:
            self.res.leaf[s.i, :n] = tree.apply(self.res.X[s.i, :n][:, s.cols])
        self.invalidate(s.i, tree)
        self.version[s.i] = tree.renumberings

    def prune(self, s: TreeSlot, budget: int) -> None:
        """Collapse least-gain nodes until the tree is within ``budget`` nodes."""
        tree = s.tree
        self.sync(s)
        leaf_of = self.res.leaf[s.i, : int(self.res.n[s.i])]
        best, dirty = self.best[s.i], self.dirty[s.i]
        while tree.n_nodes > budget:
            pruned = self.builder.prune(tree)
            if pruned is None:
                break
            node, left, right = pruned
            leaf_of[(leaf_of == left) | (leaf_of == right)] = node
            best.pop(left, None)
            best.pop(right, None)
            dirty.add(node)

    def _live_dirty(self, s: TreeSlot) -> list[int]:
        """The tree's changed leaves that may split (live, above max_depth); clears the marks."""
        tree, best, dirty = s.tree, self.best[s.i], self.dirty[s.i]
        feature, depth, n = tree.feature, tree.node_depth, tree.size
        max_depth = self.builder.max_depth
        live = [d for d in dirty if 0 <= d < n and feature[d] == -1 and depth[d] < max_depth]
        for leaf in dirty:
            best.pop(leaf, None)
        dirty.clear()
        return live

    def grow(self, s: TreeSlot) -> bool:
        """The tree's best leaf split on its reservoir, re-searching only the changed leaves."""
        i, tree, cols, res = s.i, s.tree, s.cols, self.res
        n = int(res.n[i])
        if n < 2 or not tree.features or not tree.classes:
            return False
        self.sync(s)
        if s.lacks_classes(res.y[i, :n]):  # search without the cache
            y = s.local[res.y[i, :n]]
            keep = y >= 0
            X = res.X[i, :n][:, cols]
            grown = self.builder.grow(tree, X[keep], y[keep])
            self.forget(i)
            return grown
        leaf_of = res.leaf[i, :n]
        best, dirty = self.best[i], self.dirty[i]
        if dirty:
            d = self._live_dirty(s)
            if d:
                X = res.X[i, :n][:, cols]
                y = s.local[res.y[i, :n]]
                best.update(self.builder.best_splits(tree, X, y, leaf_of, d, n_total=1.0))
        if not best:
            return False
        total = float(n)
        leaf = min(best, key=lambda k: (-(best[k][0] / total), k))
        gn, j, thr, lc, rc = best.pop(leaf)
        if gn / total <= 1e-12:
            best[leaf] = (gn, j, thr, lc, rc)
            return False
        tree.split(leaf, j, thr, lc, rc)
        if tree.renumberings != self.version[i]:
            self.sync(s)
            return True
        rows = np.flatnonzero(leaf_of == leaf)
        left, right = int(tree.left[leaf]), int(tree.right[leaf])
        leaf_of[rows] = np.where(res.X[i, rows, cols[j]] <= thr, left, right)
        dirty.update((left, right))
        return True

    def prefetch(self, slots: list[TreeSlot], n_classes: int) -> None:
        """Search the changed leaves of all ``slots`` (trees about to grow) in one vectorized pass.

        Trees mutate independently (no randomness), so filling their caches together gives the
        splits each :meth:`grow` would find alone; a tree's columns are padded with NaN (never
        split) and its classes are the forest's (zero columns do not change a gain).
        """
        res = self.res
        todo = []  # (slot, its changed leaves that may split)
        for s in slots:
            self.sync(s)
            n = int(res.n[s.i])
            if not self.dirty[s.i] or s.lacks_classes(res.y[s.i, :n]):
                continue
            leaves = self._live_dirty(s)
            if leaves:
                todo.append((s, leaves))
        if todo:
            self._search(todo, n_classes)

    def _search(self, todo: list[tuple[TreeSlot, list[int]]], n_classes: int) -> None:
        S = 1 << 24  # group id = tree * S + leaf
        res = self.res
        # the reservoir samples of those leaves, ordered by (tree, leaf, slot)
        trees = np.array([s.i for s, _ in todo], dtype=np.int64)
        width = max(s.tree.size for s, _ in todo)
        wanted = np.zeros((len(todo), width), dtype=bool)
        wanted.ravel()[[q * width + leaf for q, (_, ls) in enumerate(todo) for leaf in ls]] = True
        live = np.arange(res.size) < res.n[trees][:, None]
        leaf_of = np.where(live, res.leaf[trees], 0)  # slots past the fill may be stale
        live &= np.take_along_axis(wanted, leaf_of, axis=1)
        q, slot = np.nonzero(live)
        key = q * width + leaf_of[q, slot]
        order = np.argsort(key, kind="stable")
        q, slot = q[order], slot[order]
        at = trees[q]
        group = at * S + leaf_of[q, slot]
        y = res.y[at, slot]
        # each tree's columns, padded with NaN (never split) to the widest
        ncols = [s.cols.size for s, _ in todo]
        colmap = np.zeros((len(todo), max(ncols)), dtype=np.int64)
        for r, (s, _) in enumerate(todo):
            colmap[r, : ncols[r]] = s.cols
        V = res.X[at[:, None], slot[:, None], colmap[q]]
        if min(ncols) < colmap.shape[1]:
            V[np.arange(colmap.shape[1]) >= np.array(ncols)[q][:, None]] = np.nan
        found = split_search(V, y, group, n_classes, self.builder.min_samples_leaf)
        if found is None:
            return
        g, gain_n, j, thr, lc, rc = found
        classes = {s.i: s.classes for s, _ in todo}
        for q, (gg, gn, jj, t) in enumerate(
            zip(g.tolist(), gain_n.tolist(), j.tolist(), thr.tolist(), strict=True)
        ):
            i, leaf = divmod(gg, S)
            tcls = classes[i]
            self.best[i][leaf] = (gn, jj, t, lc[q][tcls], rc[q][tcls])
