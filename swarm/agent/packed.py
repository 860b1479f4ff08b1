"""The forest's trees packed: every tree's nodes in one segment of flat arrays, walked by kernels.

This is where the population's trees live while the forest learns (a :class:`~swarm.agent.tree.Tree`
of a member is made from its segment when asked for: :meth:`PackedForest.tree`). Nodes are
tree-local in their segment (tree ``i``'s node ``j`` is slot ``j`` of row ``i``); a *packed* node
id is ``off[i] + j``. One compiled walk (:func:`swarm.agent.kernels.walk`) serves every regime,
from one row through one tree to every cell of a map through every voter.

A tree keeps the slot numbering, capacity and renumberings a ``Tree`` would have (splits append
two slots, pruning orphans two until the next compaction), so that it grows exactly as the
``Tree`` would. ``vseg`` is the segment size of the former packed copy: a tree that outgrew it
compacted when loaded (:func:`swarm.agent.kernels.refresh`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from swarm.agent import kernels as K

if TYPE_CHECKING:
    from swarm.agent.tree import Tree

__all__ = ["PackedForest"]


class PackedForest:
    """Segments of ``seg`` node slots for ``n_trees`` trees over ``n_classes`` class columns."""

    def __init__(self, n_trees: int, vseg: int, n_classes: int, seg: int | None = None):
        P = n_trees
        self.seg = seg = max(seg or 0, 4 * vseg + 8)
        self.off = np.arange(P, dtype=np.int64) * seg
        self.nodes = np.full((4, P, seg), -1, dtype=np.int64)
        self.nodes[K.DEPTH] = 0
        self.thr = np.zeros((P, seg))
        self.counts = np.zeros((P, seg, n_classes))
        self.meta = np.zeros((P, 7), dtype=np.int64)
        self.meta[:, [K.SIZE, K.LIVE, K.CAP]] = 1, 1, 7
        self.meta[:, K.VERSION] = -1
        self.tcols = np.zeros((P, 8), dtype=np.int64)
        self.tcls = np.zeros((P, max(n_classes, 1)), dtype=np.int64)
        self.lcls = np.full((P, n_classes), -1, dtype=np.int64)
        self.features: list[list[str]] = [[] for _ in range(P)]
        self.classes: list[list[Any]] = [[] for _ in range(P)]
        self.vseg = np.array([vseg], dtype=np.int64)

    # ---------------------------------------------------------------- metadata
    def add_classes(self, n: int) -> None:
        """``n`` more (zero) class columns of the forest."""
        P = self.meta.shape[0]
        self.counts = np.concatenate([self.counts, np.zeros(self.counts.shape[:2] + (n,))], 2)
        self.lcls = np.concatenate([self.lcls, np.full((P, n), -1, dtype=np.int64)], 1)
        C = self.counts.shape[2]
        if self.tcls.shape[1] < C:
            self.tcls = np.concatenate([self.tcls, np.zeros((P, C - self.tcls.shape[1]),
                                                            dtype=np.int64)], 1)

    def add_class(self, i: int, label: Any, c: int) -> int:
        """Tree ``i`` learns of the forest's class ``c`` (``label``); returns its local index."""
        q = len(self.classes[i])
        self.classes[i].append(label)
        self.tcls[i, q] = c
        self.lcls[i, c] = q
        self.meta[i, K.NCLS] = q + 1
        return q

    def add_feature(self, i: int, name: str, col: int) -> None:
        """Tree ``i`` may use the forest's column ``col`` (``name``) as its last local feature."""
        q = len(self.features[i])
        if q >= self.tcols.shape[1]:
            self.tcols = np.concatenate([self.tcols, np.zeros_like(self.tcols)], 1)
        self.features[i].append(name)
        self.tcols[i, q] = col
        self.meta[i, K.NFEAT] = q + 1

    def cols(self, i: int) -> np.ndarray:
        """Tree ``i``'s global feature columns, in its local order."""
        return self.tcols[i, : self.meta[i, K.NFEAT]]

    def tree_classes(self, i: int) -> np.ndarray:
        """Tree ``i``'s global classes, in its local order."""
        return self.tcls[i, : self.meta[i, K.NCLS]]

    # ------------------------------------------------------------------- trees
    def fits(self, tree: Tree) -> bool:
        """Whether the segments have room for ``tree`` as it may grow (up to four times its live
        nodes or its capacity, whichever is larger)."""
        return max(tree.capacity, 4 * tree.n_nodes + 4, tree.size + 2) <= self.seg

    def load(self, i: int, tree: Tree, cols: np.ndarray, tcls: np.ndarray) -> None:
        """Tree ``i`` becomes ``tree`` (its columns ``cols`` and classes ``tcls`` as global
        indices), slot for slot; it must fit (:meth:`fits`)."""
        n = tree.size
        self.features[i] = list(tree.features)
        self.classes[i] = list(tree.classes)
        self.tcols[i] = 0
        if cols.size > self.tcols.shape[1]:
            self.tcols = np.concatenate([self.tcols, np.zeros((self.tcols.shape[0], cols.size),
                                                              dtype=np.int64)], 1)
        self.tcols[i, : cols.size] = cols
        self.lcls[i] = -1
        self.lcls[i, tcls] = np.arange(tcls.size)
        self.tcls[i, : tcls.size] = tcls
        self.nodes[:, i] = -1
        self.nodes[K.DEPTH, i] = 0
        self.nodes[K.FEAT, i, :n] = tree.feature
        self.nodes[K.LEFT, i, :n] = tree.left
        self.nodes[K.RIGHT, i, :n] = tree.right
        self.nodes[K.DEPTH, i, :n] = tree.node_depth
        self.thr[i] = 0.0
        self.thr[i, :n] = tree.threshold
        self.counts[i] = 0.0
        if tcls.size:
            block = np.zeros((n, self.counts.shape[2]))
            block[:, tcls] = tree.counts
            self.counts[i, :n] = block
        self.meta[i, :6] = (n, tree.n_nodes, tree.capacity, tree.renumberings,
                            cols.size, tcls.size)

    def write_structure(self, i: int, tree: Tree) -> None:
        """Tree ``i``'s splits (not counts) become those of ``tree``, its copy pruned in place."""
        n = tree.size
        self.nodes[K.FEAT, i, :n] = tree.feature
        self.nodes[K.LEFT, i, :n] = tree.left
        self.nodes[K.RIGHT, i, :n] = tree.right
        self.thr[i, :n] = tree.threshold
        self.meta[i, K.LIVE] = tree.n_nodes

    def tree(self, i: int) -> Tree:
        """Tree ``i`` as a :class:`Tree` (a copy: the same slots, capacity and renumberings)."""
        from swarm.agent.tree import Tree  # the tree module grows trees with this pack

        n, live, cap, renum = (int(v) for v in self.meta[i, :4])
        state = {"features": self.features[i], "classes": self.classes[i],
                 "feature": self.nodes[K.FEAT, i, :n], "threshold": self.thr[i, :n],
                 "left": self.nodes[K.LEFT, i, :n], "right": self.nodes[K.RIGHT, i, :n],
                 "depth": self.nodes[K.DEPTH, i, :n],
                 "counts": self.counts[i, :n][:, self.tree_classes(i)], "n_live": live}
        return Tree.from_state(state, capacity=cap, renumberings=renum)

    def refresh(self, i: int, max_nodes: int) -> None:
        K.refresh(self.nodes, self.thr, self.counts, self.meta, i, self.vseg, max_nodes)

    # ------------------------------------------------------------------ walks
    def walk_paths(self, Xg: np.ndarray, trees: np.ndarray) -> tuple[np.ndarray, list]:
        """Packed leaf each row reaches in each of ``trees`` (n, len(trees)), and the packed nodes
        of every level on the way (a leaf repeats once reached)."""
        steps = K.paths(Xg, trees, self.nodes, self.thr, self.tcols, self.meta)
        steps += self.off[trees]
        return steps[-1], list(steps)

    def vote(self, Xg: np.ndarray, fitness: np.ndarray, n_voters: int,
             class_quorum: float, near: tuple | None = None) -> np.ndarray:
        """The soft vote of the ``n_voters`` fittest trees weighted by their fitness, class by
        class among the voters that have seen the class (a class known to less than
        ``class_quorum`` of the weight counts in proportion); rows normalised over the classes.
        ``near``: the reservoirs' looks and sizes, h and each tree's origin (a number), to weigh
        each voter by its origin's nearness too (:func:`swarm.agent.kernels.vote_near`)."""
        if near is None:
            votes = K.vote_fittest(Xg, fitness, n_voters, class_quorum, self.nodes, self.thr,
                                   self.tcols, self.counts)
        else:
            resX, resn, h, origin = near
            voters, w = K.fittest(fitness, n_voters)
            group = np.ascontiguousarray(origin[voters], dtype=np.int64)
            S, which, starts = K.near_samples(resX, resn, voters, group, int(origin.max()) + 1)
            votes = K.vote_near(Xg, voters, w, S, which, starts, group, h, class_quorum,
                                self.nodes, self.thr, self.tcols, self.counts)
        if votes.shape[1] <= K.FEW:
            return votes
        s = votes.sum(axis=1, keepdims=True)
        return np.divide(votes, s, out=np.full(votes.shape, 1.0 / votes.shape[1]), where=s > 0)
