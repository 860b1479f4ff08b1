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
   With ``vote_radius`` h and an adopted tree among the voters, each voter's weight at a look
   is also scaled by exp(-(d^2 - d0^2) / (2 h^2)), d the distance from the look to the nearest
   sample that the voting trees of its origin hold (this forest's own, or one peer's) and d0 to
   the nearest of any voter's: trees speak where their origin has met ground like this (a
   peer's adopted trees on ground only the peer has met, which the receiver's own trees would
   otherwise outvote with what they guess there). Trees of one origin hold random subsets of
   the same samples: weighed one by one, they would differ by noise only.

Exchange (:meth:`adopt`): a tree from elsewhere is judged on the recent samples only, never on
what it claims: one that knows a single class is refused, the samples it brings must agree with
this learner's, and it enters at the fitness rule's score on the classes it knows; it brings its
own samples and takes each recent sample with chance ``k / n_trees``, as it would have as a
member, so that it also knows this learner's ground.

Features are named. ``learn_one(x: dict, y)`` takes names from the dict keys (whatever their
order: the same samples give the same forest); a missing feature is NaN internally and goes right
at every split on it; a new name is added to the forest and to each tree's feature subset with
probability ``feature_fraction``. Batch methods take arrays whose
column ``j`` is the feature ``feature_names[j]`` (``str(j)`` when ``feature_names`` is None), so a
tree learned by one forest works in any other forest fed the same columns. ``classes_`` lists the
labels in order of first appearance: the columns of ``predict_proba_many``.

Memory is O(n_trees * reservoir_size * n_features + n_trees * max_nodes * n_classes), whatever
the length of the stream.

The rooms: this module is the algorithm; :mod:`swarm.agent.reservoir` holds the samples (biased
reservoirs that follow drift, and the recent samples), :mod:`swarm.agent.packed` the packed
inference (every tree walked at once), :mod:`swarm.agent.splitcache` the split cache that makes
directed mutation cheap, :mod:`swarm.agent.builder` grows and prunes a tree, and
:mod:`swarm.agent.tree` stores one.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.agent import kernels as K
from swarm.agent.builder import TreeBuilder, log2_table, xlogx_table
from swarm.agent.inputs import check_label, check_matrix, encode_labels
from swarm.agent.packed import PackedForest
from swarm.agent.params import FOREST_PARAMS, check_params
from swarm.agent.reservoir import RecentSamples, Reservoirs
from swarm.agent.splitcache import SplitCache
from swarm.agent.stream import Stream
from swarm.agent.tree import Tree

__all__ = ["EvolutionaryForest", "Member"]

ADOPTED = "adopted"
#: why :meth:`EvolutionaryForest.offer` turns a tree away
REFUSALS = ("no evidence", "one class", "counts disagree", "no better than a guess",
            "samples disagree", "not fitter")
