"""The evolutionary forest of Manko et al. (2016): an online classifier for any numeric stream.

All six steps of the paper's algorithm, per learned sample (or batch of samples):

1. a population of ``n_trees`` trees T_i = (S_i, X_i, Y_i, N_i, F_i): a bounded reservoir of
   samples, a random subset of feature names, a class set, a ``Tree`` and a fitness;
2. each sample goes to the reservoirs of ``k`` randomly chosen trees and is counted in every node
   on its path through them;
3. for every other tree the sample is out-of-bag: F <- a*F' + (1-a)*F, F' = 1 if it classified the
   sample correctly else 0, a = ``fitness_rate``;
4. every ``recombination_period`` samples the ``n_parents`` fittest trees make a child from the
   union of their samples, features and classes with the mean of their fitness; the weakest tree
   leaves (population size is kept);
5. directed mutation: every ``mutation_period`` samples a tree received, its node budget is
   ``max_nodes * F``; under budget it grows by its best leaf split, over budget it prunes its nodes
   of least gain until within budget;
6. prediction is the fitness-weighted soft vote of the ``n_voters`` fittest trees, class by
   class among the trees that have seen the class (a tree that never saw a class, like one
   adopted from a robot that never met that ground, or a local one before a peer's arrived, is
   ignorant of it, not evidence against it; then the votes are normalised over classes).

Exchange (:meth:`adopt`): a tree from elsewhere is judged on the recent samples only, never on
what it claims: one that knows a single class is refused, the samples it brings must agree with
this learner's, and it enters at the fitness rule's score on the classes it knows; it brings its
own samples and takes each recent sample with chance ``k / n_trees``, as it would have as a
member, so that it also knows this learner's ground.

Features are named. ``learn_one(x: dict, y)`` takes names from the dict keys; a missing feature is
NaN internally and goes right at every split on it; a new name is added to the forest and to each
tree's feature subset with probability ``feature_fraction``. Batch methods take arrays whose
column ``j`` is the feature ``feature_names[j]`` (``str(j)`` when ``feature_names`` is None), so a
tree learned by one forest works in any other forest fed the same columns. ``classes_`` lists the
labels in order of first appearance: the columns of ``predict_proba_many``.

Reservoirs are "biased": once full, a new sample replaces a random one, so a reservoir holds the
tree's recent samples (exponentially fading) and the forest follows drift. Memory is
O(n_trees * reservoir_size * n_features + n_trees * max_nodes * n_classes), whatever the length of
the stream.

Speed without changing what is learned: the forest keeps the leaf every reservoir sample reaches
and each leaf's best split; a grow re-searches only the leaves whose samples changed since (a
sample arrived or was evicted, the leaf is new, the tree gained a feature or class) and finds the
split a full search would. The trees due to grow at one step are searched in one vectorized pass.
A few rows (``learn_one``, the agent's small batches, ``predict_one``) walk the trees in Python
over list mirrors of the packed arrays, which costs less than numpy's per-call overhead; many rows
(the agent's belief over every cell) walk each tree node by node with boolean masks of the rows.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.agent.tree import Tree, check_label, check_matrix, encode_labels, split_search

__all__ = ["EvolutionaryForest", "Member"]

_CHUNK = 64  # rows of a batch learned together (OOB scores use the trees as of its start)
_PY_WALK = 64  # (rows x trees) at most for which a Python walk beats the vectorized one
_FEW_PAIRS = 16  # (row, tree) pairs at most that are stored by a Python loop
_MASK_ROWS = 1024  # rows from which a walk node by node with row masks beats the level walk
_MASK_CHUNK = 1 << 15  # rows walked together by masks (bounds their memory)


@dataclass
class Member:
    """A tree of the population with its fitness and provenance."""

    tree: Tree
    fitness: float
    origin: str  # "self" or the id of the agent it came from
    age: int  # samples the forest has seen since the tree was born or adopted
    samples: tuple[np.ndarray, np.ndarray] | None = None
    """Its reservoir S_i: looks (n, len(tree.features)) in the tree's feature order and labels as
    indices into ``tree.classes`` (complete rows of the classes the tree knows only)."""


class _Pack:
    """All trees' nodes in fixed segments of flat arrays, for a vectorized walk of every tree."""

    def __init__(self, n_trees: int, seg: int, n_classes: int):
        size = n_trees * seg
        self.seg = seg
        self.off = np.arange(n_trees, dtype=np.int64) * seg
        self.f = np.zeros(size, dtype=np.int64)
        self.t = np.full(size, np.inf)
        self.l = np.arange(size, dtype=np.int64)
        self.r = np.arange(size, dtype=np.int64)
        self.leaf = np.ones(size, dtype=bool)
        self.counts = np.zeros((size, n_classes))
        self.depth = np.zeros(n_trees, dtype=np.int64)
        # the same nodes as Python lists (feature -1 at a leaf) for a walk of a few rows
        self.pf = [-1] * size
        self.pt = [0.0] * size
        self.pl = list(range(size))
        self.pr = list(range(size))


