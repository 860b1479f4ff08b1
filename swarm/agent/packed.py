"""The forest's packed inference: every tree's nodes in fixed segments of flat arrays.

Walking all trees of a population at once, or a few rows through a few trees, is the forest's hot
path. Each regime has its walk: a few rows walk in Python over list mirrors of the arrays (cheaper
than numpy's per-call overhead), a batch moves only the (row, tree) pairs not yet at a leaf, and
many rows (a belief over every cell) walk each tree node by node with boolean masks of the rows.
All give the same leaves. Node ids are *packed*: tree ``i``'s node ``j`` is ``off[i] + j``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["PackedForest"]

PY_WALK = 64  # (rows x trees) at most for which a Python walk beats the vectorized one
MASK_ROWS = 1024  # rows from which a walk node by node with row masks beats the active walk
MASK_CHUNK = 1 << 15  # rows walked together by masks (bounds their memory)


class PackedForest:
    """Segments of ``seg`` node slots per tree: split column (global), threshold, packed children,
    leaf flags and class counts (global class columns)."""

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

    def add_classes(self, n: int) -> None:
        """``n`` more (zero) class columns."""
        self.counts = np.concatenate([self.counts, np.zeros((self.counts.shape[0], n))], 1)

    def make_room(self, tree) -> bool:
        """Whether ``tree`` fits a segment, after compacting it if it has to."""
        if tree.size > self.seg:
            tree.compact()
        return tree.size <= self.seg

    def load(self, i: int, tree, cols: np.ndarray, tcls: np.ndarray) -> None:
        """Copy ``tree`` (its columns ``cols`` and classes ``tcls`` as global indices) into
        segment ``i``; it must fit (:meth:`make_room`)."""
        o, n, s = int(self.off[i]), tree.size, self.seg
        local = np.arange(s, dtype=np.int64)
        feat = tree.feature
        internal = feat >= 0
        f = np.zeros(s, dtype=np.int64)
        t = np.full(s, np.inf)
        lft = local.copy()
        rgt = local.copy()
        if internal.any():
            f[:n][internal] = cols[feat[internal]]
            t[:n][internal] = tree.threshold[internal]
            lft[:n][internal] = tree.left[internal]
            rgt[:n][internal] = tree.right[internal]
        self.f[o : o + s] = f
        self.t[o : o + s] = t
        self.l[o : o + s] = lft + o
        self.r[o : o + s] = rgt + o
        self.leaf[o : o + s] = True
        self.leaf[o : o + n][internal] = False
        self.counts[o : o + s] = 0.0
        if len(tree.classes):
            self.counts[o : o + n, tcls] = tree.counts
        self.depth[i] = int(tree.node_depth.max())
        self.pf[o : o + s] = np.where(self.leaf[o : o + s], -1, f).tolist()
        self.pt[o : o + s] = t.tolist()
        self.pl[o : o + s] = (lft + o).tolist()
        self.pr[o : o + s] = (rgt + o).tolist()

    # ------------------------------------------------------------------ walks
    def walk_paths(self, Xg: np.ndarray, trees: np.ndarray) -> tuple[np.ndarray, list]:
        """Packed leaf each row reaches in each of ``trees`` (n, len(trees)), and the packed nodes
        of every level on the way (a leaf repeats once reached)."""
        node = np.repeat(self.off[trees][None, :], Xg.shape[0], axis=0)
        rows = np.arange(Xg.shape[0])[:, None]
        path = [node]
        if Xg.shape[1] == 0:
            return node, path
        for _ in range(int(self.depth[trees].max())):
            if self.leaf[node].all():
                break
            go_left = Xg[rows, self.f[node]] <= self.t[node]
            node = np.where(go_left, self.l[node], self.r[node])
            path.append(node)
        return node, path

    def walk(self, Xg: np.ndarray, trees: np.ndarray) -> np.ndarray:
        """Packed leaf each row reaches in each of ``trees``: (n, len(trees))."""
        if Xg.shape[1] == 0:
            return np.repeat(self.off[trees][None, :], Xg.shape[0], axis=0)
        if Xg.shape[0] >= MASK_ROWS:
            blocks = range(0, Xg.shape[0], MASK_CHUNK)
            return np.vstack([self._walk_masks(Xg[b : b + MASK_CHUNK], trees) for b in blocks])
        return self._walk_active(Xg, np.repeat(self.off[trees][None, :], Xg.shape[0], axis=0))

    def _walk_active(self, Xg: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Moving on only the (row, tree) pairs not yet at a leaf: most reach theirs well before
        the deepest one does."""
        node = start.ravel().copy()
        n_features = Xg.shape[1]
        base = np.repeat(np.arange(Xg.shape[0]) * n_features, start.shape[1])
        flat = Xg.ravel()
        active = np.flatnonzero(~self.leaf[node])
        while active.size:
            at = node[active]
            nxt = np.where(flat[base[active] + self.f[at]] <= self.t[at], self.l[at], self.r[at])
            node[active] = nxt
            active = active[~self.leaf[nxt]]
        return node.reshape(start.shape)

    def _walk_masks(self, Xg: np.ndarray, trees: np.ndarray) -> np.ndarray:
        """Each tree node by node, a boolean mask of the rows at each node (a few cheap calls per
        node instead of gathers per row)."""
        pf, pt, pl, pr = self.pf, self.pt, self.pl, self.pr
        cols = np.ascontiguousarray(Xg.T)
        node = np.empty((trees.size, Xg.shape[0]), dtype=np.int64)
        for q, i in enumerate(trees.tolist()):
            o = int(self.off[i])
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

    def walk_few(self, Xg: np.ndarray, trees: Sequence[int], inbag: np.ndarray | None = None):
        """The Python walk of a few rows: packed leaf (n, len(trees)) and, for the (row, tree)
        pairs ``inbag`` marks (over all trees), the tree-local nodes on the path."""
        pf, pt, pl, pr = self.pf, self.pt, self.pl, self.pr
        offs = [int(self.off[i]) for i in trees]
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

    # ------------------------------------------------------------------- vote
    def vote(
        self, Xg: np.ndarray, voters: np.ndarray, w: np.ndarray, class_quorum: float
    ) -> np.ndarray:
        """The fitness-weighted (``w``) soft vote of ``voters``, class by class among the voters
        that have seen the class (a class known to less than ``class_quorum`` of the weight
        counts in proportion); rows normalised over the classes."""
        C = self.counts.shape[1]
        if Xg.shape[0] * voters.size <= PY_WALK:
            node, _ = self.walk_few(Xg, voters.tolist())
        else:
            node = self.walk(Xg, voters)
        # per voter node: its class shares times the tree's weight, that weight again for each
        # class the tree knows (a tree votes on a class only if it has seen it: not knowing is
        # not evidence against), and the weight alone; then one gather of the nodes reached
        seg = np.arange(self.seg)
        nodes = (self.off[voters][:, None] + seg[None, :]).ravel()
        c = self.counts[nodes]
        total = c.sum(axis=1, keepdims=True)
        wn = np.repeat(w, self.seg)[:, None] * (total > 0)
        knows = np.repeat(self.counts[self.off[voters]] > 0, self.seg, axis=0)
        table = np.zeros((self.counts.shape[0], 2 * C + 1))
        table[nodes] = np.hstack([c / np.where(total > 0, total, 1.0) * wn, wn * knows, wn])
        # (n, 2C + 1): voter by voter, the additions (and their order) of table[node].sum(axis=1)
        summed = np.take(table, node[:, 0], axis=0)
        for v in range(1, voters.size):
            summed += np.take(table, node[:, v], axis=0)
        votes, weight, everyone = summed[:, :C], summed[:, C : 2 * C], summed[:, 2 * C :]
        weight = np.maximum(weight, class_quorum * everyone)
        votes = np.divide(votes, weight, out=np.zeros(weight.shape), where=weight > 0)
        s = votes.sum(axis=1, keepdims=True)
        return np.divide(votes, s, out=np.full(votes.shape, 1.0 / C), where=s > 0)