#: a class a tree's root counts is disowned by its leaves (:meth:`Tree.disowned`) if they hold
#: under HELD times as much of it as of the class they hold best
HELD = 0.4
_CHUNK = 64  # rows of a batch learned together (OOB scores use the trees as of its start)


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
    vote_radius
        h of step 6's nearness weight, in feature units, when an adopted tree votes (0: the
        plain fitness-weighted vote always; a robot's forest has 0.05).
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
        vote_radius: float = 0.0,
        feature_names: Sequence[str] | None = None,
    ):
        check_params({name: value for name, value in locals().items() if name in FOREST_PARAMS})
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
        self.vote_radius = vote_radius
        self.feature_names = None if feature_names is None else [str(f) for f in feature_names]
        self._init_population()

    def _init_population(self) -> None:
        """1. The population: empty trees of fitness ``fitness_init``, no features or classes."""
        P = self.n_trees
        self._stream = Stream(self.seed)
        self._features: list[str] = []
        self._fidx: dict[str, int] = {}
        self._classes: list[Any] = []
        self._cidx: dict[Any, int] = {}
        self._fitness = np.full(P, float(self.fitness_init))
        self._origin = ["self"] * P
        self._age = np.zeros(P, dtype=np.int64)
        self._since_mut = np.zeros(P, dtype=np.int64)
        self._n_seen = 0
        self._row_cols: tuple = ((), -1, None, None, None)  # a dict's keys, their columns
        self._res = Reservoirs(P, self.reservoir_size, self._stream)
        self._recent = RecentSamples(self.buffer_size)
        self._pack = PackedForest(P, max(self.max_nodes, 1) + 2, 0)
        self._builder = TreeBuilder(self.max_depth, self.min_samples_leaf, 0.0)
        self._cache = SplitCache(self._pack, self._res, self._builder)
        self._powtab = (1.0 - self.fitness_rate) ** np.arange(_CHUNK + 1)  # numpy's powers

    @property
    def _trees(self) -> list[Tree]:
        """The members' trees (copies made from the pack, where they live)."""
        return [self._pack.tree(i) for i in range(self.n_trees)]

    @property
    def _tcols(self) -> list[np.ndarray]:
        """Each tree's feature columns (global indices, in its order)."""
        return [self._pack.cols(i) for i in range(self.n_trees)]

    @property
    def _tcls(self) -> list[np.ndarray]:
        """Each tree's classes (global indices, in its order)."""
        return [self._pack.tree_classes(i) for i in range(self.n_trees)]

    @property
    def _lcls(self) -> np.ndarray:
        """(n_trees, n_classes): class c's column in tree i (-1: the tree lacks it)."""
        return self._pack.lcls

    # ------------------------------------------------------------ parameters
    @classmethod
    def _unit_test_params(cls) -> list[dict[str, Any]]:
        """Keyword sets of small instances for the conformance checks."""
        return [{}, {"n_trees": 6, "k": 2, "reservoir_size": 64},
                {"n_trees": 8, "k": 4, "mutation_period": 1, "min_samples_leaf": 3,
                 "feature_fraction": 1.0, "class_quorum": 0.5, "recombination_period": 10}]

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
            take = self._stream.numpy.random(self.n_trees) < self.feature_fraction
            for i, features in enumerate(self._pack.features):
                if take[i] or not features:
                    self._pack.add_feature(i, name, self._fidx[name])
                    self._cache.invalidate(i)
        self._res.add_features(len(new))
        self._recent.add_features(len(new))

    def _add_classes(self, labels: Sequence[Any]) -> None:
        new = [c for c in labels if c not in self._cidx]
        for c in new:
            self._cidx[c] = len(self._classes)
            self._classes.append(c)
        if new:
            self._pack.add_classes(len(new))
            self._cache.resize(self._pack)

    def _give_classes(self, i: int, classes: set[int]) -> None:
        """Tree i learns of the forest's ``classes`` (indices) it lacked; its cached splits go."""
        for c in sorted(classes):
            self._pack.add_class(i, self._classes[c], c)
        self._cache.invalidate(i)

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
        """A batch as a float array with the names of its columns."""
        X = check_matrix(X)
        names = self.feature_names
        if names is None:
            names = [str(j) for j in range(X.shape[1])]
        elif X.shape[1] != len(names):
            raise ValueError(f"expected {len(names)} columns (feature_names), got {X.shape[1]}")
        return X, names

    def _to_global(self, X: np.ndarray, names: list[str], learn: bool) -> np.ndarray:
        """A batch over the forest's feature order (NaN for absent columns)."""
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
        try:
            values = np.fromiter(x.values(), np.float64, len(x))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"feature values must be numbers: {exc}") from None
        if not math.isfinite(values.sum()) and not np.isfinite(values).all():
            raise ValueError("features must be finite (found NaN or infinity)")
        if learn and not x.keys() <= self._fidx.keys():  # a dict's key order means nothing:
            self._add_features(sorted(str(k) for k in x))  # new names in sorted order
        keys, G = tuple(x), len(self._features)
        if self._row_cols[:2] != (keys, G):  # the columns of these keys, kept for the next row
            self._row_cols = (keys, G, *_key_columns(keys, self._fidx, G))
        _, _, order, cols, known = self._row_cols
        if order is not None:  # every feature, once: the values reordered
            return values[order].reshape(1, G)
        row = np.full((1, G), np.nan)
        row[0, cols] = values[known]
        return row

    # ------------------------------------------------------------- the pack
    def _refresh(self, i: int) -> None:
        """Tree i, changed, as the former packed copy took it (compacted if it outgrew it)."""
        self._pack.refresh(i, self.max_nodes)

    def _rebuild_pack(self, trees: list[Tree], vseg: int | None = None, seg: int = 0) -> None:
        """A new pack holding ``trees`` (with this forest's columns of their features and
        classes) and room for each to grow; ``vseg``: the former packed copy's segment size
        (by default the largest tree, or ``max_nodes + 2``)."""
        if vseg is None:
            vseg = max(max(t.size for t in trees), self.max_nodes + 2)
        need = max(max(t.capacity, 4 * t.n_nodes + 4) for t in trees)
        pack = PackedForest(self.n_trees, vseg, len(self._classes), seg=max(seg, need))
        for i, tree in enumerate(trees):
            cols = np.array([self._fidx[f] for f in tree.features], dtype=np.int64)
            tcls = np.array([self._cidx[c] for c in tree.classes], dtype=np.int64)
            pack.load(i, tree, cols, tcls)
        pack.meta[:, K.VERSION] = self._pack.meta[:, K.VERSION]
        self._pack = pack
        self._cache.resize(pack)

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

    def _learn(self, Xg: np.ndarray, yi: np.ndarray) -> None:
        """Steps 2 to 5 for a batch. The out-of-bag scores (3) of a batch are those of the trees
        as the batch found them, so they are read before its samples are stored (2)."""
        pk, res, n = self._pack, self._res, yi.size
        # 2. each sample goes to the k trees of smallest uniform draw; 3. the out-of-bag scores;
        # and the reservoir slots that in-bag samples evict where the reservoir is full
        inbag, leaf, missing, draws = K.route(
            Xg, yi, self._stream.compiled, self.k, pk.nodes, pk.thr, pk.tcols, pk.counts,
            pk.lcls, self._fitness, self.fitness_rate, self._powtab, res.n, res.size)
        if missing:
            self._give_missing(inbag, yi)
        before = self._n_seen
        self._n_seen += n
        recent = self._recent
        numpy_prunes, due, steps, pruned = K.learn(
            self._cache.state(), inbag, leaf, Xg, yi, draws, self._since_mut, self._age,
            recent.ring, recent.X, recent.y, self._fitness, self.mutation_period,
            self.max_nodes, log2_table(2 * self._n_seen + 2), pk.vseg)  # 2 and 5
        if numpy_prunes.any():
            self._mutate_after_numpy_prunes(numpy_prunes, due, steps, pruned)
        period = self.recombination_period
        for _ in range(self._n_seen // period - before // period):
            self._recombine()

    def _give_missing(self, inbag: np.ndarray, yi: np.ndarray) -> None:
        """In-bag trees learn of the classes of their samples that they lacked."""
        missing = inbag & (self._lcls[:, yi].T < 0)  # (n, P): a class new to an in-bag tree
        for i in np.flatnonzero(missing.any(axis=0)):
            self._give_classes(int(i), set(yi[missing[:, i]].tolist()))

    def _store(self, rows, trees, Xg: np.ndarray, yi: np.ndarray, leaves: np.ndarray) -> None:
        self._cache.mark(self._res.store(rows, trees, Xg, yi, leaves))

    def _count(
        self, path: list[np.ndarray], inbag: np.ndarray, yi: np.ndarray, trees=None
    ) -> None:
        """Count the in-bag samples along their walked (packed) paths; the paths' columns are
        ``trees`` (all trees if None; packed node ids name their trees)."""
        pk = self._pack
        C = len(self._classes)
        steps = np.stack(path)  # (D+1, n, len(trees))
        moved = np.ones(steps.shape, dtype=bool)
        moved[1:] = steps[1:] != steps[:-1]
        moved &= inbag[None]
        keys = steps[moved] * C + np.broadcast_to(yi[None, :, None], steps.shape)[moved]
        delta = np.bincount(keys, minlength=pk.counts.size).reshape(pk.counts.shape)
        pk.counts += delta

    def _budget(self, fitness: float) -> int:
        """A tree's node budget: ``max_nodes * F``, odd (a binary tree has an odd node count)."""
        b = max(1, int(self.max_nodes * max(fitness, 0.0)))
        return b if b % 2 else b - 1

    def _mutate_after_numpy_prunes(self, numpy_prunes, due, steps, pruned) -> None:
        """5. for trees whose counts the compiled pruning does not take (not small integers,
        as a foreign tree's may be): numpy prunes them, then the due trees grow in rounds."""
        for i in np.flatnonzero(numpy_prunes).tolist():
            self._cache.prune(i, self._budget(float(self._fitness[i])))
            pruned[i] = True
        K.mutate(self._cache.state(), due, steps, pruned, self._fitness, self.max_nodes,
                 self._pack.vseg)

    def _recombine(self) -> None:
        """4. The N fittest make a child from the union of their S, X and Y; the weakest leaves."""
        order = np.argsort(-self._fitness, kind="stable")
        parents = order[: self.n_parents]
        weakest = int(order[-1])
        features: list[str] = []
        classes: list[Any] = []
        for p in parents:
            features += [f for f in self._pack.features[p] if f not in features]
            classes += [c for c in self._pack.classes[p] if c not in classes]
        res = self._res
        Xs = np.concatenate([res.X[p, : res.n[p]] for p in parents])
        ys = np.concatenate([res.y[p, : res.n[p]] for p in parents])
        if ys.size > self.reservoir_size:
            keep = np.sort(self._stream.numpy.choice(ys.size, self.reservoir_size, replace=False))
            Xs, ys = Xs[keep], ys[keep]
        fitness = float(self._fitness[parents].mean())
        cols = np.array([self._fidx[f] for f in features], dtype=np.int64)
        tcls = np.array([self._cidx[c] for c in classes], dtype=np.int64)
        inv = np.full(max(len(self._classes), 1), -1, dtype=np.int64)
        inv[tcls] = np.arange(tcls.size)
        self._place(weakest, Tree(features, classes, capacity=15), fitness, "self", cols, tcls)
        pk = self._pack  # the child grows where it lives
        K.fit(pk.nodes, pk.thr, pk.counts, pk.meta, pk.tcols, pk.tcls, weakest,
              np.ascontiguousarray(Xs), inv[ys], self._budget(fitness), self.max_depth,
              self.min_samples_leaf, 0.0, xlogx_table(ys.size + 1))
        res.fill(weakest, Xs, ys)

    def _place(self, i: int, tree: Tree, fitness: float, origin: str, cols, tcls) -> None:
        """Tree ``i`` becomes ``tree`` (columns ``cols``, classes ``tcls``), with an empty
        reservoir and age 0."""
        if not self._pack.fits(tree):
            trees = self._trees
            trees[i] = tree
            self._rebuild_pack(trees, int(self._pack.vseg[0]), seg=2 * self._pack.seg)
        self._pack.load(i, tree, cols, tcls)
        self._fitness[i] = fitness
        self._origin[i] = origin
        self._age[i] = 0
        self._since_mut[i] = 0
        self._res.n[i] = 0
        self._cache.forget(i)  # its reservoir leaves are found at its first mutation
        self._refresh(i)

    # ------------------------------------------------------------ prediction
    def _proba(self, Xg: np.ndarray) -> np.ndarray:
        """6. The vote of the ``n_voters`` fittest trees (half the population by default),
        weighted by their origin's nearness too with ``vote_radius`` when an adopted tree is
        among them."""
        if not self._classes:
            return np.zeros((Xg.shape[0], 0))
        m = self._n_voting()
        near = None
        if self.vote_radius and any(self._origin[i] != "self"
                                    for i in K.fittest(self._fitness, m)[0]):
            near = (self._res.X, self._res.n, self.vote_radius,
                    np.unique(self._origin, return_inverse=True)[1].astype(np.int64))
        return self._pack.vote(np.ascontiguousarray(Xg), self._fitness, m, self.class_quorum,
                               near)

    def _n_voting(self) -> int:
        return min(self.n_voters or max(1, self.n_trees // 2), self.n_trees)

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
    def fittest(self, n: int = 1, origin: str | None = None) -> list[Member]:
        """The ``n`` fittest trees (copies), best first; of ``origin`` only when given."""
        order = np.argsort(-self._fitness, kind="stable")
        if origin is not None:
            order = [i for i in order if self._origin[i] == origin]
        order = order[:n]
        return [
            Member(
                self._pack.tree(int(i)).copy(),
                float(self._fitness[i]),
                self._origin[i],
                int(self._age[i]),
                self._samples_of(int(i)),
            )
            for i in order
        ]

    def _samples_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        n = int(self._res.n[i])
        X = self._res.X[i, :n][:, self._pack.cols(i)]
        y = self._lcls[i, self._res.y[i, :n]]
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
        recent = self._recent
        if recent.n == 0:
            return None
        oldest_first = recent.oldest_first()
        y = recent.y[: recent.n][oldest_first]
        if not tree.classes:
            return np.zeros(y.size, dtype=bool), y
        cols = [self._fidx.get(f, -1) for f in tree.features]
        X = np.full((recent.n, len(cols)), np.nan)
        for j, c in enumerate(cols):
            if c >= 0:
                X[:, j] = recent.X[: recent.n, c]
        counts = tree.counts[tree.apply(X[oldest_first])]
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
        n = self._recent.n
        mine_y = self._recent.y[:n]
        checkable = np.isin(said, mine_y)
        if not checkable.any():
            return True
        if not both:
            return False
        mine = np.nan_to_num(self._recent.X[:n][:, [cols[j] for j in both]])
        theirs = np.nan_to_num(np.asarray(X, dtype=np.float64)[checkable][:, both])
        distance = (mine**2).sum(axis=1)[None, :] - 2.0 * theirs @ mine.T
        found = mine_y[np.argmin(distance, axis=1)]
        said = said[checkable]
        if np.unique(said).size == 1:
            return bool((found == said).mean() > 0.5)
        return self._beats_guessing(found == said, said)

    def claims(self, tree: Tree, X: Any, y: Any, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Which of this learner's recent samples bear witness to a tree's samples S_i (looks in
        its feature order, labels as indices into its classes), and whether each agrees.

        A sample of the tree's is checked where it lies within ``radius`` of a recent sample of
        this learner's, over the features both know: the nearest is its witness. Returns the
        witnesses' serials (how many samples this learner had learned before each: a witness
        is the same sample whatever the ring holds now), ascending, and for each whether most
        of the tree's samples it witnessed carry its label. Many copies of one claim, or of
        claims about the same ground, meet the same witnesses: they are one piece of evidence,
        not many (:class:`~swarm.agent.reputation.Reputation`)."""
        n = self._recent.n
        cols = [self._fidx.get(f, -1) for f in tree.features]
        both = [j for j, c in enumerate(cols) if c >= 0]
        if n == 0 or not both or not len(y):
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
        labels = np.array([self._cidx.get(c, -1) for c in tree.classes], dtype=np.int64)
        said = labels[np.asarray(y, dtype=np.int64)]
        mine = np.nan_to_num(self._recent.X[:n][:, [cols[j] for j in both]])
        theirs = np.nan_to_num(np.asarray(X, dtype=np.float64)[:, both])
        d2 = _squared_distances(theirs, mine)
        nearest = np.argmin(d2, axis=1)
        near = d2[np.arange(nearest.size), nearest] <= radius**2
        slots = nearest[near]
        agree = self._recent.y[:n][slots] == said[near]
        serials = self._recent.serials(slots, self._n_seen - 1)
        witnesses, which = np.unique(serials, return_inverse=True)
        votes = np.bincount(which, weights=np.where(agree, 1.0, -1.0), minlength=witnesses.size)
        return witnesses.astype(np.int64), votes > 0

    def witness_labels(self, serials: np.ndarray) -> np.ndarray:
        """The labels (indices into :attr:`classes_`) of this learner's recent samples with these
        serials (as :meth:`claims` names them; they must still be in the ring)."""
        return self._recent.y[self._recent.slots(serials, self._n_seen - 1)].astype(np.int64)

    def cull(self, origin: str) -> int:
        """Replace every tree of ``origin`` by a child of the fittest others (step 4, as if each
        were the weakest); how many were replaced. For an origin that has lost the learner's
        trust: its trees no longer vote."""
        culled = [i for i, o in enumerate(self._origin) if o == origin]
        culled = culled[: self.n_trees - self.n_parents]  # the parents are others'
        if not culled:
            return 0
        self._fitness[culled] = -np.inf
        for _ in culled:
            self._recombine()
        return len(culled)

    def adopt(
        self,
        tree: Tree | dict,
        origin: str,
        samples: tuple[Any, Any] | None = None,
    ) -> bool:
        """Let a tree from elsewhere compete; True if it entered the population
        (:meth:`offer` says why not)."""
        return self.offer(tree, origin, samples) == ADOPTED

    def offer(
        self,
        tree: Tree | dict,
        origin: str,
        samples: tuple[Any, Any] | None = None,
        vouched: bool = False,
    ) -> str:
        """Let a tree from elsewhere compete: :data:`ADOPTED` if it entered the population, else
        why not (one of :data:`REFUSALS`).

        It is judged on the recent-sample buffer only (all out-of-bag for it), never on what it
        claims. A tree that knows one class only ("every cell passable", "every cell a wall")
        is a constant claim: scored only where it claims to know, it would score perfectly, so
        it never gets in; nor does one whose leaves disown a class its root counts
        (:meth:`Tree.disowned`), vouched or not: leaves made to say another class where its
        samples are few would be scored where it is right and hide where it lies. One that
        knows every class of the buffer must tell them apart better
        than a constant guess (:meth:`_beats_guessing`). Its ``samples``, if it brings any,
        must agree with this learner's (:meth:`_samples_agree`). A ``vouched`` tree (one whose
        origin's claims have held, see :mod:`swarm.agent.reputation`) is spared these two
        tests, which judge it where it may never have been. It enters at the fitness it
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
        if verdicts is None:
            return "no evidence"
        if int((tree.counts[0] > 0).sum()) < 2:
            return "one class"  # a constant claim, whatever its score
        if tree.disowned(HELD):
            return "counts disagree"  # its root counts ground that its leaves do not
        known = [self._cidx.get(c, -1) for c, n in zip(tree.classes, tree.counts[0]) if n > 0]
        if (not vouched and np.isin(verdicts[1], known).all()
                and not self._beats_guessing(*verdicts)):
            return "no better than a guess"  # it knows all this ground, cannot tell it apart
        if (not vouched and samples is not None and len(samples[1])
                and not self._samples_agree(tree, *samples)):
            return "samples disagree"
        score = self._known_score(tree, *verdicts)
        weakest = int(np.argsort(-self._fitness, kind="stable")[-1])
        if score is None:
            return "no evidence"  # none of the buffer's samples is of a class it knows
        if not score > self._fitness[weakest]:
            return "not fitter"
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
            self._res.fill(weakest, Xg, tcls[np.asarray(y[:m], dtype=np.int64)])
        self._take_recent(weakest)
        return ADOPTED

    def _take_recent(self, i: int) -> None:
        """Tree i, just adopted, takes each recent sample with chance k / n_trees, as it would
        have as a member: into its reservoir and its node counts. A tree from a robot that never
        met this robot's ground would otherwise keep its sender's view of it (the sender's
        counts) and, being right on the common ground, outvote what this robot learned first."""
        n = self._recent.n
        if n == 0:
            return
        take = self._stream.numpy.random(n) < self.k / self.n_trees
        if not take.any():
            return
        Xg, yi = self._recent.X[:n][take], self._recent.y[:n][take]
        self._give_classes(i, set(yi.tolist()) - set(self._tcls[i].tolist()))
        node, path = self._pack.walk_paths(Xg, np.array([i]))
        rows = np.arange(yi.size)
        trees = np.full(yi.size, i)
        self._store(rows, trees, Xg, yi, node[:, 0] - self._pack.off[i])
        self._count(path, np.ones((yi.size, 1), dtype=bool), yi, trees=[i])

    def population(self) -> tuple[list[float], list[int], list[str]]:
        """Every tree's fitness, node count and origin, read where they live (no tree is made:
        the agent asks each telemetry tick)."""
        nodes = self._pack.meta[: self.n_trees, K.LIVE].tolist()
        return self._fitness.tolist(), nodes, list(self._origin)

    def stats(self) -> list[dict[str, Any]]:
        """Fitness, size, age and origin of every tree."""
        fitness, age, samples = self._fitness.tolist(), self._age.tolist(), self._res.n.tolist()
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
        rng = self._stream.numpy.bit_generator.state
        return {
            "params": self.get_params(),
            "rng": {"bit_generator": rng["bit_generator"], "state": _ints_to_str(rng)},
            "features": list(self._features),
            "classes": list(self._classes),
            "trees": [t.state() for t in self._trees],
            "fitness": self._fitness.copy(),
            "origin": list(self._origin),
            "age": self._age.copy(),
            "since_mut": self._since_mut.copy(),
            **self._res.state(),
            **self._recent.state(),
            "n_seen": self._n_seen,
        }

    @classmethod
    def from_state(cls, d: dict[str, Any]) -> EvolutionaryForest:
        """A forest that predicts and continues learning exactly as the one that made ``d``."""
        forest = cls(**d["params"])
        forest._stream.numpy.bit_generator.state = _str_to_ints(d["rng"]["state"])
        forest._features = list(d["features"])
        forest._fidx = {f: i for i, f in enumerate(forest._features)}
        forest._classes = list(d["classes"])
        forest._cidx = {c: i for i, c in enumerate(forest._classes)}
        trees = [Tree.from_state(s) for s in d["trees"]]
        forest._fitness = np.asarray(d["fitness"], np.float64).copy()
        forest._origin = list(d["origin"])
        forest._age = np.asarray(d["age"], np.int64).copy()
        forest._since_mut = np.asarray(d["since_mut"], np.int64).copy()
        G = len(forest._features)
        forest._res.load_state(d, G)
        forest._recent.load_state(d, G)
        forest._n_seen = int(d["n_seen"])
        forest._rebuild_pack(trees)
        return forest

    def __repr__(self) -> str:
        return f"EvolutionaryForest(seed={self.seed}, n_trees={self.n_trees}, seen={self._n_seen})"


def _squared_distances(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(len(A), len(B)) squared Euclidean distances between the rows of A and of B."""
    return np.maximum((A**2).sum(axis=1)[:, None] + (B**2).sum(axis=1)[None, :] - 2.0 * A @ B.T,
                      0.0)


def _key_columns(keys: tuple, fidx: dict[str, int], G: int):
    """For a dict's ``keys``: the order of its values that gives the forest's ``G`` columns
    (None unless it has each exactly once), and the columns of the keys the forest knows."""
    cols = np.array([fidx.get(k if type(k) is str else str(k), -1) for k in keys], dtype=np.int64)
    known = cols >= 0
    order = None
    if len(keys) == G and np.array_equal(np.sort(cols), np.arange(G)):
        order = np.argsort(cols)
    return order, cols[known], known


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