class EvolutionaryForest:
    """An evolutionary forest classifier (Manko et al., 2016) with a river-style interface.

    Parameters
    ----------
    seed
        Seed of the forest's one ``numpy.random.Generator``.
    n_trees
        Population size.
    k
        Number of trees whose reservoirs receive each sample (the rest score it out-of-bag).
    reservoir_size
        Samples kept per tree (S_i).
    feature_fraction
        Share of the features each tree may use (X_i), at least one.
    fitness_rate
        ``a`` of F <- a*F' + (1-a)*F.
    fitness_init
        Fitness of the initial trees.
    recombination_period
        Samples between recombinations.
    n_parents
        N: number of fittest trees that make a child.
    mutation_period
        Samples a tree receives between two of its mutations.
    max_nodes
        Node budget of a tree of fitness 1 (budget is ``max_nodes * F``).
    max_depth
        Deepest leaf a split may make.
    min_samples_leaf
        Fewest reservoir samples on each side of a new split.
    n_voters
        Fittest trees that vote (None: half the population).
    class_quorum
        Share of the vote's weight that must know a class for its votes to count in full; a class
        known by fewer voters (one robot's adopted trees, say) counts in proportion, so that a
        lone tree's guess does not outvote what the whole forest knows (0: count it in full).
    buffer_size
        Recent samples kept to score adopted trees (and to give them, see :meth:`adopt`).
    feature_names
        Names of the columns of batch arrays (None: "0", "1", ...).

    >>> forest = EvolutionaryForest(seed=1)
    >>> forest.predict_one({"x": 1.0}) is None
    True
    >>> for i in range(400):
    ...     v = (i * 37 % 100) / 100
    ...     _ = forest.learn_one({"x": v, "noise": (i * 11 % 7) / 7}, "hi" if v > 0.5 else "lo")
    >>> forest.predict_one({"x": 0.9}), forest.predict_one({"x": 0.1})
    ('hi', 'lo')
    """

    def __init__(
        self,
        seed: int = 0,
        *,
        n_trees: int = 20,
        k: int = 8,
        reservoir_size: int = 256,
        feature_fraction: float = 0.7,
        fitness_rate: float = 0.02,
        fitness_init: float = 0.5,
        recombination_period: int = 200,
        n_parents: int = 2,
        mutation_period: int = 8,
        max_nodes: int = 127,
        max_depth: int = 16,
        min_samples_leaf: int = 2,
        n_voters: int | None = None,
        class_quorum: float = 0.0,
        buffer_size: int = 256,
        feature_names: Sequence[str] | None = None,
    ):
        if n_trees < 2 or not 1 <= k < n_trees:
            raise ValueError("need n_trees >= 2 and 1 <= k < n_trees")
        if not 0.0 < fitness_rate <= 1.0 or not 0.0 < feature_fraction <= 1.0:
            raise ValueError("fitness_rate and feature_fraction must be in (0, 1]")
        if not 0.0 <= class_quorum <= 1.0:
            raise ValueError("class_quorum must be in [0, 1]")
        if reservoir_size < 2 or max_nodes < 1 or n_parents < 1 or n_parents >= n_trees:
            raise ValueError("need reservoir_size >= 2, max_nodes >= 1, 1 <= n_parents < n_trees")
        self.seed = seed
        self.n_trees = n_trees
        self.k = k
        self.reservoir_size = reservoir_size
        self.feature_fraction = feature_fraction
        self.fitness_rate = fitness_rate
        self.fitness_init = fitness_init
        self.recombination_period = recombination_period
        self.n_parents = n_parents
        self.mutation_period = mutation_period
        self.max_nodes = max_nodes
        self.max_depth = max_depth
        self.min_samples_leaf = min_samples_leaf
        self.n_voters = n_voters
        self.class_quorum = class_quorum
        self.buffer_size = buffer_size
        self.feature_names = None if feature_names is None else [str(f) for f in feature_names]

        self._rng = np.random.default_rng(seed)
        self._features: list[str] = []
        self._fidx: dict[str, int] = {}
        self._classes: list[Any] = []
        self._cidx: dict[Any, int] = {}
        P, R = n_trees, reservoir_size
        self._trees = [Tree([], []) for _ in range(P)]
        self._fitness = np.full(P, float(fitness_init))
        self._origin = ["self"] * P
        self._age = np.zeros(P, dtype=np.int64)
        self._since_mut = np.zeros(P, dtype=np.int64)
        self._res_X = np.zeros((P, R, 0))
        self._res_y = np.zeros((P, R), dtype=np.int64)
        self._res_n = np.zeros(P, dtype=np.int64)
        self._buf_X = np.zeros((buffer_size, 0))
        self._buf_y = np.zeros(buffer_size, dtype=np.int64)
        self._buf_n = 0
        self._buf_pos = 0
        self._n_seen = 0
        self._tcols: list[np.ndarray] = [np.zeros(0, np.int64) for _ in range(P)]
        self._tcls: list[np.ndarray] = [np.zeros(0, np.int64) for _ in range(P)]
        self._lcls = np.zeros((P, 0), dtype=np.int64)  # class c's column in tree i (-1: none)
        self._pack = _Pack(P, max(max_nodes, 1) + 2, 0)
        # split-search cache: the tree-local leaf of every reservoir sample, each leaf's best
        # split (gain * samples) and the leaves whose samples changed since it was computed
        self._res_leaf = np.zeros((P, R), dtype=np.int64)
        self._best: list[dict[int, tuple]] = [{} for _ in range(P)]
        self._dirty: list[set[int]] = [{0} for _ in range(P)]
        self._cache_ver = [-1] * P

    # ------------------------------------------------------------ parameters
    def get_params(self) -> dict[str, Any]:
        """The constructor's keywords and their values."""
        names = inspect.signature(type(self).__init__).parameters
        return {n: getattr(self, n) for n in names if n != "self"}

    @property
    def classes_(self) -> list[Any]:
        """Labels seen so far, in order of first appearance (columns of ``predict_proba_many``)."""
        return list(self._classes)

    @property
    def features_(self) -> list[str]:
        """Feature names seen so far, in order of first appearance."""
        return list(self._features)

    @property
    def n_seen(self) -> int:
        return self._n_seen

    # ------------------------------------------------------- names and labels
    def _add_features(self, names: Sequence[str]) -> None:
        new = [n for n in names if n not in self._fidx]
        if not new:
            return
        for name in new:
            self._fidx[name] = len(self._features)
            self._features.append(name)
            take = self._rng.random(self.n_trees) < self.feature_fraction
            for i, tree in enumerate(self._trees):
                if take[i] or not tree.features:
                    tree.add_feature(name)
                    self._tcols[i] = np.append(self._tcols[i], self._fidx[name])
                    self._invalidate(i)
        pad = len(new)
        self._res_X = np.concatenate(
            [self._res_X, np.full(self._res_X.shape[:2] + (pad,), np.nan)], axis=2
        )
        self._buf_X = np.concatenate([self._buf_X, np.full((self.buffer_size, pad), np.nan)], 1)

    def _add_classes(self, labels: Sequence[Any]) -> None:
        new = [c for c in labels if c not in self._cidx]
        for c in new:
            self._cidx[c] = len(self._classes)
            self._classes.append(c)
        if new:
            pk = self._pack
            pk.counts = np.concatenate([pk.counts, np.zeros((pk.counts.shape[0], len(new)))], 1)
            pad = np.full((self.n_trees, len(new)), -1, dtype=np.int64)
            self._lcls = np.concatenate([self._lcls, pad], 1)

    def _encode_y(self, y: Any, n: int) -> np.ndarray:
        if isinstance(y, np.ndarray) and y.ndim != 1:
            raise ValueError(f"labels must be 1-D, got shape {y.shape}")
        y_in = y if isinstance(y, np.ndarray) else list(y)
        if len(y_in) != n:
            raise ValueError(f"{n} rows of features but {len(y_in)} labels")
        classes, yi = encode_labels(y_in, self._classes)
        self._add_classes(classes[len(self._classes) :])
        return yi

    def _columns(self, X: Any) -> tuple[np.ndarray, list[str]]:
        """A batch as a float array over the forest's feature order (NaN for absent columns)."""
        X = check_matrix(X)
        names = self.feature_names
        if names is None:
            names = [str(j) for j in range(X.shape[1])]
        elif X.shape[1] != len(names):
            raise ValueError(f"expected {len(names)} columns (feature_names), got {X.shape[1]}")
        return X, names

    def _to_global(self, X: np.ndarray, names: list[str], learn: bool) -> np.ndarray:
        if learn:
            self._add_features(names)
        G = len(self._features)
        cols = [self._fidx.get(n, -1) for n in names]
        if cols == list(range(G)):
            return X
        Xg = np.full((X.shape[0], G), np.nan)
        for j, c in enumerate(cols):
            if c >= 0:
                Xg[:, c] = X[:, j]
        return Xg

    def _dict_row(self, x: dict, learn: bool) -> np.ndarray:
        if not isinstance(x, dict):
            raise ValueError(f"x must be a dict of feature name -> number, got {type(x).__name__}")
        names = [str(k) for k in x]
        try:
            values = [float(v) for v in x.values()]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"feature values must be numbers: {exc}") from None
        if not all(map(math.isfinite, values)):
            raise ValueError("features must be finite (found NaN or infinity)")
        if learn:
            self._add_features(names)
        row = [math.nan] * len(self._features)
        fidx = self._fidx
        for name, v in zip(names, values, strict=True):
            c = fidx.get(name)
            if c is not None:
                row[c] = v
        return np.array([row], dtype=np.float64).reshape(1, len(row))

    # ------------------------------------------------------------- the pack
    def _refresh(self, i: int) -> None:
        """Copy tree i into its segment of the pack."""
        tree, pk = self._trees[i], self._pack
        if tree._n > pk.seg:
            tree._compact()
        if tree._n > pk.seg:
            self._rebuild_pack(max(tree._n, pk.seg * 2))
            return
        o, n, s = int(pk.off[i]), tree._n, pk.seg
        local = np.arange(s, dtype=np.int64)
        feat = tree._feature[:n]
        internal = feat >= 0
        f = np.zeros(s, dtype=np.int64)
        t = np.full(s, np.inf)
        lft = local.copy()
        rgt = local.copy()
        if internal.any():
            f[:n][internal] = self._tcols[i][feat[internal]]
            t[:n][internal] = tree._threshold[:n][internal]
            lft[:n][internal] = tree._left[:n][internal]
            rgt[:n][internal] = tree._right[:n][internal]
        pk.f[o : o + s] = f
        pk.t[o : o + s] = t
        pk.l[o : o + s] = lft + o
        pk.r[o : o + s] = rgt + o
        pk.leaf[o : o + s] = True
        pk.leaf[o : o + n][internal] = False
        pk.counts[o : o + s] = 0.0
        if len(tree.classes):
            pk.counts[o : o + n, self._tcls[i]] = tree._counts[:n]
        pk.depth[i] = int(tree._depth[:n].max())
        pk.pf[o : o + s] = np.where(pk.leaf[o : o + s], -1, f).tolist()
        pk.pt[o : o + s] = t.tolist()
        pk.pl[o : o + s] = (lft + o).tolist()
        pk.pr[o : o + s] = (rgt + o).tolist()

    def _rebuild_pack(self, seg: int | None = None) -> None:
        seg = max(seg or 0, max(t._n for t in self._trees), self.max_nodes + 2)
        self._pack = _Pack(self.n_trees, seg, len(self._classes))
        for i in range(self.n_trees):
            self._refresh(i)

    def _walk(self, Xg: np.ndarray, trees: np.ndarray, record: bool = False):
        """Packed node each row reaches in each of ``trees`` (and the path when ``record``)."""
        pk = self._pack
        node = np.repeat(pk.off[trees][None, :], Xg.shape[0], axis=0)
        rows = np.arange(Xg.shape[0])[:, None]
        path = [node] if record else None
        if Xg.shape[1] == 0:
            return node, path
        if not record:
            if Xg.shape[0] >= _MASK_ROWS:
                blocks = range(0, Xg.shape[0], _MASK_CHUNK)
                walks = [self._walk_masks(Xg[b : b + _MASK_CHUNK], trees) for b in blocks]
                return np.vstack(walks), None
            return self._walk_active(Xg, node), None
        for _ in range(int(pk.depth[trees].max())):
            if pk.leaf[node].all():
                break
            go_left = Xg[rows, pk.f[node]] <= pk.t[node]
            node = np.where(go_left, pk.l[node], pk.r[node])
            if record:
                path.append(node)
        return node, path

    def _walk_active(self, Xg: np.ndarray, start: np.ndarray) -> np.ndarray:
        """:meth:`_walk` without the path, moving on only the (row, tree) pairs not yet at a leaf:
        most reach theirs well before the deepest one does."""
        pk = self._pack
        node = start.ravel().copy()
        n_features = Xg.shape[1]
        base = np.repeat(np.arange(Xg.shape[0]) * n_features, start.shape[1])
        flat = Xg.ravel()
        active = np.flatnonzero(~pk.leaf[node])
        while active.size:
            at = node[active]
            nxt = np.where(flat[base[active] + pk.f[at]] <= pk.t[at], pk.l[at], pk.r[at])
            node[active] = nxt
            active = active[~pk.leaf[nxt]]
        return node.reshape(start.shape)

    def _walk_masks(self, Xg: np.ndarray, trees: np.ndarray) -> np.ndarray:
        """:meth:`_walk` without the path for many rows: each tree node by node, a boolean mask
        of the rows at each node (a few cheap calls per node instead of gathers per row)."""
        pk = self._pack
        pf, pt, pl, pr = pk.pf, pk.pt, pk.pl, pk.pr
        cols = np.ascontiguousarray(Xg.T)
        node = np.empty((trees.size, Xg.shape[0]), dtype=np.int64)
        for q, i in enumerate(trees.tolist()):
            o = int(pk.off[i])
            leaves, masks = [], []
            stack = [(o, None)]  # (node, mask of its rows; None: all rows)
            while stack:
                at, rows = stack.pop()
                f = pf[at]
                if f < 0:
                    leaves.append(at - o)
                    masks.append(rows)
                    continue
                left = cols[f] <= pt[at]
                if rows is None:
                    stack += [(pl[at], left), (pr[at], ~left)]
                else:
                    left &= rows
                    stack += [(pl[at], left), (pr[at], rows ^ left)]
            if len(leaves) == 1:
                node[q] = o
            else:  # each row is in one leaf's mask: leaf ids (< 2**24, exact) times the masks
                local = np.array(leaves, np.float32) @ np.array(masks, np.float32)
                node[q] = o + local.astype(np.int64)
        return node.T

    # ------------------------------------------------------------- learning
    def learn_one(self, x: dict, y: Any) -> EvolutionaryForest:
        """Learn one sample: ``x`` maps feature names to numbers."""
        y = check_label(y)
        row = self._dict_row(x, learn=True)
        self._add_classes([y])
        self._learn(row, np.array([self._cidx[y]], dtype=np.int64))
        return self

    def learn_many(self, X: Any, y: Any) -> EvolutionaryForest:
        """Learn a batch: ``X`` (n, n_features) array, ``y`` n labels (see the module docstring)."""
        X, names = self._columns(X)
        yi = self._encode_y(y, X.shape[0])
        Xg = self._to_global(X, names, learn=True)
        for start in range(0, X.shape[0], _CHUNK):  # long batches learn as a few shorter ones
            self._learn(Xg[start : start + _CHUNK], yi[start : start + _CHUNK])
        return self

    def _walk_py(self, Xg: np.ndarray, trees: Sequence[int], inbag: np.ndarray | None = None):
        """The Python walk of a few rows: packed leaf (n, len(trees)) and, for the (row, tree)
        pairs ``inbag`` marks (over all trees), the tree-local nodes on the path."""
        pk = self._pack
        pf, pt, pl, pr = pk.pf, pk.pt, pk.pl, pk.pr
        offs = [int(pk.off[i]) for i in trees]
        flags = inbag.tolist() if inbag is not None else None
        leaves = []
        paths: list[tuple[int, int, list[int]]] = []
        for r, x in enumerate(Xg.tolist()):
            row = []
            for i, o in zip(trees, offs, strict=True):
                node = o
                f = pf[node]
                if flags is not None and flags[r][i]:
                    path = [0]
                    while f >= 0:
                        node = pl[node] if x[f] <= pt[node] else pr[node]
                        f = pf[node]
                        path.append(node - o)
                    paths.append((i, r, path))
                else:
                    while f >= 0:
                        node = pl[node] if x[f] <= pt[node] else pr[node]
                        f = pf[node]
                row.append(node)
            leaves.append(row)
        return np.array(leaves, dtype=np.int64).reshape(len(leaves), len(offs)), paths

    def _learn(self, Xg: np.ndarray, yi: np.ndarray) -> None:
        n, P, a = Xg.shape[0], self.n_trees, self.fitness_rate
        # 2. each sample goes to k random trees
        inbag = np.zeros((n, P), dtype=bool)
        picks = np.argpartition(self._rng.random((n, P)), self.k - 1, axis=1)[:, : self.k]
        inbag[np.arange(n)[:, None], picks] = True
        small = n * P <= _PY_WALK
        if small:
            node, paths = self._walk_py(Xg, range(P), inbag)
        else:
            node, path = self._walk(Xg, np.arange(P), record=True)
        # 3. out-of-bag fitness, F <- a F' + (1 - a) F for each OOB sample in order
        leaf_counts = self._pack.counts[node]  # (n, P, C)
        pred = np.where(leaf_counts.sum(axis=2) > 0, leaf_counts.argmax(axis=2), -1)
        correct = pred == yi[:, None]
        oob = ~inbag
        if n == 1:  # the same arithmetic as below, with fewer calls
            self._fitness = np.where(
                oob[0], (1.0 - a) * self._fitness + a * correct[0], self._fitness
            )
        else:
            after = np.cumsum(oob[::-1], axis=0)[::-1] - oob
            decay = (1.0 - a) ** oob.sum(axis=0)
            gain = (oob & correct) * (a * (1.0 - a) ** after)
            self._fitness = decay * self._fitness + gain.sum(axis=0)
        # 2. reservoirs and path counts of the in-bag trees
        missing = inbag & (self._lcls[:, yi].T < 0)  # (n, P): a class new to an in-bag tree
        if missing.any():
            for i in np.flatnonzero(missing.any(axis=0)):
                self._give_classes(int(i), set(yi[missing[:, i]].tolist()))
        trees, rows = np.nonzero(inbag.T)  # (tree, row) pairs grouped by tree
        self._store(rows, trees, Xg, yi, node[rows, trees] - self._pack.off[trees])
        if small:
            self._count_paths(paths, yi)
        else:
            self._count(path, inbag, yi)
        self._age += n
        self._since_mut += inbag.sum(axis=0)
        self._remember(Xg, yi)
        before = self._n_seen
        self._n_seen += n
        # 5. directed mutation, in rounds: each round searches the changed leaves of every tree
        # still growing at once (trees mutate independently, so the order does not matter)
        due = np.flatnonzero(self._since_mut >= self.mutation_period).tolist()
        steps = {i: int(self._since_mut[i] // self.mutation_period) for i in due}
        self._since_mut[due] %= self.mutation_period
        changed = set()
        while due:
            if len(due) > 1:
                self._prefetch(due)
            again = []
            for i in due:
                if self._mutate(i):
                    changed.add(i)
                    steps[i] -= 1
                    if steps[i]:
                        again.append(i)
            due = again
        for i in sorted(changed):
            self._refresh(i)
        # 4. recombination
        period = self.recombination_period
        for _ in range(self._n_seen // period - before // period):
            self._recombine()

    def _store(self, rows, trees, Xg: np.ndarray, yi: np.ndarray, leaves: np.ndarray) -> None:
        """Put the (row, tree) samples into the reservoirs; ``leaves``: tree-local leaf reached."""
        R = self.reservoir_size
        if not rows.size:
            return
        if rows.size <= _FEW_PAIRS:
            self._store_few(rows, trees, Xg, yi, leaves)
            return
        starts = np.r_[0, np.flatnonzero(trees[1:] != trees[:-1]) + 1]
        rank = np.arange(trees.size) - np.repeat(starts, np.diff(np.r_[starts, trees.size]))
        slot = self._res_n[trees] + rank
        full = slot >= R
        n_full = int(full.sum())
        if n_full:
            slot[full] = self._rng.integers(0, R, size=n_full)
            # the evicted samples leave their leaves (an index may be stale: filtered on use)
            evicted = self._res_leaf[trees[full], slot[full]]
            for t, leaf in zip(trees[full].tolist(), evicted.tolist(), strict=True):
                self._dirty[t].add(leaf)
        for t, leaf in zip(trees.tolist(), leaves.tolist(), strict=True):
            self._dirty[t].add(leaf)
        self._res_X[trees, slot] = Xg[rows]
        self._res_y[trees, slot] = yi[rows]
        self._res_leaf[trees, slot] = leaves
        self._res_n = np.minimum(self._res_n + np.bincount(trees, minlength=self.n_trees), R)

    def _store_few(self, rows, trees, Xg: np.ndarray, yi: np.ndarray, leaves: np.ndarray) -> None:
        """``_store`` for a few pairs, in Python (the same slots and random draws)."""
        R = self.reservoir_size
        trees_l, rows_l, leaves_l = trees.tolist(), rows.tolist(), leaves.tolist()
        fill = self._res_n.tolist()
        slots, full = [], []
        for q, t in enumerate(trees_l):
            slot = fill[t]
            fill[t] += 1
            if slot >= R:
                full.append(q)
            slots.append(slot)
        if full:
            for q, slot in zip(
                full, self._rng.integers(0, R, size=len(full)).tolist(), strict=True
            ):
                slots[q] = slot
                self._dirty[trees_l[q]].add(int(self._res_leaf[trees_l[q], slot]))
        for t, r, slot, leaf in zip(trees_l, rows_l, slots, leaves_l, strict=True):
            self._dirty[t].add(leaf)
            self._res_X[t, slot] = Xg[r]
            self._res_y[t, slot] = yi[r]
            self._res_leaf[t, slot] = leaf
        self._res_n = np.minimum(np.array(fill, dtype=np.int64), R)

    def _count_paths(self, paths: list[tuple[int, int, list[int]]], yi: np.ndarray) -> None:
        """Count a few samples along their recorded paths (tree-local nodes) in tree and pack."""
        pk = self._pack
        y = yi.tolist()
        C = pk.counts.shape[1]
        offs = pk.off.tolist()
        lcls = self._lcls.tolist()
        keys: list[int] = []
        for i, r, path in paths:
            c = y[r]
            counts, col = self._trees[i]._counts, lcls[i][c]
            for nd in path:  # a few nodes: cheaper one by one than by a fancy index
                counts[nd, col] += 1.0
            base = offs[i] * C + c
            keys += [base + nd * C for nd in path]
        np.add.at(pk.counts.reshape(-1), keys, 1.0)

    def _count(
        self, path: list[np.ndarray], inbag: np.ndarray, yi: np.ndarray, trees=None
    ) -> None:
        """Count the in-bag samples along their walked paths; the paths' columns are ``trees``
        (all trees if None)."""
        pk = self._pack
        C = len(self._classes)
        steps = np.stack(path)  # (D+1, n, len(trees))
        moved = np.ones(steps.shape, dtype=bool)
        moved[1:] = steps[1:] != steps[:-1]
        moved &= inbag[None]
        keys = steps[moved] * C + np.broadcast_to(yi[None, :, None], steps.shape)[moved]
        delta = np.bincount(keys, minlength=pk.counts.size).reshape(pk.counts.shape)
        pk.counts += delta
        trees = np.arange(self.n_trees) if trees is None else np.asarray(trees)
        for i in trees[inbag.any(axis=0)]:
            o, n = int(pk.off[i]), self._trees[i]._n
            self._trees[i]._counts[:n] += delta[o : o + n][:, self._tcls[i]]

    def _remember(self, Xg: np.ndarray, yi: np.ndarray) -> None:
        B = self.buffer_size
        if B <= 0:
            return
        Xg, yi = Xg[-B:], yi[-B:]
        idx = (self._buf_pos + np.arange(yi.size)) % B
        self._buf_X[idx] = Xg
        self._buf_y[idx] = yi
        self._buf_pos = int((self._buf_pos + yi.size) % B)
        self._buf_n = min(self._buf_n + yi.size, B)

    def _budget(self, fitness: float) -> int:
        b = max(1, int(self.max_nodes * max(fitness, 0.0)))
        return b if b % 2 else b - 1

    def _give_classes(self, i: int, classes: set[int]) -> None:
        """Tree i learns of the forest's ``classes`` (indices) it lacked; its cached splits go."""
        for c in sorted(classes):
            self._lcls[i, c] = self._trees[i].add_class(self._classes[c])
            self._tcls[i] = np.append(self._tcls[i], c)
        self._invalidate(i)

    # ------------------------------------------------------ split-search cache
    def _invalidate(self, i: int) -> None:
        """Forget tree i's cached splits (its features or classes changed)."""
        self._best[i] = {}
        self._dirty[i] = set(self._trees[i].leaves().tolist())

    def _sync(self, i: int) -> None:
        """Recompute tree i's reservoir leaves if its nodes were renumbered or it is new."""
        tree = self._trees[i]
        if self._cache_ver[i] == tree._compactions:
            return
        n = int(self._res_n[i])
        if n:
            X = self._res_X[i, :n][:, self._tcols[i]]
            self._res_leaf[i, :n] = tree.apply(X)
        self._invalidate(i)
        self._cache_ver[i] = tree._compactions

    def _mutate(self, i: int) -> bool:
        """Grow by the best leaf split under budget, prune least-gain nodes over it."""
        tree = self._trees[i]
        budget = self._budget(float(self._fitness[i]))
        if tree.n_nodes > budget:
            self._sync(i)
            leaf_of = self._res_leaf[i, : int(self._res_n[i])]
            best, dirty = self._best[i], self._dirty[i]
            while tree.n_nodes > budget:
                pruned = tree._prune()
                if pruned is None:
                    break
                node, left, right = pruned
                leaf_of[(leaf_of == left) | (leaf_of == right)] = node
                best.pop(left, None)
                best.pop(right, None)
                dirty.add(node)
            return True
        # grow only with a split's worth of slack, so that a budget jittering with fitness does
        # not make a tree grow and prune in turn
        if tree.n_nodes + 4 <= budget and self._res_n[i] >= 2 * self.min_samples_leaf:
            return self._grow(i)
        return False

    def _prefetch(self, due: list[int]) -> None:
        """Search the changed leaves of all trees about to grow in one vectorized pass.

        Trees mutate independently (no randomness), so filling their caches together gives the
        splits each ``_grow`` would find alone; a tree's columns are padded with NaN (never split)
        and its classes are the forest's (zero columns do not change a gain).
        """
        S = 1 << 24  # group id = tree * S + leaf
        fill = self._res_n.tolist()
        todo = []  # (tree, its changed leaves that may split)
        for i in due:
            tree = self._trees[i]
            budget = self._budget(float(self._fitness[i]))
            if not (tree.n_nodes + 4 <= budget and fill[i] >= max(2, 2 * self.min_samples_leaf)):
                continue
            if not tree.features or not tree.classes:
                continue
            self._sync(i)
            if not self._dirty[i] or self._lacks_classes(i, fill[i]):
                continue
            leaves = self._live_dirty(i)
            if leaves:
                todo.append((i, leaves))
        if not todo:
            return
        # the reservoir samples of those leaves, ordered by (tree, leaf, slot)
        trees = np.array([i for i, _ in todo], dtype=np.int64)
        width = max(self._trees[i]._n for i, _ in todo)
        wanted = np.zeros((len(todo), width), dtype=bool)
        wanted.ravel()[[q * width + leaf for q, (_, ls) in enumerate(todo) for leaf in ls]] = True
        live = np.arange(self.reservoir_size) < self._res_n[trees][:, None]
        leaf_of = np.where(live, self._res_leaf[trees], 0)  # slots past the fill may be stale
        live &= np.take_along_axis(wanted, leaf_of, axis=1)
        q, slot = np.nonzero(live)
        key = q * width + leaf_of[q, slot]
        order = np.argsort(key, kind="stable")
        q, slot = q[order], slot[order]
        at = trees[q]
        group = at * S + leaf_of[q, slot]
        y = self._res_y[at, slot]
        # each tree's columns, padded with NaN (never split) to the widest
        ncols = [self._tcols[i].size for i, _ in todo]
        colmap = np.zeros((len(todo), max(ncols)), dtype=np.int64)
        for r, (i, _) in enumerate(todo):
            colmap[r, : ncols[r]] = self._tcols[i]
        V = self._res_X[at[:, None], slot[:, None], colmap[q]]
        if min(ncols) < colmap.shape[1]:
            V[np.arange(colmap.shape[1]) >= np.array(ncols)[q][:, None]] = np.nan
        found = split_search(V, y, group, len(self._classes), self.min_samples_leaf)
        if found is None:
            return
        g, gain_n, j, thr, lc, rc = found
        for q, (gg, gn, jj, t) in enumerate(
            zip(g.tolist(), gain_n.tolist(), j.tolist(), thr.tolist(), strict=True)
        ):
            i, leaf = divmod(gg, S)
            tcls = self._tcls[i]
            self._best[i][leaf] = (gn, jj, t, lc[q][tcls], rc[q][tcls])

    def _lacks_classes(self, i: int, n: int) -> bool:
        """Whether one of tree i's first ``n`` reservoir samples is of a class the tree lacks."""
        if self._tcls[i].size == len(self._classes):  # it knows them all
            return False
        return bool((self._lcls[i, self._res_y[i, :n]] < 0).any())

    def _live_dirty(self, i: int) -> list[int]:
        """Tree i's changed leaves that may split (live, above max_depth); clears the marks."""
        tree, best, dirty = self._trees[i], self._best[i], self._dirty[i]
        feature, depth, n = tree._feature, tree._depth, tree._n
        live = [d for d in dirty if 0 <= d < n and feature[d] == -1 and depth[d] < self.max_depth]
        for leaf in dirty:
            best.pop(leaf, None)
        dirty.clear()
        return live

    def _grow(self, i: int) -> bool:
        """``Tree.grow`` on the reservoir, re-searching only the leaves whose samples changed."""
        tree = self._trees[i]
        n = int(self._res_n[i])
        if n < 2 or not tree.features or not tree.classes:
            return False
        self._sync(i)
        cols = self._tcols[i]
        if self._lacks_classes(i, n):  # search without the cache
            y = self._lcls[i, self._res_y[i, :n]]
            keep = y >= 0
            X = self._res_X[i, :n][:, cols]
            grown = tree._grow(
                X[keep], y[keep], max_depth=self.max_depth, min_samples_leaf=self.min_samples_leaf
            )
            self._cache_ver[i] = -1
            return grown
        leaf_of = self._res_leaf[i, :n]
        best, dirty = self._best[i], self._dirty[i]
        if dirty:
            d = self._live_dirty(i)
            if d:
                X = self._res_X[i, :n][:, cols]
                y = self._lcls[i, self._res_y[i, :n]]
                best.update(tree._best_splits(X, y, leaf_of, d, self.min_samples_leaf, 1.0))
        if not best:
            return False
        total = float(n)
        leaf = min(best, key=lambda k: (-(best[k][0] / total), k))
        gn, j, thr, lc, rc = best.pop(leaf)
        if gn / total <= 1e-12:
            best[leaf] = (gn, j, thr, lc, rc)
            return False
        tree._split(leaf, j, thr, lc, rc)
        if tree._compactions != self._cache_ver[i]:
            self._sync(i)
            return True
        rows = np.flatnonzero(leaf_of == leaf)
        left, right = int(tree._left[leaf]), int(tree._right[leaf])
        leaf_of[rows] = np.where(self._res_X[i, rows, cols[j]] <= thr, left, right)
        dirty.update((left, right))
        return True

    def _recombine(self) -> None:
        """The N fittest make a child from the union of their S, X and Y; the weakest leaves."""
        order = np.argsort(-self._fitness, kind="stable")
        parents = order[: self.n_parents]
        weakest = int(order[-1])
        features: list[str] = []
        classes: list[Any] = []
        for p in parents:
            features += [f for f in self._trees[p].features if f not in features]
            classes += [c for c in self._trees[p].classes if c not in classes]
        Xs = np.concatenate([self._res_X[p, : self._res_n[p]] for p in parents])
        ys = np.concatenate([self._res_y[p, : self._res_n[p]] for p in parents])
        if ys.size > self.reservoir_size:
            keep = np.sort(self._rng.choice(ys.size, self.reservoir_size, replace=False))
            Xs, ys = Xs[keep], ys[keep]
        fitness = float(self._fitness[parents].mean())
        cols = np.array([self._fidx[f] for f in features], dtype=np.int64)
        tcls = np.array([self._cidx[c] for c in classes], dtype=np.int64)
        inv = np.full(max(len(self._classes), 1), -1, dtype=np.int64)
        inv[tcls] = np.arange(tcls.size)
        child = Tree(features, classes, capacity=15)
        child._fit_from(
            Xs[:, cols],
            inv[ys],
            self.max_depth,
            self._budget(fitness),
            self.min_samples_leaf,
            0.0,
        )
        self._place(weakest, child, fitness, "self", cols, tcls)
        self._fill_reservoir(weakest, Xs, ys)

    def _fill_reservoir(self, i: int, Xg: np.ndarray, yi: np.ndarray) -> None:
        m = yi.size
        self._res_X[i, :m] = Xg
        self._res_y[i, :m] = yi
        self._res_n[i] = m

    def _place(self, i: int, tree: Tree, fitness: float, origin: str, cols, tcls) -> None:
        self._trees[i] = tree
        self._tcols[i] = cols
        self._tcls[i] = tcls
        self._fitness[i] = fitness
        self._origin[i] = origin
        self._age[i] = 0
        self._since_mut[i] = 0
        self._res_n[i] = 0
        self._lcls[i] = -1
        self._lcls[i, tcls] = np.arange(len(tcls))
        self._cache_ver[i] = -1  # its reservoir leaves are found at its first mutation
        self._refresh(i)

    # ------------------------------------------------------------ prediction
    def _voters(self) -> np.ndarray:
        m = self.n_voters or max(1, self.n_trees // 2)
        return np.argsort(-self._fitness, kind="stable")[: min(m, self.n_trees)]

    def _proba(self, Xg: np.ndarray) -> np.ndarray:
        C = len(self._classes)
        if C == 0:
            return np.zeros((Xg.shape[0], 0))
        voters = self._voters()
        if Xg.shape[0] * voters.size <= _PY_WALK:
            node, _ = self._walk_py(Xg, voters.tolist())
        else:
            node, _ = self._walk(Xg, voters)
        # per voter node: its class shares times the tree's weight, that weight again for each
        # class the tree knows (a tree votes on a class only if it has seen it: not knowing is
        # not evidence against), and the weight alone; then one gather of the nodes reached
        pk = self._pack
        w = np.maximum(self._fitness[voters], 0.0)
        seg = np.arange(pk.seg)
        nodes = (pk.off[voters][:, None] + seg[None, :]).ravel()
        c = pk.counts[nodes]
        total = c.sum(axis=1, keepdims=True)
        wn = np.repeat(w, pk.seg)[:, None] * (total > 0)
        knows = np.repeat(pk.counts[pk.off[voters]] > 0, pk.seg, axis=0)
        table = np.zeros((pk.counts.shape[0], 2 * C + 1))
        table[nodes] = np.hstack([c / np.where(total > 0, total, 1.0) * wn, wn * knows, wn])
        # (n, 2C + 1): voter by voter, the additions (and their order) of table[node].sum(axis=1)
        summed = np.take(table, node[:, 0], axis=0)
        for v in range(1, voters.size):
            summed += np.take(table, node[:, v], axis=0)
        votes, weight, everyone = summed[:, :C], summed[:, C : 2 * C], summed[:, 2 * C :]
        weight = np.maximum(weight, self.class_quorum * everyone)
        votes = np.divide(votes, weight, out=np.zeros(weight.shape), where=weight > 0)
        s = votes.sum(axis=1, keepdims=True)
        return np.divide(votes, s, out=np.full(votes.shape, 1.0 / C), where=s > 0)

    def predict_proba_one(self, x: dict) -> dict[Any, float]:
        """``{label: probability}`` over ``classes_`` (``{}`` before any learning)."""
        p = self._proba(self._dict_row(x, learn=False))[0]
        return {c: float(v) for c, v in zip(self._classes, p, strict=True)}

    def predict_one(self, x: dict) -> Any:
        """The most probable label (None before any learning)."""
        p = self._proba(self._dict_row(x, learn=False))[0]
        return self._classes[int(p.argmax())] if p.size else None

    def predict_proba_many(self, X: Any) -> np.ndarray:
        """``(n, len(classes_))`` probabilities, columns in ``classes_`` order ((n, 0) if empty)."""
        X, names = self._columns(X)
        return self._proba(self._to_global(X, names, learn=False))

    def predict_many(self, X: Any) -> np.ndarray:
        """The most probable label of each row (an array of None before any learning)."""
        p = self.predict_proba_many(X)
        if p.shape[1] == 0:
            return np.full(p.shape[0], None, dtype=object)
        labels = np.empty(p.shape[0], dtype=object)
        labels[:] = [self._classes[j] for j in p.argmax(axis=1)]
        kinds = {type(c) for c in self._classes}
        return np.asarray(labels.tolist()) if len(kinds) == 1 else labels

    # -------------------------------------------------------------- exchange
    def fittest(self, n: int = 1) -> list[Member]:
        """The ``n`` fittest trees (copies), best first."""
        order = np.argsort(-self._fitness, kind="stable")[:n]
        return [
            Member(
                self._trees[i].copy(),
                float(self._fitness[i]),
                self._origin[i],
                int(self._age[i]),
                self._samples_of(int(i)),
            )
            for i in order
        ]

    def _samples_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        n = int(self._res_n[i])
        X = self._res_X[i, :n][:, self._tcols[i]]
        y = self._lcls[i, self._res_y[i, :n]]
        keep = (y >= 0) & np.isfinite(X).all(axis=1)
        return X[keep].astype(np.float32), y[keep]

    def score_tree(self, tree: Tree) -> float | None:
        """The fitness ``tree`` would have now had it scored the recent-sample buffer out-of-bag
        as a member: the moving average F <- a*F' + (1-a)*F from ``fitness_init`` over those
        samples, oldest first, of the classes the tree knows (as its vote counts only there), so
        that a few lucky samples do not rank a newcomer above trees proven on many; None if there
        are none to judge it on. Whether it gets in at all is judged with every sample counted
        (:meth:`adopt`)."""
        verdicts = self._verdicts(tree)
        return None if verdicts is None else self._known_score(tree, *verdicts)

    def _known_score(self, tree: Tree, correct: np.ndarray, y: np.ndarray) -> float | None:
        known = np.isin(y, [self._cidx.get(c, -1) for c in tree.classes])
        return self._moving_average(correct[known]) if known.any() else None

    def _moving_average(self, correct: np.ndarray) -> float:
        """F after F <- a*F' + (1-a)*F over ``correct`` (oldest first) from ``fitness_init``."""
        a, m = self.fitness_rate, correct.size
        weights = a * (1.0 - a) ** np.arange(m - 1, -1, -1)
        return float(self.fitness_init * (1.0 - a) ** m + weights @ correct)

    def _verdicts(self, tree: Tree) -> tuple[np.ndarray, np.ndarray] | None:
        """Whether ``tree`` classifies each buffered sample right, and the samples' labels
        (indices into ``classes_``), oldest first; None with an empty buffer."""
        if self._buf_n == 0:
            return None
        oldest_first = (self._buf_pos + np.arange(self._buf_n)) % self._buf_n
        y = self._buf_y[: self._buf_n][oldest_first]
        if not tree.classes:
            return np.zeros(y.size, dtype=bool), y
        cols = [self._fidx.get(f, -1) for f in tree.features]
        X = np.full((self._buf_n, len(cols)), np.nan)
        for j, c in enumerate(cols):
            if c >= 0:
                X[:, j] = self._buf_X[: self._buf_n, c]
        counts = tree._counts[tree.apply(X[oldest_first])]
        pred = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
        labels = [self._cidx.get(c, -1) for c in tree.classes]
        return np.array(labels + [-2], dtype=np.int64)[pred] == y, y

    @staticmethod
    def _beats_guessing(correct: np.ndarray, y: np.ndarray) -> bool:
        """Whether the mean over the classes of ``y`` of the share of each classified right is
        above 1 / (number of classes): what any constant guess scores."""
        classes = np.unique(y)
        recall = np.array([correct[y == c].mean() for c in classes])
        return bool(recall.mean() > 1.0 / classes.size + 1e-9)

    def _samples_agree(self, tree: Tree, X: Any, y: Any) -> bool:
        """Whether a tree's samples S_i (looks in its feature order, labels as indices into its
        classes) agree with what this learner measured: those of a class the buffer holds mostly
        carry the label of the nearest buffered sample (with several such classes, better than
        a guess among them). Samples of ground this learner has not met say nothing against
        it. The samples are claims too, and an adopted tree's samples spread into this
        learner's own trees by recombination."""
        cols = [self._fidx.get(f, -1) for f in tree.features]
        both = [j for j, c in enumerate(cols) if c >= 0]
        labels = np.array([self._cidx.get(c, -1) for c in tree.classes], dtype=np.int64)
        said = labels[np.asarray(y, dtype=np.int64)]
        n = self._buf_n
        mine_y = self._buf_y[:n]
        checkable = np.isin(said, mine_y)
        if not checkable.any():
            return True
        if not both:
            return False
        mine = np.nan_to_num(self._buf_X[:n][:, [cols[j] for j in both]])
        theirs = np.nan_to_num(np.asarray(X, dtype=np.float64)[checkable][:, both])
        distance = (mine**2).sum(axis=1)[None, :] - 2.0 * theirs @ mine.T
        found = mine_y[np.argmin(distance, axis=1)]
        said = said[checkable]
        if np.unique(said).size == 1:
            return bool((found == said).mean() > 0.5)
        return self._beats_guessing(found == said, said)

    def adopt(
        self,
        tree: Tree | dict,
        origin: str,
        samples: tuple[Any, Any] | None = None,
    ) -> bool:
        """Let a tree from elsewhere compete; True if it entered the population.

        It is judged on the recent-sample buffer only (all out-of-bag for it), never on what it
        claims. A tree that knows one class only ("every cell passable", "every cell a wall")
        is a constant claim: scored only where it claims to know, it would score perfectly, so
        it never gets in; one that knows every class of the buffer must tell them apart better
        than a constant guess (:meth:`_beats_guessing`). Its ``samples``, if it brings any,
        must agree with this learner's (:meth:`_samples_agree`). It enters at the fitness it
        would have had where its vote counts (:meth:`score_tree`) if that is above the weakest
        tree's, replacing it: a peer's tree that knows ground this learner has not met votes
        there at the weight it earned on the ground they share. With an empty buffer nothing is
        adopted. Its reservoir starts with ``samples`` (its S_i as :attr:`Member.samples` gives
        them; empty if None), and it takes the recent samples as a member would have: each with
        chance ``k / n_trees``, into its reservoir and its counts. It then lives like any tree:
        its counts keep updating, and it mutates, recombines and dies by the same rules.
        """
        tree = Tree.from_dict(tree) if isinstance(tree, dict) else tree.copy()
        verdicts = self._verdicts(tree)
        if verdicts is None or int((tree.counts[0] > 0).sum()) < 2:
            return False  # no evidence; or a constant claim, whatever its score
        known = [self._cidx.get(c, -1) for c, n in zip(tree.classes, tree.counts[0]) if n > 0]
        if np.isin(verdicts[1], known).all() and not self._beats_guessing(*verdicts):
            return False  # it knows all this learner's ground and cannot tell it apart
        if samples is not None and len(samples[1]) and not self._samples_agree(tree, *samples):
            return False
        score = self._known_score(tree, *verdicts)
        weakest = int(np.argsort(-self._fitness, kind="stable")[-1])
        if score is None or not score > self._fitness[weakest]:
            return False
        self._add_features(tree.features)
        self._add_classes(tree.classes)
        cols = np.array([self._fidx[f] for f in tree.features], dtype=np.int64)
        tcls = np.array([self._cidx[c] for c in tree.classes], dtype=np.int64)
        self._place(weakest, tree, score, str(origin), cols, tcls)
        if samples is not None:
            X, y = (np.asarray(a) for a in samples)
            m = min(len(y), self.reservoir_size)
            Xg = np.full((m, len(self._features)), np.nan)
            Xg[:, cols] = X[:m]
            self._fill_reservoir(weakest, Xg, tcls[np.asarray(y[:m], dtype=np.int64)])
        self._take_recent(weakest)
        return True

    def _take_recent(self, i: int) -> None:
        """Tree i, just adopted, takes each sample of the recent-sample buffer with chance
        k / n_trees, as it would have as a member: into its reservoir and its node counts. A tree
        from a robot that never met this robot's ground would otherwise keep its sender's view of
        it (the sender's counts) and, being right on the common ground, outvote what this robot
        learned first."""
        n = self._buf_n
        if n == 0:
            return
        take = self._rng.random(n) < self.k / self.n_trees
        if not take.any():
            return
        Xg, yi = self._buf_X[:n][take], self._buf_y[:n][take]
        self._give_classes(i, set(yi.tolist()) - set(self._tcls[i].tolist()))
        node, path = self._walk(Xg, np.array([i]), record=True)
        rows = np.arange(yi.size)
        trees = np.full(yi.size, i)
        self._store(rows, trees, Xg, yi, node[:, 0] - self._pack.off[i])
        self._count(path, np.ones((yi.size, 1), dtype=bool), yi, trees=[i])

    def stats(self) -> list[dict[str, Any]]:
        """Fitness, size, age and origin of every tree."""
        fitness, age, samples = self._fitness.tolist(), self._age.tolist(), self._res_n.tolist()
        return [
            {
                "fitness": fitness[i],
                "nodes": t.n_nodes,
                "depth": t.depth,
                "age": age[i],
                "origin": self._origin[i],
                "samples": samples[i],
                "features": list(t.features),
            }
            for i, t in enumerate(self._trees)
        ]

    # ------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict[str, Any]:
        """The whole state as plain data (numbers, strings, lists, dicts, numpy arrays)."""
        rng = self._rng.bit_generator.state
        return {
            "params": self.get_params(),
            "rng": {"bit_generator": rng["bit_generator"], "state": _ints_to_str(rng)},
            "features": list(self._features),
            "classes": list(self._classes),
            "trees": [t._raw_state() for t in self._trees],
            "fitness": self._fitness.copy(),
            "origin": list(self._origin),
            "age": self._age.copy(),
            "since_mut": self._since_mut.copy(),
            "res_X": self._res_X.copy(),
            "res_y": self._res_y.copy(),
            "res_n": self._res_n.copy(),
            "buf_X": self._buf_X.copy(),
            "buf_y": self._buf_y.copy(),
            "buf_n": self._buf_n,
            "buf_pos": self._buf_pos,
            "n_seen": self._n_seen,
        }

    @classmethod
    def from_state(cls, d: dict[str, Any]) -> EvolutionaryForest:
        """A forest that predicts and continues learning exactly as the one that made ``d``."""
        forest = cls(**d["params"])
        forest._rng.bit_generator.state = _str_to_ints(d["rng"]["state"])
        forest._features = list(d["features"])
        forest._fidx = {f: i for i, f in enumerate(forest._features)}
        forest._classes = list(d["classes"])
        forest._cidx = {c: i for i, c in enumerate(forest._classes)}
        forest._trees = [Tree._from_raw_state(s) for s in d["trees"]]
        forest._fitness = np.asarray(d["fitness"], np.float64).copy()
        forest._origin = list(d["origin"])
        forest._age = np.asarray(d["age"], np.int64).copy()
        forest._since_mut = np.asarray(d["since_mut"], np.int64).copy()
        G = len(forest._features)
        P, R = forest.n_trees, forest.reservoir_size
        forest._res_X = np.asarray(d["res_X"], np.float64).reshape(P, R, G).copy()
        forest._res_y = np.asarray(d["res_y"], np.int64).reshape(P, R).copy()
        forest._res_n = np.asarray(d["res_n"], np.int64).copy()
        forest._buf_X = np.asarray(d["buf_X"], np.float64).reshape(forest.buffer_size, G).copy()
        forest._buf_y = np.asarray(d["buf_y"], np.int64).copy()
        forest._buf_n, forest._buf_pos = int(d["buf_n"]), int(d["buf_pos"])
        forest._n_seen = int(d["n_seen"])
        forest._tcols = [
            np.array([forest._fidx[f] for f in t.features], np.int64) for t in forest._trees
        ]
        forest._tcls = [
            np.array([forest._cidx[c] for c in t.classes], np.int64) for t in forest._trees
        ]
        forest._lcls = np.full((P, len(forest._classes)), -1, dtype=np.int64)
        for i, tcls in enumerate(forest._tcls):
            forest._lcls[i, tcls] = np.arange(len(tcls))
        forest._rebuild_pack()
        return forest

    def __repr__(self) -> str:
        return f"EvolutionaryForest(seed={self.seed}, n_trees={self.n_trees}, seen={self._n_seen})"


def _ints_to_str(state: Any) -> Any:
    """Generator state with its (128-bit) ints as strings, so msgpack can carry it."""
    if isinstance(state, dict):
        return {k: _ints_to_str(v) for k, v in state.items()}
    if isinstance(state, int) and not isinstance(state, bool):
        return {"int": str(state)}
    return state


def _str_to_ints(state: Any) -> Any:
    if isinstance(state, dict):
        if set(state) == {"int"}:
            return int(state["int"])
        return {k: _str_to_ints(v) for k, v in state.items()}
    return state
