"""The split cache: directed mutation without re-searching what did not change.

For every tree it keeps the leaf each reservoir sample sits in (``Reservoirs.leaf``), each leaf's
best split, and the leaves whose samples changed since (a sample arrived or was evicted, the leaf
is new, the tree gained a feature or class). A grow re-searches only those leaves and finds the
split a full search would; the trees due to grow at one step search their changed leaves
together first (:func:`swarm.agent.kernels.prefetch`). Growing runs in the kernels
(:func:`swarm.agent.kernels.mutate`); pruning, rarer, here.
"""

from __future__ import annotations

import numpy as np

from swarm.agent import kernels as K
from swarm.agent.builder import TreeBuilder, xlogx_table
from swarm.agent.packed import PackedForest
from swarm.agent.reservoir import Marks, Reservoirs

__all__ = ["SplitCache"]


class SplitCache:
    """Cached best splits of the trees of ``pack`` whose samples are in ``res``."""

    def __init__(self, pack: PackedForest, res: Reservoirs, builder: TreeBuilder) -> None:
        self.res = res
        self.builder = builder
        self.resize(pack)
        self.flags[K.DIRTY, :, 0] = True

    def resize(self, pack: PackedForest) -> None:
        """Follow the pack's segments and classes (a bigger pack keeps what is cached)."""
        self.pack = pack
        P, S = pack.meta.shape[0], pack.seg
        C = pack.counts.shape[2]
        old = getattr(self, "flags", None)
        flags = np.zeros((2, P, S), dtype=bool)
        bestf = np.zeros((2, P, S))
        bestj = np.zeros((P, S), dtype=np.int64)
        bestc = np.zeros((2, P, S, C))
        if old is not None:
            s, c = min(S, old.shape[2]), min(C, self.bestc.shape[3])
            flags[:, :, :s] = old[:, :, :s]
            bestf[:, :, :s] = self.bestf[:, :, :s]
            bestj[:, :s] = self.bestj[:, :s]
            bestc[:, :, :s, :c] = self.bestc[:, :, :s, :c]
        self.flags, self.bestf, self.bestj, self.bestc = flags, bestf, bestj, bestc

    def state(self) -> tuple:
        """The arrays the kernels grow trees with."""
        pk, res, b = self.pack, self.res, self.builder
        return (pk.nodes, pk.thr, pk.counts, pk.meta, pk.tcols, pk.tcls, pk.lcls, self.flags,
                self.bestf, self.bestj, self.bestc, res.X, res.y, res.n, res.leaf,
                xlogx_table(res.size + 1), int(b.max_depth), int(b.min_samples_leaf))

    def mark(self, marks: Marks) -> None:
        """The leaves whose samples changed (from :meth:`Reservoirs.store`)."""
        trees, leaves = marks
        self.flags[K.DIRTY, trees, leaves] = True

    def invalidate(self, i: int) -> None:
        """Forget tree i's cached splits (its features or classes changed)."""
        K.invalidate(self.pack.nodes, self.pack.meta, self.flags, i)

    def forget(self, i: int) -> None:
        """Tree i is new or was changed outside the cache: find its leaves again when used."""
        self.pack.meta[i, K.VERSION] = -1

    def sync(self, i: int) -> None:
        pk, res = self.pack, self.res
        K.sync(pk.nodes, pk.thr, pk.tcols, pk.meta, self.flags, res.X, res.n, res.leaf, i)

    def prune(self, i: int, budget: int) -> None:
        """Collapse least-gain nodes of tree ``i`` until it is within ``budget`` nodes."""
        self.sync(i)
        tree = self.pack.tree(i)
        leaf_of = self.res.leaf[i, : int(self.res.n[i])]
        valid, dirty = self.flags[K.VALID, i], self.flags[K.DIRTY, i]
        while tree.n_nodes > budget:
            pruned = self.builder.prune(tree)
            if pruned is None:
                break
            node, left, right = pruned
            leaf_of[(leaf_of == left) | (leaf_of == right)] = node
            valid[[left, right]] = False
            dirty[node] = True
        self.pack.write_structure(i, tree)
