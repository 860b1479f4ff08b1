"""What grows a tree: entropy, information gain, the split search, and :class:`TreeBuilder`.

As scikit-learn keeps ``Tree`` (the arrays) apart from its ``Splitter`` and ``TreeBuilder``, a
:class:`~swarm.agent.tree.Tree` here only stores nodes and answers queries; the builder decides
which leaf to split and how (the paper's entropy dichotomization), grows a whole tree best-first
and prunes the node of least gain. It works through the tree's declared API only.

Information gain of a split of a node holding samples S into S_d and S_!d is the paper's
``H(S) - P(S_d|S) H(S_d) - P(S_!d|S) H(S_!d)``. When the builder picks *which* leaf to split
(``grow``) or which node to collapse (``prune``) it compares the gain weighted by the share of the
tree's samples that reach the node, ``|S| / |S_root| * gain``: the decrease of the tree's
conditional entropy over its whole sample set. Unweighted, a two-sample leaf would always win.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TreeBuilder", "entropy", "information_gain", "node_gains", "split_search"]

Split = tuple[float, int, float, np.ndarray, np.ndarray]
"""(weighted gain, feature column, threshold, left class counts, right class counts)"""


def entropy(counts: np.ndarray) -> np.ndarray:
    """Shannon entropy in bits of class-count rows (last axis); 0 for an empty row."""
    counts = np.asarray(counts, dtype=np.float64)
    n = counts.sum(axis=-1)
    n_safe = n + (n == 0)
    c_log_c = (counts * np.log2(counts + (counts == 0))).sum(axis=-1)
    return np.maximum(np.log2(n_safe) - c_log_c / n_safe, 0.0)


def information_gain(parent: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``H(S) - P(S_l|S) H(S_l) - P(S_r|S) H(S_r)`` from class counts (rows broadcast)."""
    left = np.asarray(left, dtype=np.float64)
    right = np.asarray(right, dtype=np.float64)
    nl = left.sum(axis=-1)
    nr = right.sum(axis=-1)
    n = np.where(nl + nr > 0, nl + nr, 1.0)
    return entropy(parent) - (nl * entropy(left) + nr * entropy(right)) / n


def _xlogx(x: np.ndarray) -> np.ndarray:
    """``x * log2(x)`` of counts (0 at 0); ``n H(S) = xlogx(n) - sum xlogx(counts)``."""
    return x * np.log2(np.maximum(x, 1.0))


