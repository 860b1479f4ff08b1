"""A classification tree grown by entropy dichotomization, stored as parallel numpy arrays.

Node ``i`` of a tree is described by ``feature[i]`` (index into ``features`` of the split feature,
``-1`` at a leaf), ``threshold[i]`` (go left when ``x[feature] <= threshold``), ``left[i]`` and
``right[i]`` (child indices, ``-1`` at a leaf) and ``counts[i]`` (class counts of the samples that
reached the node, in the column order of ``classes``). This is the layout of scikit-learn's
``_tree.pyx`` and the wire form of ``to_dict``.

Information gain of a split of a node holding samples S into S_d and S_!d is the paper's
``H(S) - P(S_d|S) H(S_d) - P(S_!d|S) H(S_!d)``. When a tree picks *which* leaf to split (``grow``)
or which node to collapse (``prune``) it compares the gain weighted by the share of the tree's
samples that reach the node, ``|S| / |S_root| * gain``: the decrease of the tree's conditional
entropy over its whole sample set. Unweighted, a two-sample leaf would always win.

A missing value (NaN, only produced internally for a feature absent from a sample) goes right.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["Tree", "TreeFormatError", "entropy", "information_gain", "split_search"]


class TreeFormatError(ValueError):
    """Plain data that does not describe a consistent tree (raised by ``Tree.from_dict``)."""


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


def check_matrix(X: Any, n_features: int | None = None) -> np.ndarray:
    """``X`` as a finite 2-D float64 array, or a clear ``ValueError``."""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"features must be numeric: {exc}") from None
    if X.ndim == 1 and n_features is not None and X.shape[0] == n_features:
        X = X[None, :]
    if X.ndim != 2:
        raise ValueError(f"features must be a 2-D array (n_samples, n_features), got {X.shape}")
    if n_features is not None and X.shape[1] != n_features:
        raise ValueError(f"expected {n_features} feature columns, got {X.shape[1]}")
    if not np.isfinite(X).all():
        raise ValueError("features must be finite (found NaN or infinity)")
    return X


def check_label(label: Any) -> Any:
    """A label as a plain hashable int, float or str, or a clear ``ValueError``."""
    if isinstance(label, np.generic):
        label = label.item()
    if isinstance(label, bool):
        label = int(label)
    if isinstance(label, float) and not np.isfinite(label):
        raise ValueError(f"a float label must be finite, got {label!r}")
    if not isinstance(label, int | float | str):
        raise ValueError(f"labels must be int, float or str, got {type(label).__name__}")
    return label


def encode_labels(y: Any, classes: list | None = None) -> tuple[list, np.ndarray]:
    """Labels ``y`` as indices into ``classes`` (sorted unique labels when not given)."""
    if isinstance(y, np.ndarray) and y.dtype.kind in "iuf" and y.ndim == 1:
        if y.dtype.kind == "f" and not np.isfinite(y).all():
            raise ValueError("float labels must be finite")
        uniq, inv = np.unique(y, return_inverse=True)
        found = [check_label(u) for u in uniq]
    else:
        if isinstance(y, np.ndarray) and y.ndim != 1:
            raise ValueError(f"labels must be 1-D, got shape {y.shape}")
        labels = [check_label(v) for v in y]
        found = sorted(set(labels), key=lambda v: (isinstance(v, str), v))
        pos = {v: i for i, v in enumerate(found)}
        inv = np.fromiter((pos[v] for v in labels), dtype=np.int64, count=len(labels))
    if classes is None:
        return found, inv.astype(np.int64)
    index = {v: i for i, v in enumerate(classes)}
    classes = list(classes)
    for v in found:
        if v not in index:
            index[v] = len(classes)
            classes.append(v)
    remap = np.array([index[v] for v in found], dtype=np.int64)
    return classes, remap[inv] if len(found) else inv.astype(np.int64)


class Tree:
    """A binary classification tree over numeric features.

    Parameters
    ----------
    features
        Names of the features this tree may split on (its X_i); column ``j`` of every ``X``
        passed to this tree is ``features[j]``.
    classes
        Its labels (Y_i), in the column order of ``counts``.

    A new tree is a single empty leaf. ``Tree.fit`` grows a whole tree from data; ``grow`` and
    ``prune`` change it one split at a time. ``predict`` before any sample was counted returns
    ``None`` for every row and ``predict_proba`` a uniform distribution over ``classes`` (an
    ``(n, 0)`` array when there are no classes).

    >>> import numpy as np
    >>> X = np.array([[0.0], [1.0], [2.0], [3.0]])
    >>> tree = Tree.fit(X, ["low", "low", "high", "high"], max_depth=8)
    >>> tree.predict(np.array([[0.5], [2.5]])).tolist()
    ['low', 'high']
    >>> tree.n_nodes, tree.depth, float(tree.threshold[0])
    (3, 1, 1.5)
    """

    def __init__(self, features: Sequence[str], classes: Sequence[Any] = (), *, capacity: int = 7):
        self.features = [str(f) for f in features]
        self.classes = [check_label(c) for c in classes]
        capacity = max(1, int(capacity))
        self._feature = np.full(capacity, -1, dtype=np.int32)
        self._threshold = np.zeros(capacity, dtype=np.float64)
        self._left = np.full(capacity, -1, dtype=np.int32)
        self._right = np.full(capacity, -1, dtype=np.int32)
        self._depth = np.zeros(capacity, dtype=np.int32)
        self._counts = np.zeros((capacity, len(self.classes)), dtype=np.float64)
        self._n = 1  # slots in use; slots orphaned by prune stay until the next compaction
        self._n_live = 1
        self._compactions = 0  # renumberings so far: node indices held elsewhere are stale

    # ------------------------------------------------------------------ views
    @property
    def feature(self) -> np.ndarray:
        return self._feature[: self._n]

    @property
    def threshold(self) -> np.ndarray:
        return self._threshold[: self._n]

    @property
    def left(self) -> np.ndarray:
        return self._left[: self._n]

    @property
    def right(self) -> np.ndarray:
        return self._right[: self._n]

    @property
    def counts(self) -> np.ndarray:
        return self._counts[: self._n]

    @property
    def n_nodes(self) -> int:
        """Nodes reachable from the root."""
        return self._n_live

    @property
    def n_leaves(self) -> int:
        return (self._n_live + 1) // 2

    @property
    def depth(self) -> int:
        """Length of the longest root-to-leaf path (0 for a single leaf)."""
        if self._n == self._n_live:  # no slots orphaned by prune
            return int(self._depth[: self._n].max())
        return int(self._depth[: self._n][self._live_mask()].max())

    @property
    def n_samples(self) -> float:
        """Samples counted at the root."""
        return float(self._counts[0].sum()) if self.classes else 0.0

    def _live_mask(self) -> np.ndarray:
        # slots orphaned by prune are marked feature == -2 until the next compaction
        return self._feature[: self._n] != -2

    def leaves(self) -> np.ndarray:
        """Indices of the live leaves."""
        return np.flatnonzero(self._live_mask() & (self._feature[: self._n] < 0))

    # -------------------------------------------------------------- structure
    def _reserve(self, extra: int) -> None:
        need = self._n + extra
        cap = self._feature.shape[0]
        if need <= cap:
            return
        if self._n - self._n_live > self._n_live:
            self._compact()
            need = self._n + extra
            if need <= cap:
                return
        new_cap = max(need, 2 * cap)
        pad = new_cap - cap
        self._feature = np.concatenate([self._feature, np.full(pad, -1, np.int32)])
        self._threshold = np.concatenate([self._threshold, np.zeros(pad)])
        self._left = np.concatenate([self._left, np.full(pad, -1, np.int32)])
        self._right = np.concatenate([self._right, np.full(pad, -1, np.int32)])
        self._depth = np.concatenate([self._depth, np.zeros(pad, np.int32)])
        self._counts = np.concatenate([self._counts, np.zeros((pad, len(self.classes)))])

    def _order(self) -> np.ndarray:
        """Live nodes in breadth-first order (each child after its parent)."""
        order = [np.array([0])]
        frontier = order[0]
        while frontier.size:
            internal = frontier[self._left[frontier] >= 0]
            frontier = np.stack([self._left[internal], self._right[internal]], axis=1).ravel()
            order.append(frontier)
        return np.concatenate(order)

    def _compact(self) -> np.ndarray:
        """Renumber live nodes breadth-first; returns old index -> new index (-1: orphan)."""
        order = self._order()
        new_index = np.full(self._n, -1, dtype=np.int32)
        new_index[order] = np.arange(order.size, dtype=np.int32)
        n = order.size
        left = self._left[order]
        right = self._right[order]
        self._feature[:n] = self._feature[order]
        self._threshold[:n] = self._threshold[order]
        self._depth[:n] = self._depth[order]
        self._counts[:n] = self._counts[order]
        self._left[:n] = np.where(left >= 0, new_index[np.maximum(left, 0)], -1)
        self._right[:n] = np.where(right >= 0, new_index[np.maximum(right, 0)], -1)
        self._feature[n : self._n] = -1
        self._left[n : self._n] = -1
        self._right[n : self._n] = -1
        self._counts[n : self._n] = 0.0
        self._n = self._n_live = n
        self._compactions += 1
        self._last_map = new_index
        return new_index

    def add_class(self, label: Any) -> int:
        """Add a label to this tree's classes (a zero column of counts); returns its index."""
        label = check_label(label)
        if label in self.classes:
            return self.classes.index(label)
        self.classes.append(label)
        self._counts = np.concatenate([self._counts, np.zeros((self._counts.shape[0], 1))], axis=1)
        return len(self.classes) - 1

    def add_feature(self, name: str) -> int:
        """Let this tree use one more feature (appended as the last column of its ``X``)."""
        name = str(name)
        if name in self.features:
            return self.features.index(name)
        self.features.append(name)
        return len(self.features) - 1

    def _split(self, node: int, feature: int, threshold: float, lc: np.ndarray, rc: np.ndarray):
        before = self._compactions
        self._reserve(2)
        if self._compactions != before:  # the reservation renumbered the nodes
            node = int(self._last_map[node])
        left, right = self._n, self._n + 1
        self._n += 2
        self._n_live += 2
        self._feature[node] = feature
        self._threshold[node] = threshold
        self._left[node] = left
        self._right[node] = right
        for child, c in ((left, lc), (right, rc)):
            self._feature[child] = -1
            self._threshold[child] = 0.0
            self._left[child] = self._right[child] = -1
            self._depth[child] = self._depth[node] + 1
            self._counts[child] = c

    # ------------------------------------------------------------- prediction
    def apply(self, X: np.ndarray) -> np.ndarray:
        """Index of the leaf each row of ``X`` (already checked, float64) reaches."""
        node = np.zeros(X.shape[0], dtype=np.int64)
        rows = np.arange(X.shape[0])
        active = rows
        while active.size:
            nd = node[active]
            f = self._feature[nd]
            internal = f >= 0
            active, nd, f = active[internal], nd[internal], f[internal]
            if not active.size:
                break
            go_left = X[active, f] <= self._threshold[nd]
            node[active] = np.where(go_left, self._left[nd], self._right[nd])
        return node

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities ``(n, len(classes))`` from the counts of the leaf each row reaches.

        An empty leaf (no counts) gives a uniform distribution.
        """
        X = check_matrix(X, len(self.features))
        c = self._counts[self.apply(X)]
        total = c.sum(axis=1, keepdims=True)
        k = max(len(self.classes), 1)
        return np.where(total > 0, c / np.where(total > 0, total, 1.0), 1.0 / k)

    def predict(self, X: Any) -> np.ndarray:
        """The most frequent class at the leaf of each row (``None`` where nothing was counted)."""
        X = check_matrix(X, len(self.features))
        c = self._counts[self.apply(X)]
        labels = np.empty(X.shape[0], dtype=object)
        if not self.classes:
            return labels
        best = c.argmax(axis=1)
        known = c.sum(axis=1) > 0
        classes = np.asarray(self.classes, dtype=object)
        labels[known] = classes[best[known]]
        kinds = {type(v) for v in self.classes}
        if known.all() and len(kinds) == 1 and kinds <= {int, float, str}:
            return np.asarray(labels.tolist())
        return labels

    # --------------------------------------------------------------- learning
    def update(self, X: np.ndarray, yi: np.ndarray) -> None:
        """Count samples (class indices ``yi``) in every node on their path."""
        n_cls = len(self.classes)
        node = np.zeros(X.shape[0], dtype=np.int64)
        hits = [node.copy()]
        active = np.arange(X.shape[0])
        while active.size:
            nd = node[active]
            f = self._feature[nd]
            internal = f >= 0
            active, nd, f = active[internal], nd[internal], f[internal]
            if not active.size:
                break
            go_left = X[active, f] <= self._threshold[nd]
            node[active] = np.where(go_left, self._left[nd], self._right[nd])
            hits.append(node[active] * n_cls + yi[active])
        hits[0] = hits[0] * n_cls + yi
        flat = np.bincount(np.concatenate(hits), minlength=self._n * n_cls)
        self._counts[: self._n] += flat[: self._n * n_cls].reshape(self._n, n_cls)

    def _best_splits(
        self,
        X: np.ndarray,
        yi: np.ndarray,
        leaf_of: np.ndarray,
        candidates: np.ndarray,
        min_samples_leaf: int,
        n_total: float | None = None,
    ) -> dict[int, tuple[float, int, float, np.ndarray, np.ndarray]]:
        """Best split (weighted gain, feature, threshold, left counts, right counts) per leaf.

        The gain is weighted by ``|S_leaf| / n_total`` (``n_total``: rows of ``X`` by default);
        ``n_total=1`` gives ``gain * |S_leaf|``, which a cache can weight later. One vectorized
        pass over every candidate leaf and feature: a few dozen numpy calls whatever their number.
        """
        n_cls = max(len(self.classes), 1)
        if X.shape[1] == 0:
            return {}
        cand = np.zeros(self._n, dtype=bool)
        cand[candidates] = True
        rows = np.flatnonzero(cand[leaf_of])
        m = rows.size
        if m < 2:
            return {}
        n_total = float(X.shape[0]) if n_total is None else float(n_total)
        rows = rows[np.argsort(leaf_of[rows], kind="stable")]  # grouped by leaf
        found = split_search(X[rows], yi[rows], leaf_of[rows], n_cls, min_samples_leaf)
        out = {}
        if found is None:
            return out
        leaf, gain_n, j, t, lc, rc = found
        for q, (k, g, jj, tt) in enumerate(
            zip(leaf.tolist(), (gain_n / n_total).tolist(), j.tolist(), t.tolist(), strict=True)
        ):
            out[k] = (g, jj, tt, lc[q], rc[q])
        return out

    def _grow(
        self,
        X: np.ndarray,
        yi: np.ndarray,
        *,
        max_depth: int | None = None,
        min_samples_leaf: int = 1,
        min_gain: float = 0.0,
    ) -> bool:
        """Split the leaf whose best split has the highest weighted gain on (X, yi)."""
        if X.shape[0] < 2 or X.shape[1] == 0 or not self.classes:
            return False
        leaf_of = self.apply(X)
        leaves = self.leaves()
        if max_depth is not None:
            leaves = leaves[self._depth[leaves] < max_depth]
        best = self._best_splits(X, yi, leaf_of, leaves, min_samples_leaf)
        return self._apply_best(best, min_gain)

    def _apply_best(self, best: dict, min_gain: float) -> bool:
        if not best:
            return False
        leaf = min(best, key=lambda k: (-best[k][0], k))
        w, j, thr, lc, rc = best[leaf]
        if w <= min_gain or w <= 1e-12:
            return False
        self._split(leaf, j, thr, lc, rc)
        return True

    def grow(
        self,
        X: Any,
        y: Any,
        *,
        max_depth: int | None = None,
        min_samples_leaf: int = 1,
        min_gain: float = 0.0,
    ) -> bool:
        """Split the leaf whose best split has the highest information gain on samples (X, y).

        The new leaves count the samples that reach them. Returns False when no split gains.
        """
        X = check_matrix(X, len(self.features))
        self.classes, yi = self._encode(y)
        return self._grow(
            X, yi, max_depth=max_depth, min_samples_leaf=min_samples_leaf, min_gain=min_gain
        )

    def _encode(self, y: Any) -> tuple[list, np.ndarray]:
        classes, yi = encode_labels(y, self.classes)
        while self._counts.shape[1] < len(classes):
            self._counts = np.concatenate([self._counts, np.zeros((self._counts.shape[0], 1))], 1)
        return classes, yi

    def node_gains(self) -> np.ndarray:
        """Weighted information gain of every node's split from its counts (NaN at leaves)."""
        n = self._n
        internal = self._feature[:n] >= 0
        gains = np.full(n, np.nan)
        if not internal.any() or not self.classes:
            return gains
        nodes = np.flatnonzero(internal)
        parent = self._counts[nodes]
        lc = self._counts[self._left[nodes]]
        rc = self._counts[self._right[nodes]]
        root = max(float(self._counts[0].sum()), 1.0)
        gains[nodes] = information_gain(parent, lc, rc) * parent.sum(axis=1) / root
        return gains

    def prune(self) -> bool:
        """Collapse the internal node of least information gain whose children are both leaves.

        Returns False when the tree is a single leaf.
        """
        return self._prune() is not None

    def _prune(self) -> tuple[int, int, int] | None:
        """``prune``, returning (collapsed node, its former left, right child) or None."""
        n = self._n
        live = self._live_mask()
        internal = live & (self._feature[:n] >= 0)
        if not internal.any():
            return None
        nodes = np.flatnonzero(internal)
        twigs = nodes[
            (self._feature[self._left[nodes]] < 0) & (self._feature[self._right[nodes]] < 0)
        ]
        gains = self.node_gains()[twigs]
        node = int(twigs[np.lexsort((-twigs, gains))[0]])  # least gain; ties: newest node
        kids = int(self._left[node]), int(self._right[node])
        self._feature[self._left[node]] = self._feature[self._right[node]] = -2
        self._feature[node] = -1
        self._threshold[node] = 0.0
        self._left[node] = self._right[node] = -1
        self._n_live -= 2
        return node, kids[0], kids[1]

    @classmethod
    def fit(
        cls,
        X: Any,
        y: Any,
        *,
        max_depth: int | None = None,
        max_nodes: int | None = None,
        min_samples_leaf: int = 1,
        min_gain: float = 0.0,
        features: Sequence[str] | None = None,
        classes: Sequence[Any] | None = None,
    ) -> Tree:
        """Grow a whole tree on (X, y): best-first splits by highest gain until none gains.

        ``features`` names the columns of ``X`` ("0", "1", ... by default); ``classes`` fixes the
        label order (sorted unique labels of ``y`` by default).
        """
        X = check_matrix(X)
        if features is None:
            features = [str(j) for j in range(X.shape[1])]
        if len(features) != X.shape[1]:
            raise ValueError(f"{len(features)} feature names for {X.shape[1]} columns")
        y_list = y if isinstance(y, np.ndarray) else list(y)
        if len(y_list) != X.shape[0]:
            raise ValueError(f"{X.shape[0]} rows of features but {len(y_list)} labels")
        labels, yi = encode_labels(y_list, None if classes is None else list(classes))
        tree = cls(features, labels, capacity=15)
        tree._fit_from(X, yi, max_depth, max_nodes, min_samples_leaf, min_gain)
        return tree

    def _fit_from(self, X, yi, max_depth, max_nodes, min_samples_leaf, min_gain) -> None:
        """Reset to a root counting (X, yi) and grow best-first, caching each leaf's best split."""
        n_cls = len(self.classes)
        self._n = self._n_live = 1
        self._feature[0], self._left[0], self._right[0], self._threshold[0] = -1, -1, -1, 0.0
        self._depth[0] = 0
        self._counts[0] = np.bincount(yi, minlength=n_cls)[:n_cls] if yi.size else 0.0
        if X.shape[0] < 2 or X.shape[1] == 0:
            return
        leaf_of = np.zeros(X.shape[0], dtype=np.int64)
        best = self._best_splits(X, yi, leaf_of, np.array([0]), min_samples_leaf)
        while max_nodes is None or self._n_live + 2 <= max_nodes:
            if max_depth is not None:
                best = {k: v for k, v in best.items() if self._depth[k] < max_depth}
            if not best:
                break
            leaf = min(best, key=lambda k: (-best[k][0], k))
            if not self._apply_best({leaf: best[leaf]}, min_gain):
                break
            del best[leaf]
            f, t = self._feature[leaf], self._threshold[leaf]
            rows = np.flatnonzero(leaf_of == leaf)
            go_left = X[rows, f] <= t
            leaf_of[rows] = np.where(go_left, self._left[leaf], self._right[leaf])
            kids = np.array([self._left[leaf], self._right[leaf]])
            best.update(self._best_splits(X, yi, leaf_of, kids, min_samples_leaf))

    # -------------------------------------------------------------- plain data
    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists, numbers, strings, numpy arrays), compacted in breadth-first order."""
        order = self._order()
        new_index = np.full(self._n, -1, dtype=np.int64)
        new_index[order] = np.arange(order.size)
        left = self._left[order]
        right = self._right[order]
        return {
            "features": list(self.features),
            "classes": list(self.classes),
            "feature": self._feature[order].astype(np.int32),
            "threshold": np.where(self._feature[order] >= 0, self._threshold[order], 0.0),
            "left": np.where(left >= 0, new_index[np.maximum(left, 0)], -1).astype(np.int32),
            "right": np.where(right >= 0, new_index[np.maximum(right, 0)], -1).astype(np.int32),
            "counts": self._counts[order].astype(np.float64),
        }

    @classmethod
    def from_dict(cls, d: Any) -> Tree:
        """Rebuild a tree from ``to_dict`` data; ``TreeFormatError`` on anything malformed."""
        if not isinstance(d, dict):
            raise TreeFormatError(f"a tree is a dict, got {type(d).__name__}")
        keys = {"features", "classes", "feature", "threshold", "left", "right", "counts"}
        missing = keys - set(d)
        if missing:
            raise TreeFormatError(f"missing keys: {sorted(missing)}")
        features, classes = d["features"], d["classes"]
        if not isinstance(features, list | tuple) or not all(isinstance(f, str) for f in features):
            raise TreeFormatError("'features' must be a list of str")
        if len(set(features)) != len(features):
            raise TreeFormatError("'features' has duplicates")
        if not isinstance(classes, list | tuple):
            raise TreeFormatError("'classes' must be a list")
        try:
            classes = [check_label(c) for c in classes]
        except ValueError as exc:
            raise TreeFormatError(f"'classes': {exc}") from None
        if len(set(classes)) != len(classes):
            raise TreeFormatError("'classes' has duplicates")
        feature = _int_array(d["feature"], "feature")
        left = _int_array(d["left"], "left")
        right = _int_array(d["right"], "right")
        threshold = _float_array(d["threshold"], "threshold")
        counts = _float_array(d["counts"], "counts")
        n = feature.shape[0]
        if n < 1 or n % 2 == 0:
            raise TreeFormatError(f"a binary tree has an odd number of nodes >= 1, got {n}")
        for name, a in (("threshold", threshold), ("left", left), ("right", right)):
            if a.shape != (n,):
                raise TreeFormatError(f"'{name}' must have shape ({n},), got {a.shape}")
        if counts.shape != (n, len(classes)):
            shape = (n, len(classes))
            raise TreeFormatError(f"'counts' must have shape {shape}, got {counts.shape}")
        if (counts < 0).any():
            raise TreeFormatError("'counts' must be >= 0")
        leaf = feature == -1
        if ((feature < -1) | (feature >= len(features))).any():
            raise TreeFormatError("'feature' index out of range")
        if not np.array_equal(leaf, left == -1) or not np.array_equal(leaf, right == -1):
            raise TreeFormatError("a node is a leaf iff feature, left and right are all -1")
        idx = np.arange(n)
        kids_ok = (left > idx) & (right > idx) & (left < n) & (right < n) & (left != right)
        if not kids_ok[~leaf].all():
            raise TreeFormatError("child indices must be greater than their parent's and < n")
        parents = np.bincount(np.concatenate([left[~leaf], right[~leaf]]), minlength=n)
        if parents[0] != 0 or not (parents[1:] == 1).all():
            raise TreeFormatError("every node but the root must have exactly one parent")
        tree = cls(features, classes, capacity=n)
        tree._feature[:] = feature
        tree._threshold[:] = np.where(leaf, 0.0, threshold)
        tree._left[:] = left
        tree._right[:] = right
        tree._counts[:] = counts
        for i in range(n):  # parents come before children
            if not leaf[i]:
                tree._depth[left[i]] = tree._depth[right[i]] = tree._depth[i] + 1
        tree._n = tree._n_live = n
        return tree

    def copy(self) -> Tree:
        """An independent copy (same node numbering)."""
        other = Tree(self.features, self.classes, capacity=self._feature.shape[0])
        for name in ("_feature", "_threshold", "_left", "_right", "_depth", "_counts"):
            setattr(other, name, getattr(self, name).copy())
        other._n, other._n_live = self._n, self._n_live
        return other

    def _raw_state(self) -> dict[str, Any]:
        """Exact internal state (orphan slots included) for checkpoints."""
        n = self._n
        return {
            "features": list(self.features),
            "classes": list(self.classes),
            "feature": self._feature[:n].copy(),
            "threshold": self._threshold[:n].copy(),
            "left": self._left[:n].copy(),
            "right": self._right[:n].copy(),
            "depth": self._depth[:n].copy(),
            "counts": self._counts[:n].copy(),
            "n_live": int(self._n_live),
        }

    @classmethod
    def _from_raw_state(cls, s: dict[str, Any]) -> Tree:
        n = len(s["feature"])
        tree = cls(s["features"], s["classes"], capacity=n)
        tree._feature[:] = np.asarray(s["feature"], np.int32)
        tree._threshold[:] = np.asarray(s["threshold"], np.float64)
        tree._left[:] = np.asarray(s["left"], np.int32)
        tree._right[:] = np.asarray(s["right"], np.int32)
        tree._depth[:] = np.asarray(s["depth"], np.int32)
        tree._counts[:] = np.asarray(s["counts"], np.float64).reshape(n, len(tree.classes))
        tree._n, tree._n_live = n, int(s["n_live"])
        return tree

    def __repr__(self) -> str:
        return (
            f"Tree(features={len(self.features)}, classes={self.classes!r}, "
            f"nodes={self.n_nodes}, depth={self.depth})"
        )


def _int_array(value: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(value)
    except Exception as exc:
        raise TreeFormatError(f"'{name}': {exc}") from None
    if a.ndim != 1 or a.dtype.kind not in "iuf":
        raise TreeFormatError(f"'{name}' must be a 1-D integer array")
    if a.dtype.kind == "f" and not (np.isfinite(a).all() and (a == np.round(a)).all()):
        raise TreeFormatError(f"'{name}' must hold integers")
    if a.size and (np.abs(a.astype(np.float64)) > 2**31 - 1).any():
        raise TreeFormatError(f"'{name}' out of int32 range")
    return a.astype(np.int64)


def _float_array(value: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(value)
    except Exception as exc:
        raise TreeFormatError(f"'{name}': {exc}") from None
    if a.dtype.kind not in "iuf" or a.ndim not in (1, 2):
        raise TreeFormatError(f"'{name}' must be a numeric array")
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise TreeFormatError(f"'{name}' must be finite")
    return a
