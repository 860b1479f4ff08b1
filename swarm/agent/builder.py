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

from swarm.agent.kernels import fit, grow_full, search_groups
from swarm.agent.packed import PackedForest

__all__ = ["TreeBuilder", "entropy", "information_gain", "log2_table", "node_gains",
           "split_search", "xlogx_table"]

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


_TABLE = _xlogx(np.arange(1025, dtype=np.float64))


def xlogx_table(n: int) -> np.ndarray:
    """``xlogx`` of the integers 0 to at least ``n - 1``, computed by numpy (the kernels look
    it up rather than take the C library's logarithm, which differs from numpy's in the last
    bit on some machines)."""
    global _TABLE
    if _TABLE.size < n:
        _TABLE = _xlogx(np.arange(max(n, 2 * _TABLE.size), dtype=np.float64))
    return _TABLE


with np.errstate(divide="ignore"):
    _LOG2 = np.log2(np.arange(1025, dtype=np.float64))


def log2_table(n: int) -> np.ndarray:
    """numpy's ``log2`` of the integers 0 to at least ``n - 1`` (-inf at 0)."""
    global _LOG2
    if _LOG2.size < n:
        with np.errstate(divide="ignore"):
            _LOG2 = np.log2(np.arange(max(n, 2 * _LOG2.size), dtype=np.float64))
    return _LOG2


def split_search(
    V: np.ndarray, y: np.ndarray, group: np.ndarray, n_cls: int, min_samples_leaf: int
):
    """The best split of every group of rows (rows sorted by ``group``), or None if none splits.

    Returns arrays (group id, gain * |S_group|, column, threshold, left counts, right counts),
    one entry per group that has a valid split: highest gain, then lowest column, then lowest
    threshold. A split puts at least ``min_samples_leaf`` rows on each side and falls between
    two distinct finite values (NaN goes right); an all-NaN column never splits. One compiled
    pass per group (:func:`swarm.agent.kernels.best_split`).
    """
    m = V.shape[0]
    if m < 2 or V.shape[1] == 0:
        return None
    first = np.ones(m, dtype=bool)
    first[1:] = group[1:] != group[:-1]
    starts = np.flatnonzero(first)
    ends = np.append(starts[1:], m)
    gain, col, thr, lc, rc = search_groups(
        np.ascontiguousarray(V.T, dtype=np.float64), np.ascontiguousarray(y, dtype=np.int64),
        starts, ends, int(n_cls), int(min_samples_leaf), xlogx_table(m + 1))
    hit = np.flatnonzero(col >= 0)
    if not hit.size:
        return None
    return group[starts[hit]], gain[hit], col[hit], thr[hit], lc[hit], rc[hit]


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

    @property
    def depth_limit(self) -> int:
        return (1 << 62) if self.max_depth is None else int(self.max_depth)

    def grow(self, tree: Any, X: np.ndarray, yi: np.ndarray) -> bool:
        """Split the leaf whose best split has the highest weighted gain on (X, yi); False when
        no split gains."""
        if X.shape[0] < 2 or X.shape[1] == 0 or not tree.classes:
            return False
        pack = _one_tree_pack(tree, X.shape[0])
        X, yi = np.ascontiguousarray(X, np.float64), np.ascontiguousarray(yi, np.int64)
        grown = grow_full(pack.nodes, pack.thr, pack.counts, pack.meta, pack.tcols, pack.tcls, 0,
                          X, yi, self.depth_limit, self.min_samples_leaf, float(self.min_gain),
                          xlogx_table(X.shape[0] + 1))
        tree.become(pack.tree(0))
        return grown

    def fit(
        self, tree: Any, X: np.ndarray, yi: np.ndarray, max_nodes: int | None = None
    ) -> None:
        """Reset ``tree`` to a root counting (X, yi) and grow it best-first (caching each leaf's
        best split) until no split gains or it would exceed ``max_nodes``."""
        pack = _one_tree_pack(tree, X.shape[0])
        X, yi = np.ascontiguousarray(X, np.float64), np.ascontiguousarray(yi, np.int64)
        fit(pack.nodes, pack.thr, pack.counts, pack.meta, pack.tcols, pack.tcls, 0, X, yi,
            -1 if max_nodes is None else int(max_nodes), self.depth_limit,
            self.min_samples_leaf, float(self.min_gain), xlogx_table(X.shape[0] + 1))
        tree.become(pack.tree(0))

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


def _one_tree_pack(tree: Any, n_rows: int) -> PackedForest:
    """``tree`` alone in a pack (its columns and classes its own), with room to grow on
    ``n_rows`` rows, for the kernels that grow it."""
    n_cls = len(tree.classes)
    pack = PackedForest(1, 1, n_cls, seg=max(tree.capacity, tree.size + 2, 4 * n_rows + 8))
    pack.load(0, tree, np.arange(len(tree.features)), np.arange(n_cls))
    return pack
