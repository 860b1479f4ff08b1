"""A classification tree stored as parallel numpy arrays, with a declared API to change it.

Node ``i`` of a tree is described by ``feature[i]`` (index into ``features`` of the split feature,
``-1`` at a leaf), ``threshold[i]`` (go left when ``x[feature] <= threshold``), ``left[i]`` and
``right[i]`` (child indices, ``-1`` at a leaf) and ``counts[i]`` (class counts of the samples that
reached the node, in the column order of ``classes``). This is the layout of scikit-learn's
``_tree.pyx`` and the wire form of ``to_dict``.

What grows and prunes a tree is :class:`swarm.agent.builder.TreeBuilder` (entropy
dichotomization); ``Tree.fit``, ``grow`` and ``prune`` are shortcuts to it. A tree changes only
through :meth:`Tree.split`, :meth:`Tree.collapse`, :meth:`Tree.reset`, :meth:`Tree.compact`,
:meth:`Tree.add_class`, :meth:`Tree.add_feature`, :meth:`Tree.become` and its writable
``counts``.

A missing value (NaN, only produced internally for a feature absent from a sample) goes right.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from swarm.agent.builder import TreeBuilder
from swarm.agent.inputs import check_label, check_matrix, encode_labels
from swarm.agent.kernels import depths, leaves

__all__ = ["Tree", "TreeFormatError"]


class TreeFormatError(ValueError):
    """Plain data that does not describe a consistent tree (raised by ``Tree.from_dict``)."""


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


    @property
    def node_depth(self) -> np.ndarray:
        """Depth of every node slot (root 0)."""
        return self._depth[: self._n]

    @property
    def size(self) -> int:
        """Node slots in use: the live nodes and, until the next :meth:`compact`, the slots that
        :meth:`collapse` orphaned (node indices are below it)."""
        return self._n

    @property
    def capacity(self) -> int:
        """Node slots allocated (``size`` at most; more are added by doubling, as needed)."""
        return self._feature.shape[0]

    @property
    def renumberings(self) -> int:
        """How many times :meth:`compact` renumbered the nodes: node indices held elsewhere from
        before the last one are stale."""
        return self._compactions

    def _live_mask(self) -> np.ndarray:
        # slots orphaned by collapse are marked feature == -2 until the next compaction
        return self._feature[: self._n] != -2

    def leaves(self) -> np.ndarray:
        """Indices of the live leaves."""
        return np.flatnonzero(self._live_mask() & (self._feature[: self._n] < 0))

    def internal_nodes(self) -> np.ndarray:
        """Indices of the live internal nodes."""
        return np.flatnonzero(self._feature[: self._n] >= 0)  # orphans are -2

    # -------------------------------------------------------------- structure
    def _reserve(self, extra: int) -> None:
        need = self._n + extra
        cap = self._feature.shape[0]
        if need <= cap:
            return
        if self._n - self._n_live > self._n_live:
            self.compact()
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

    def compact(self) -> np.ndarray:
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

    def split(self, node: int, feature: int, threshold: float, lc: np.ndarray, rc: np.ndarray):
        """Make leaf ``node`` internal, splitting on column ``feature`` at ``threshold``, with two
        new leaves counting ``lc`` and ``rc`` (it may renumber first: see ``renumberings``)."""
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


    def become(self, other: Tree) -> None:
        """Take ``other``'s nodes, slot for slot (a builder that grew a copy hands it back)."""
        for name in ("_feature", "_threshold", "_left", "_right", "_depth", "_counts"):
            setattr(self, name, getattr(other, name))
        self.classes = list(other.classes)
        self._n, self._n_live, self._compactions = other._n, other._n_live, other._compactions

    def collapse(self, node: int) -> tuple[int, int]:
        """Make internal ``node`` a leaf; its two children (leaves) become orphan slots until the
        next :meth:`compact`. Returns the former children."""
        kids = int(self._left[node]), int(self._right[node])
        self._feature[self._left[node]] = self._feature[self._right[node]] = -2
        self._feature[node] = -1
        self._threshold[node] = 0.0
        self._left[node] = self._right[node] = -1
        self._n_live -= 2
        return kids

    def reset(self, root_counts: Any) -> None:
        """Back to a single leaf counting ``root_counts``."""
        self._n = self._n_live = 1
        self._feature[0], self._left[0], self._right[0], self._threshold[0] = -1, -1, -1, 0.0
        self._depth[0] = 0
        self._counts[0] = root_counts

    # ------------------------------------------------------------- prediction
    def apply(self, X: np.ndarray) -> np.ndarray:
        """Index of the leaf each row of ``X`` (already checked, float64) reaches."""
        return leaves(self._feature, self._threshold, self._left, self._right,
                      np.ascontiguousarray(X, dtype=np.float64))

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

    def reads(self, X: Any, yi: Any) -> int:
        """How many rows of ``X`` reach a leaf whose most frequent class is theirs (``yi``:
        indices into :attr:`classes`): how far the tree's counts agree with these samples."""
        X = check_matrix(X, len(self.features))
        c = self._counts[self.apply(X)]
        known = c.sum(axis=1) > 0
        return int((known & (c.argmax(axis=1) == np.asarray(yi, dtype=np.int64))).sum())

    def disowned(self, held: float) -> list[Any]:
        """The classes that the root counts and the leaves disown: they hold less than ``held``
        times the share of its root count that the best-held class keeps (a class of one sample
        is never disowned: a split may leave it out).

        A sample is counted in every node on its path and a split counts again only the samples
        the reservoir still holds, so the leaves of an honest tree hold its classes alike (worst
        class against best: at least 0.92 in 549 trees offered by robots on corridor and
        islands, but for a class of one sample that a split left out; 0.48 and 0.31 after 3,000 and
        10,000 samples of a two-class stream). A tree whose leaves were made to say another
        class where its samples are few (the rogue's minority lies) still counts that class at
        its root: 0 in 33 of 47 such trees, at most 0.31 (5 samples of 16)."""
        root = self._counts[0]
        counted = root > 0
        if not counted.any():
            return []
        held_n = self._counts[self.leaves()].sum(axis=0)
        best = (held_n[counted] / root[counted]).max()
        return [c for j, c in enumerate(self.classes)
                if root[j] > 1 and held_n[j] < held * best * root[j]]

    def contradicted(self, X: Any, yi: Any) -> int:
        """How many rows of ``X`` reach a leaf whose most frequent class (by its counts) fewer of
        the rows there carry than another class (``yi``: indices into :attr:`classes`): where
        the tree's counts say other than these samples do. A tree that counts its own samples
        and a few it no longer holds has almost none; one whose leaves lie where few of its
        samples are has all of those."""
        X = check_matrix(X, len(self.features))
        yi = np.asarray(yi, dtype=np.int64)
        n_cls = len(self.classes)
        leaf = self.apply(X)
        held = np.bincount(leaf * n_cls + yi, minlength=self._n * n_cls).reshape(self._n, n_cls)
        c = self._counts[: self._n]
        said = c.argmax(axis=1)
        lying = (c.sum(axis=1) > 0) & (held[np.arange(self._n), said] < held.max(axis=1))
        return int(held[lying].sum())

    # --------------------------------------------------------------- counting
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

    # ---------------------------------------------------------------- growing (TreeBuilder)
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
        return TreeBuilder(max_depth, min_samples_leaf, min_gain).grow(self, X, yi)

    def _encode(self, y: Any) -> tuple[list, np.ndarray]:
        classes, yi = encode_labels(y, self.classes)
        while self._counts.shape[1] < len(classes):
            self._counts = np.concatenate([self._counts, np.zeros((self._counts.shape[0], 1))], 1)
        return classes, yi

    def prune(self) -> bool:
        """Collapse the internal node of least information gain whose children are both leaves.

        Returns False when the tree is a single leaf.
        """
        return TreeBuilder().prune(self) is not None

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
        TreeBuilder(max_depth, min_samples_leaf, min_gain).fit(tree, X, yi, max_nodes)
        return tree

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
        features, classes = _names(d)
        feature = _int_array(d["feature"], "feature")
        left = _int_array(d["left"], "left")
        right = _int_array(d["right"], "right")
        threshold = _float_array(d["threshold"], "threshold")
        counts = _float_array(d["counts"], "counts")
        n = feature.shape[0]
        _check_nodes(n, len(features), len(classes), feature, threshold, left, right, counts)
        leaf = feature == -1
        tree = cls(features, classes, capacity=n)
        tree._feature[:] = feature
        tree._threshold[:] = np.where(leaf, 0.0, threshold)
        tree._left[:] = left
        tree._right[:] = right
        tree._counts[:] = counts
        depths(tree._feature, tree._left, tree._right, tree._depth)  # parents before children
        tree._n = tree._n_live = n
        return tree

    def copy(self) -> Tree:
        """An independent copy (same node numbering)."""
        other = Tree(self.features, self.classes, capacity=self._feature.shape[0])
        for name in ("_feature", "_threshold", "_left", "_right", "_depth", "_counts"):
            setattr(other, name, getattr(self, name).copy())
        other._n, other._n_live = self._n, self._n_live
        return other

    def state(self) -> dict[str, Any]:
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
    def from_state(cls, s: dict[str, Any], capacity: int = 0, renumberings: int = 0) -> Tree:
        """The tree :meth:`state` describes, slot for slot (in ``capacity`` slots, if more)."""
        n = len(s["feature"])
        tree = cls(s["features"], s["classes"], capacity=max(n, capacity))
        tree._feature[:n] = np.asarray(s["feature"], np.int32)
        tree._threshold[:n] = np.asarray(s["threshold"], np.float64)
        tree._left[:n] = np.asarray(s["left"], np.int32)
        tree._right[:n] = np.asarray(s["right"], np.int32)
        tree._depth[:n] = np.asarray(s["depth"], np.int32)
        tree._counts[:n] = np.asarray(s["counts"], np.float64).reshape(n, len(tree.classes))
        tree._n, tree._n_live, tree._compactions = n, int(s["n_live"]), renumberings
        return tree

    def __repr__(self) -> str:
        return (
            f"Tree(features={len(self.features)}, classes={self.classes!r}, "
            f"nodes={self.n_nodes}, depth={self.depth})"
        )


def _names(d: Any) -> tuple[list[str], list[Any]]:
    """The feature names and classes of tree data, checked."""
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
    return list(features), classes


def _check_nodes(n, n_features, n_classes, feature, threshold, left, right, counts) -> None:
    """The node arrays of tree data make one binary tree, parents before children."""
    if n < 1 or n % 2 == 0:
        raise TreeFormatError(f"a binary tree has an odd number of nodes >= 1, got {n}")
    for name, a in (("threshold", threshold), ("left", left), ("right", right)):
        if a.shape != (n,):
            raise TreeFormatError(f"'{name}' must have shape ({n},), got {a.shape}")
    if counts.shape != (n, n_classes):
        raise TreeFormatError(f"'counts' must have shape {(n, n_classes)}, got {counts.shape}")
    if (counts < 0).any():
        raise TreeFormatError("'counts' must be >= 0")
    leaf = feature == -1
    if ((feature < -1) | (feature >= n_features)).any():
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