def _class_sum(table: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``table[counts].sum(axis=-1)`` for a few classes: the same additions in the same order,
    without numpy's slow reduction over a short last axis."""
    total = table[counts[..., 0]]
    for c in range(1, counts.shape[-1]):
        total = total + table[counts[..., c]]
    return total


def split_search(
    V: np.ndarray, y: np.ndarray, group: np.ndarray, n_cls: int, min_samples_leaf: int
):
    """The best split of every group of rows (rows sorted by ``group``), or None if none splits.

    Returns arrays (group id, gain * |S_group|, column, threshold, left counts, right counts),
    one entry per group that has a valid split: highest gain, then lowest column, then lowest
    threshold. A split puts at least ``min_samples_leaf`` rows on each side and falls between
    two distinct finite values (NaN goes right); an all-NaN column never splits. One
    vectorized pass over the (position x column) grid, a few dozen numpy calls in all.
    """
    m = V.shape[0]
    if m < 2 or V.shape[1] == 0:
        return None
    first = np.ones(m, dtype=bool)
    first[1:] = group[1:] != group[:-1]
    starts = np.flatnonzero(first)
    gpos = np.cumsum(first) - 1
    ends = np.append(starts[1:], m)
    # every column sorted by (group, value), NaN last within its group (lexsort is stable; on
    # the groups' ranks in the smallest integer type it is faster than on the group ids)
    rank = gpos.astype(np.min_scalar_type(starts.size))
    order = np.lexsort((V, np.broadcast_to(rank[:, None], V.shape)), axis=0)
    vs = np.take_along_axis(V, order, axis=0)
    cum = np.cumsum(y[order][..., None] == np.arange(n_cls), axis=0)  # (m, f, C)
    base = np.zeros((starts.size,) + cum.shape[1:], dtype=cum.dtype)
    base[1:] = cum[starts[1:] - 1]
    total = cum[ends - 1] - base  # (groups, f, C): the same in every column
    left = cum - base[gpos]  # a split after position p: the group's positions up to p go left
    right = total[gpos] - left
    nl = np.arange(1, m + 1) - starts[gpos]
    nr = (ends - starts)[gpos] - nl
    # n H(S) = xlogx(n) - sum xlogx(counts), from a table of xlogx of integers
    table = _xlogx(np.arange(m + 1, dtype=np.float64))
    parent = table[ends - starts] - _class_sum(table, total[:, 0])
    w = _class_sum(table, left) + _class_sum(table, right)  # (m, f)
    w += (parent[gpos] - table[nl] - table[nr])[:, None]
    msl = max(min_samples_leaf, 1)
    ok = (nl >= msl) & (nr >= msl)
    cur, nxt = vs[:-1], vs[1:]
    valid = np.zeros(vs.shape, dtype=bool)
    valid[:-1] = ok[:-1, None] & ~np.isnan(cur) & ((cur < nxt) | np.isnan(nxt))
    w = np.where(valid, np.maximum(w, 0.0), -np.inf)  # gain * |S_group|
    gmax = np.maximum.reduceat(w, starts, axis=0)  # (groups, f)
    bf = gmax.argmax(axis=1)  # first maximum: lowest column
    top = gmax[np.arange(starts.size), bf]
    hit = np.flatnonzero(w[np.arange(m), bf[gpos]] == top[gpos])
    head = np.ones(hit.size, dtype=bool)
    head[1:] = gpos[hit[1:]] != gpos[hit[:-1]]
    bp = hit[head]  # first hit of each group: lowest position
    bp = bp[np.isfinite(top[gpos[bp]])]
    if not bp.size:
        return None
    bg = gpos[bp]
    bf = bf[bg]
    lo_v, hi_v = vs[bp, bf], vs[bp + 1, bf]
    mid = (lo_v + hi_v) / 2.0
    thr = np.where(np.isnan(hi_v), lo_v, np.where(mid < hi_v, mid, lo_v))
    lc = left[bp, bf].astype(np.float64)
    rc = right[bp, bf].astype(np.float64)
    return group[starts[bg]], top[bg], bf, thr, lc, rc


class TreeBuilder:
    """Grows and prunes trees by entropy dichotomization.

    Parameters
    ----------
    max_depth
        Deepest leaf a split may make (None: no limit).
    min_samples_leaf
        Fewest samples on each side of a split.
    min_gain
        A split must gain more than this (weighted) to be made.
    """

    def __init__(
        self, max_depth: int | None = None, min_samples_leaf: int = 1, min_gain: float = 0.0
    ) -> None:
        self.max_depth = max_depth
        self.min_samples_leaf = min_samples_leaf
        self.min_gain = min_gain

    def best_splits(
        self,
        tree: Any,
        X: np.ndarray,
        yi: np.ndarray,
        leaf_of: np.ndarray,
        candidates: Any,
        n_total: float | None = None,
    ) -> dict[int, Split]:
        """Best split per candidate leaf of ``tree``, for samples ``X`` (tree's columns) with
        class indices ``yi`` that sit in leaves ``leaf_of``.

        The gain is weighted by ``|S_leaf| / n_total`` (``n_total``: rows of ``X`` by default);
        ``n_total=1`` gives ``gain * |S_leaf|``, which a cache can weight later. One vectorized
        pass over every candidate leaf and feature: a few dozen numpy calls whatever their number.
        """
        n_cls = max(len(tree.classes), 1)
        if X.shape[1] == 0:
            return {}
        cand = np.zeros(tree.size, dtype=bool)
        cand[candidates] = True
        rows = np.flatnonzero(cand[leaf_of])
        m = rows.size
        if m < 2:
            return {}
        n_total = float(X.shape[0]) if n_total is None else float(n_total)
        rows = rows[np.argsort(leaf_of[rows], kind="stable")]  # grouped by leaf
        found = split_search(X[rows], yi[rows], leaf_of[rows], n_cls, self.min_samples_leaf)
        out = {}
        if found is None:
            return out
        leaf, gain_n, j, t, lc, rc = found
        for q, (k, g, jj, tt) in enumerate(
            zip(leaf.tolist(), (gain_n / n_total).tolist(), j.tolist(), t.tolist(), strict=True)
        ):
            out[k] = (g, jj, tt, lc[q], rc[q])
        return out

    def grow(self, tree: Any, X: np.ndarray, yi: np.ndarray) -> bool:
        """Split the leaf whose best split has the highest weighted gain on (X, yi); False when
        no split gains."""
        if X.shape[0] < 2 or X.shape[1] == 0 or not tree.classes:
            return False
        leaf_of = tree.apply(X)
        leaves = tree.leaves()
        if self.max_depth is not None:
            leaves = leaves[tree.node_depth[leaves] < self.max_depth]
        return self._split_best(tree, self.best_splits(tree, X, yi, leaf_of, leaves))

    def _split_best(self, tree: Any, best: dict[int, Split]) -> bool:
        if not best:
            return False
        leaf = min(best, key=lambda k: (-best[k][0], k))
        w, j, thr, lc, rc = best[leaf]
        if w <= self.min_gain or w <= 1e-12:
            return False
        tree.split(leaf, j, thr, lc, rc)
        return True

    def fit(
        self, tree: Any, X: np.ndarray, yi: np.ndarray, max_nodes: int | None = None
    ) -> None:
        """Reset ``tree`` to a root counting (X, yi) and grow it best-first (caching each leaf's
        best split) until no split gains or it would exceed ``max_nodes``."""
        n_cls = len(tree.classes)
        tree.reset(np.bincount(yi, minlength=n_cls)[:n_cls] if yi.size else 0.0)
        if X.shape[0] < 2 or X.shape[1] == 0:
            return
        leaf_of = np.zeros(X.shape[0], dtype=np.int64)
        best = self.best_splits(tree, X, yi, leaf_of, np.array([0]))
        depth = tree.node_depth
        while max_nodes is None or tree.n_nodes + 2 <= max_nodes:
            if self.max_depth is not None:
                best = {k: v for k, v in best.items() if depth[k] < self.max_depth}
            if not best:
                break
            leaf = min(best, key=lambda k: (-best[k][0], k))
            if not self._split_best(tree, {leaf: best[leaf]}):
                break
            del best[leaf]
            depth = tree.node_depth
            f, t = tree.feature[leaf], tree.threshold[leaf]
            kids = np.array([tree.left[leaf], tree.right[leaf]])
            rows = np.flatnonzero(leaf_of == leaf)
            leaf_of[rows] = np.where(X[rows, f] <= t, kids[0], kids[1])
            best.update(self.best_splits(tree, X, yi, leaf_of, kids))

    def prune(self, tree: Any) -> tuple[int, int, int] | None:
        """Collapse the internal node of least weighted gain whose children are both leaves
        (ties: the newest); returns (node, its former left, right child), None for a lone leaf."""
        nodes = tree.internal_nodes()
        if not nodes.size:
            return None
        feature, left, right = tree.feature, tree.left, tree.right
        twigs = nodes[(feature[left[nodes]] < 0) & (feature[right[nodes]] < 0)]
        gains = node_gains(tree)[twigs]
        node = int(twigs[np.lexsort((-twigs, gains))[0]])
        kids = tree.collapse(node)
        return node, kids[0], kids[1]


def node_gains(tree: Any) -> np.ndarray:
    """Weighted information gain of every node's split from its counts (NaN at leaves)."""
    n = tree.size
    feature, counts = tree.feature, tree.counts
    internal = feature >= 0
    gains = np.full(n, np.nan)
    if not internal.any() or not tree.classes:
        return gains
    nodes = np.flatnonzero(internal)
    parent = counts[nodes]
    lc = counts[tree.left[nodes]]
    rc = counts[tree.right[nodes]]
    root = max(float(counts[0].sum()), 1.0)
    gains[nodes] = information_gain(parent, lc, rc) * parent.sum(axis=1) / root
    return gains
