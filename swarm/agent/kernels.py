"""The forest's hot paths as compiled kernels (numba, ``cache=True``: compiled once per machine).

One walk (:func:`walk`) serves every regime: a sample routed to every tree, a reservoir re-sorted
into its leaves, a belief over every cell. Besides it: routing a batch with its out-of-bag scores
(:func:`route`), storing it into the reservoirs and counting it along its paths (:func:`store`),
the split search (:func:`best_split`, one group of rows) and directed mutation's grow rounds with
the split cache (:func:`mutate`), compaction, and the vote (:func:`vote`; by nearness too,
:func:`vote_near`).

The arithmetic is numpy's, operation for operation, so that results are the same to the bit as
the numpy code these kernels replaced: sums run in numpy's order (left to right over a few
columns or rows), and every logarithm or power comes from a table numpy computed (numpy's
``log2`` and ``power`` differ in the last bit from the C library's on machines with AVX-512).

The arrays (see :class:`swarm.agent.packed.PackedForest` and :mod:`swarm.agent.splitcache`):

- ``nodes`` int64 (4, P, seg): local split feature (-1 leaf, -2 orphan), left, right, depth;
- ``thr`` (P, seg), ``counts`` (P, seg, C) in the forest's class columns;
- ``meta`` int64 (P, 7): slots used, live nodes, capacity, renumberings, number of features,
  number of classes, and the renumberings the split cache found its leaves at;
- ``tcols`` (P, *) global column of each local feature, ``tcls`` (P, *) global class of each
  local class, ``lcls`` (P, C) local class of each global class (-1: unknown to the tree);
- the split cache: ``flags`` bool (2, P, seg) (best split known, leaf changed), ``bestf``
  (2, P, seg) (gain * |S_leaf|, threshold), ``bestj`` (P, seg), ``bestc`` (2, P, seg, C) the
  children's counts in the tree's class order;
- the reservoirs: ``resX`` (P, R, G), ``resy`` (P, R), ``resn`` (P), ``resleaf`` (P, R).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FEAT, LEFT, RIGHT, DEPTH = 0, 1, 2, 3
SIZE, LIVE, CAP, RENUM, NFEAT, NCLS, VERSION = 0, 1, 2, 3, 4, 5, 6
VALID, DIRTY = 0, 1
GAIN, THRESHOLD = 0, 1

FEW = 7  # classes up to which numpy sums a row left to right (pairwise from 8 on)

jit = njit(cache=True, nogil=True, error_model="numpy")  # IEEE division, no Python checks


# ------------------------------------------------------------------------ random draws
# numpy's PCG64 (XSL-RR) and its uniform and bounded-integer draws, on a swarm.agent.stream state
# (uint64[6]: state high, low, increment high, low, whether a 32-bit half is kept, that half)
_MUL_HI = np.uint64(2549297995355413924)
_MUL_LO = np.uint64(4865540595714422341)
_LOW32 = np.uint64(0xFFFFFFFF)


@jit
def _next64(st):
    a, b = st[1], _MUL_LO  # the low halves' full 128-bit product, from 32-bit parts
    a0, a1, b0, b1 = a & _LOW32, a >> np.uint64(32), b & _LOW32, b >> np.uint64(32)
    p0, p1, p2 = a0 * b0, a0 * b1, a1 * b0
    mid = (p0 >> np.uint64(32)) + (p1 & _LOW32) + (p2 & _LOW32)
    lo = (p0 & _LOW32) | (mid << np.uint64(32))
    hi = a1 * b1 + (p1 >> np.uint64(32)) + (p2 >> np.uint64(32)) + (mid >> np.uint64(32))
    hi += st[0] * _MUL_LO + st[1] * _MUL_HI
    low = lo + st[3]
    st[0] = hi + st[2] + (np.uint64(1) if low < lo else np.uint64(0))
    st[1] = low
    x, rot = st[0] ^ st[1], st[0] >> np.uint64(58)
    return (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))


@jit
def _next32(st):
    if st[4]:
        st[4] = np.uint64(0)
        return st[5]
    v = _next64(st)
    st[4], st[5] = np.uint64(1), v >> np.uint64(32)
    return v & _LOW32


@jit
def uniforms(st, out):
    """Fill ``out`` as ``Generator.random(out.shape)`` would."""
    flat = out.reshape(-1)
    for i in range(flat.size):
        flat[i] = np.float64(_next64(st) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit
def slots(st, R, n):
    """``Generator.integers(0, R, size=n)`` (2 <= R < 2**32: Lemire's method on 32-bit
    draws, as numpy does)."""
    out = np.empty(n, np.int64)
    excl = np.uint64(R)
    for i in range(n):
        m = _next32(st) * excl
        if (m & _LOW32) < excl:
            floor = (_LOW32 - (excl - np.uint64(1))) % excl
            while (m & _LOW32) < floor:
                m = _next32(st) * excl
        out[i] = np.int64(m >> np.uint64(32))
    return out


# --------------------------------------------------------------------------------- walking
@jit
def leaves(feature, threshold, left, right, X):
    """The leaf each row of ``X`` (float64) reaches in one tree's node arrays; NaN goes right."""
    out = np.zeros(X.shape[0], dtype=np.int64)
    for r in range(X.shape[0]):
        node = 0
        f = feature[0]
        while f >= 0:
            if X[r, f] <= threshold[node]:
                node = left[node]
            else:
                node = right[node]
            f = feature[node]
        out[r] = node
    return out


@jit
def depths(feature, left, right, depth):
    """Fill ``depth`` of a tree whose parents come before their children."""
    for i in range(feature.shape[0]):
        if feature[i] >= 0:
            depth[left[i]] = depth[i] + 1
            depth[right[i]] = depth[i] + 1


@jit
def walk(nodes, thr, tcols, i, x):
    """The local leaf row ``x`` (global columns) reaches in tree ``i``; NaN goes right."""
    node = 0
    f = nodes[FEAT, i, 0]
    while f >= 0:
        if x[tcols[i, f]] <= thr[i, node]:
            node = nodes[LEFT, i, node]
        else:
            node = nodes[RIGHT, i, node]
        f = nodes[FEAT, i, node]
    return node


@jit
def paths(X, trees, nodes, thr, tcols, meta):
    """Local node of every row in each of ``trees`` at each level (a leaf repeats once reached):
    (depth + 1, n, len(trees))."""
    D = 0
    for q in range(trees.size):
        i = trees[q]
        for s in range(meta[i, SIZE]):
            if nodes[FEAT, i, s] != -2:
                D = max(D, nodes[DEPTH, i, s])
    out = np.empty((D + 1, X.shape[0], trees.size), np.int64)
    for r in range(X.shape[0]):
        for q in range(trees.size):
            i = trees[q]
            node = 0
            for d in range(D + 1):
                out[d, r, q] = node
                f = nodes[FEAT, i, node]
                if f >= 0:
                    if X[r, tcols[i, f]] <= thr[i, node]:
                        node = nodes[LEFT, i, node]
                    else:
                        node = nodes[RIGHT, i, node]
    return out


# ------------------------------------------------------------------------ learning a batch
@jit
def route(X, y, st, k, nodes, thr, tcols, counts, lcls, fitness, a, powtab, resn, R):
    """Steps 2 and 3 for a batch: each row draws a uniform per tree (from the stream state
    ``st``) and the ``k`` trees of smallest draw take it (in-bag); every tree's leaf for each
    row; F <- a F' + (1 - a) F for the out-of-bag rows, in order (the trees as the batch found
    them). Returns (inbag, leaf, whether an in-bag tree lacks a row's class, the reservoir slots
    that in-bag rows evict where the reservoir is full, drawn after the uniforms)."""
    n, P = y.size, fitness.size
    rand = np.empty((n, P))
    uniforms(st, rand)
    inbag = np.zeros((n, P), np.bool_)
    leaf = np.empty((n, P), np.int64)
    correct = np.zeros((n, P), np.bool_)
    missing = False
    for r in range(n):
        order = np.argsort(rand[r])
        for q in range(k):
            inbag[r, order[q]] = True
        for i in range(P):
            nd = walk(nodes, thr, tcols, i, X[r])
            leaf[r, i] = nd
            correct[r, i] = _predicted(counts, i, nd) == y[r]
            if inbag[r, i] and lcls[i, y[r]] < 0:
                missing = True
    _score(inbag, correct, fitness, a, powtab)
    draws = 0
    for i in range(P):
        c = 0
        for r in range(n):
            c += inbag[r, i]
        draws += max(0, c - max(0, R - resn[i]))
    return inbag, leaf, missing, slots(st, R, draws)


@jit
def _predicted(counts, i, nd):
    """The leaf's most counted class (the first of equals), -1 for an empty leaf."""
    best = 0
    top = counts[i, nd, 0]
    for c in range(1, counts.shape[2]):
        if counts[i, nd, c] > top:
            top = counts[i, nd, c]
            best = c
    return best if top > 0 else -1


@jit
def _score(inbag, correct, fitness, a, powtab):
    n, P = inbag.shape
    for i in range(P):
        if n == 1:
            if not inbag[0, i]:
                fitness[i] = (1.0 - a) * fitness[i] + a * (1.0 if correct[0, i] else 0.0)
            continue
        after = 0
        for r in range(n):
            after += not inbag[r, i]
        total = after
        gain = 0.0
        for r in range(n):
            oob = not inbag[r, i]
            after -= oob
            gain = gain + (a * powtab[after] if oob and correct[r, i] else 0.0)
        fitness[i] = powtab[total] * fitness[i] + gain


@jit
def store(inbag, leaf, X, y, draws, resX, resy, resn, resleaf, flags, counts, nodes, thr, tcols,
          since_mut):
    """Step 2: rows into their trees' reservoirs (a full one loses a slot drawn in ``draws``),
    the leaves whose samples changed marked, and each row counted along its path."""
    n, P = inbag.shape
    R = resy.shape[1]
    slots = np.empty((n, P), np.int64)
    d = 0
    for i in range(P):  # evictions are read before any slot is written
        fill = resn[i]
        for r in range(n):
            if inbag[r, i]:
                s = fill
                fill += 1
                if s >= R:
                    s = draws[d]
                    d += 1
                    flags[DIRTY, i, resleaf[i, s]] = True
                slots[r, i] = s
    for i in range(P):
        got = 0
        for r in range(n):
            if not inbag[r, i]:
                continue
            got += 1
            s = slots[r, i]
            resX[i, s] = X[r]
            resy[i, s] = y[r]
            resleaf[i, s] = leaf[r, i]
            flags[DIRTY, i, leaf[r, i]] = True
            _count(nodes, thr, tcols, counts, i, X[r], y[r])
        resn[i] = min(resn[i] + got, R)
        since_mut[i] += got


@jit
def _count(nodes, thr, tcols, counts, i, x, c):
    node = 0
    counts[i, 0, c] += 1.0
    f = nodes[FEAT, i, 0]
    while f >= 0:
        node = nodes[LEFT, i, node] if x[tcols[i, f]] <= thr[i, node] else nodes[RIGHT, i, node]
        counts[i, node, c] += 1.0
        f = nodes[FEAT, i, node]


# ------------------------------------------------------------------------- split search
@jit
def _class_sum(table, cnt, n_cls):
    """``table[cnt].sum()`` in numpy's order (left to right)."""
    s = table[cnt[0]]
    for c in range(1, n_cls):
        s = s + table[cnt[c]]
    return s


@jit
def _sort(v, order):
    """``order`` becomes an argsort of ``v``, NaN last (the order of equal values is free):
    insertion for a few values, numpy's sort beyond."""
    m = v.size
    if m > 64:
        order[:] = np.argsort(v)
        return
    for p in range(m):
        q, x = p, v[p]
        k = p - 1
        while k >= 0 and (v[order[k]] > x or (np.isnan(v[order[k]]) and not np.isnan(x))):
            order[k + 1] = order[k]
            k -= 1
        order[k + 1] = q


@jit
def best_split(V, yg, n_cls, msl, table, lc, rc):
    """:func:`best_split_in` with its own scratch arrays."""
    m = yg.size
    return best_split_in(V, yg, n_cls, msl, table, lc, rc, np.empty(m, np.int64),
                         np.zeros(n_cls, np.int64), np.zeros(n_cls, np.int64),
                         np.zeros(n_cls, np.int64))


@jit
def best_split_in(V, yg, n_cls, msl, table, lc, rc, order, tot, cl, cr):
    """The best split of one group of rows ``V`` (f, m: a column per row) with labels ``yg``
    (0..n_cls-1): highest
    ``gain * m`` (``H(S) - P(S_l|S) H(S_l) - P(S_r|S) H(S_r)`` times m), then lowest column,
    then lowest threshold; at least ``msl`` rows a side, between two distinct finite values
    (NaN goes right). Returns (gain * m, column, threshold), column -1 if none; fills the
    children's class counts ``lc``, ``rc``. ``table[x]`` is numpy's ``x * log2(max(x, 1))``.
    ``order`` (m), ``tot``, ``cl``, ``cr`` (n_cls) are scratch."""
    F, m = V.shape
    order = order[:m]
    tot[:] = 0
    for r in range(m):
        tot[yg[r]] += 1
    parent = table[m] - _class_sum(table, tot, n_cls)
    best_w, best_j, best_thr = -np.inf, -1, 0.0
    msl = max(msl, 1)
    right0 = _class_sum(table, tot, n_cls)
    eps = 1e-9 + 16.0 * m * (table[m] + 1.0) * 2.0**-52  # bounds the drift of sums by differences
    for j in range(F):
        v = V[j]
        _sort(v, order)
        cl[:] = 0
        top, top_p = -np.inf, -1
        sums = right0  # the class sums kept up to date by differences: within eps of the exact
        for p in range(m - 1):
            c = yg[order[p]]
            cl[c] += 1
            sums += (table[cl[c]] - table[cl[c] - 1]) + (table[tot[c] - cl[c]]
                                                         - table[tot[c] - cl[c] + 1])
            nl = p + 1
            nr = m - nl
            cur, nxt = v[order[p]], v[order[p + 1]]
            if np.isnan(cur):
                break
            if nl < msl or nr < msl or not (cur < nxt or np.isnan(nxt)):
                continue
            if sums + ((parent - table[nl]) - table[nr]) < max(top, best_w) - eps:
                continue  # cannot be the best: its exact gain is below what is found
            for q in range(n_cls):
                cr[q] = tot[q] - cl[q]
            w = _class_sum(table, cl, n_cls) + _class_sum(table, cr, n_cls)
            w = w + ((parent - table[nl]) - table[nr])
            w = max(w, 0.0)
            if w > top:
                top, top_p = w, p
        if top > best_w:
            best_w, best_j = top, j
            lo, hi = v[order[top_p]], v[order[top_p + 1]]
            mid = (lo + hi) / 2.0
            best_thr = lo if np.isnan(hi) else (mid if mid < hi else lo)
            lc[:] = 0.0
            for p in range(top_p + 1):
                lc[yg[order[p]]] += 1.0
            for c in range(n_cls):
                rc[c] = tot[c] - lc[c]
    return best_w, best_j, best_thr


@jit
def search_groups(V, y, starts, ends, n_cls, msl, table):
    """:func:`best_split` of every group ``V[:, starts[g]:ends[g]]`` (``V``: a column per row):
    (gain * m, column, threshold, left counts, right counts), column -1 where a group does not
    split."""
    G = starts.size
    gain = np.empty(G)
    col = np.empty(G, np.int64)
    t = np.empty(G)
    lc = np.zeros((G, n_cls))
    rc = np.zeros((G, n_cls))
    for g in range(G):
        s, e = starts[g], ends[g]
        gain[g], col[g], t[g] = best_split(V[:, s:e], y[s:e], n_cls, msl, table, lc[g], rc[g])
    return gain, col, t, lc, rc


# ------------------------------------------------------------------ the tree's structure
@jit
def compact(nodes, thr, counts, meta, i, new_index):
    """Renumber tree ``i``'s live nodes breadth-first (``new_index``: old slot -> new, -1 for an
    orphan), as :meth:`swarm.agent.tree.Tree.compact` does."""
    n = meta[i, SIZE]
    order = np.empty(n, np.int64)
    order[0] = 0
    head, tail = 0, 1
    while head < tail:
        nd = order[head]
        head += 1
        if nodes[LEFT, i, nd] >= 0:
            order[tail] = nodes[LEFT, i, nd]
            order[tail + 1] = nodes[RIGHT, i, nd]
            tail += 2
    new_index[:n] = -1
    for q in range(tail):
        new_index[order[q]] = q
    moved = nodes[:, i, :n].copy()
    t = thr[i, :n].copy()
    c = counts[i, :n].copy()
    for q in range(tail):
        o = order[q]
        nodes[FEAT, i, q] = moved[FEAT, o]
        nodes[DEPTH, i, q] = moved[DEPTH, o]
        thr[i, q] = t[o]
        counts[i, q] = c[o]
        nodes[LEFT, i, q] = new_index[moved[LEFT, o]] if moved[LEFT, o] >= 0 else -1
        nodes[RIGHT, i, q] = new_index[moved[RIGHT, o]] if moved[RIGHT, o] >= 0 else -1
    for q in range(tail, n):
        nodes[FEAT, i, q] = nodes[LEFT, i, q] = nodes[RIGHT, i, q] = -1
        counts[i, q] = 0.0
    meta[i, SIZE] = meta[i, LIVE] = tail
    meta[i, RENUM] += 1


@jit
def split(nodes, thr, counts, meta, tcls, i, node, j, t, lc, rc):
    """Leaf ``node`` of tree ``i`` splits on local column ``j`` at ``t`` into two new leaves
    counting ``lc`` and ``rc`` (the tree's class order). Like ``Tree.split``, a tree out of
    capacity first compacts if most of its slots are orphans, else doubles its capacity."""
    n = meta[i, SIZE]
    if n + 2 > meta[i, CAP]:
        if n - meta[i, LIVE] > meta[i, LIVE]:
            new_index = np.empty(n, np.int64)
            compact(nodes, thr, counts, meta, i, new_index)
            node = new_index[node]
            n = meta[i, SIZE]
        if n + 2 > meta[i, CAP]:
            meta[i, CAP] = max(n + 2, 2 * meta[i, CAP])
    if n + 2 > nodes.shape[2]:
        raise ValueError("tree segment overflow")
    meta[i, SIZE] = n + 2
    meta[i, LIVE] += 2
    nodes[FEAT, i, node] = j
    thr[i, node] = t
    nodes[LEFT, i, node] = n
    nodes[RIGHT, i, node] = n + 1
    for child in (n, n + 1):
        nodes[FEAT, i, child] = nodes[LEFT, i, child] = nodes[RIGHT, i, child] = -1
        thr[i, child] = 0.0
        nodes[DEPTH, i, child] = nodes[DEPTH, i, node] + 1
        counts[i, child] = 0.0
        c = lc if child == n else rc
        for q in range(meta[i, NCLS]):
            counts[i, child, tcls[i, q]] = c[q]


@jit
def refresh(nodes, thr, counts, meta, i, vseg, max_nodes):
    """What loading tree ``i`` into the former packed inference did to it: a tree larger than
    the segment (``vseg[0]`` slots) compacted, and if still larger, every segment grew."""
    if meta[i, SIZE] > vseg[0]:
        compact(nodes, thr, counts, meta, i, np.empty(meta[i, SIZE], np.int64))
    if meta[i, SIZE] > vseg[0]:
        vseg[0] = max(meta[i, SIZE], 2 * vseg[0], max_nodes + 2, meta[:, SIZE].max())


# ------------------------------------------------------------------------ the split cache
@jit
def sync(nodes, thr, tcols, meta, flags, resX, resn, resleaf, i):
    """Tree ``i``'s reservoir samples re-sorted into its leaves if its nodes were renumbered
    since (or it is new), and its cached splits forgotten (every live leaf to search)."""
    if meta[i, VERSION] == meta[i, RENUM]:
        return
    for s in range(resn[i]):
        resleaf[i, s] = walk(nodes, thr, tcols, i, resX[i, s])
    invalidate(nodes, meta, flags, i)
    meta[i, VERSION] = meta[i, RENUM]


@jit
def invalidate(nodes, meta, flags, i):
    flags[:, i] = False
    for s in range(meta[i, SIZE]):
        if nodes[FEAT, i, s] == -1:
            flags[DIRTY, i, s] = True


@jit
def _take_dirty(nodes, meta, flags, i, max_depth):
    """The changed leaves that may split (live, above ``max_depth``) as a mask over the slots in
    use; their cached splits and the marks go. (A mark past the slots in use, an evicted
    sample's leaf from before a compaction, changes nothing: no split is cached there, and a
    slot comes into use as a new leaf, marked anyway.)"""
    n = meta[i, SIZE]
    cand = np.zeros(n, np.bool_)
    for d in range(n):
        if flags[DIRTY, i, d]:
            flags[DIRTY, i, d] = flags[VALID, i, d] = False
            if nodes[FEAT, i, d] == -1 and nodes[DEPTH, i, d] < max_depth:
                cand[d] = True
    return cand


@jit
def _changed(flags, meta, i):
    """Whether a leaf of tree ``i`` in use was marked changed."""
    return flags[DIRTY, i, : meta[i, SIZE]].any()


@jit
def _search(i, rows, leaf_of, lab, n_cls, to_local, cand, Xi, tcols, meta, msl, table,
            ok, gain, col, t, lc, rc):
    """Best split of each candidate leaf of tree ``i`` over rows ``rows`` of ``Xi`` (global
    columns; in leaves ``leaf_of``, labels ``lab`` in a class order of ``n_cls`` classes,
    ``to_local`` mapping it to the tree's): per leaf, ``ok`` and the split (children's counts
    in the tree's class order)."""
    F = meta[i, NFEAT]
    S = cand.size
    size = np.zeros(S + 1, np.int64)
    m = 0
    for q in range(rows.size):
        if cand[leaf_of[q]]:
            size[leaf_of[q] + 1] += 1
            m += 1
    if m < 2 or F == 0:
        return
    start = np.cumsum(size)
    at = start[:-1].copy()
    member = np.empty(m, np.int64)
    for q in range(rows.size):
        if cand[leaf_of[q]]:
            member[at[leaf_of[q]]] = q
            at[leaf_of[q]] += 1
    lcg = np.zeros(n_cls)
    rcg = np.zeros(n_cls)
    big = size.max()
    Vs, ys, order = np.empty((F, big)), np.empty(big, np.int64), np.empty(big, np.int64)
    tot, cl, cr = np.zeros(n_cls, np.int64), np.zeros(n_cls, np.int64), np.zeros(n_cls, np.int64)
    for leaf in range(S):
        g = size[leaf + 1]
        if not cand[leaf] or g < 2:
            continue
        V, yg = Vs[:, :g], ys[:g]
        for r in range(g):
            q = member[start[leaf] + r]
            yg[r] = lab[q]
            for j in range(F):
                V[j, r] = Xi[rows[q], tcols[i, j]]
        w, j, thr_ = best_split_in(V, yg, n_cls, msl, table, lcg, rcg, order, tot, cl, cr)
        if j < 0:
            continue
        ok[leaf], gain[leaf], col[leaf], t[leaf] = True, w, j, thr_
        lc[leaf] = 0.0
        rc[leaf] = 0.0
        for c in range(n_cls):
            if to_local[c] >= 0:
                lc[leaf, to_local[c]] = lcg[c]
                rc[leaf, to_local[c]] = rcg[c]


@jit
def _lacks_classes(meta, lcls, resy, resn, i):
    if meta[i, NCLS] == lcls.shape[1]:
        return False
    for s in range(resn[i]):
        if lcls[i, resy[i, s]] < 0:
            return True
    return False


@jit
def _budget(max_nodes, f):
    """``max_nodes * F``, odd (a binary tree has an odd number of nodes)."""
    b = max(1, int(max_nodes * max(f, 0.0)))
    return b if b % 2 else b - 1


@jit
def _best_leaf(ok, gain, total):
    """The leaf of highest ``gain / total`` (the lowest of equals), -1 if none."""
    best, top = -1, 0.0
    for leaf in range(ok.size):
        if ok[leaf] and (best < 0 or gain[leaf] / total > top):
            best, top = leaf, gain[leaf] / total
    return best


@jit
def grow(st, i):
    """Tree ``i``'s best leaf split on its reservoir, re-searching only the changed leaves
    (directed mutation's grow with the split cache); False when none gains."""
    (nodes, thr, counts, meta, tcols, tcls, lcls, flags, bestf, bestj, bestc,
     resX, resy, resn, resleaf, table, max_depth, msl) = st
    n = resn[i]
    if n < 2 or meta[i, NFEAT] == 0 or meta[i, NCLS] == 0:
        return False
    sync(nodes, thr, tcols, meta, flags, resX, resn, resleaf, i)
    if _lacks_classes(meta, lcls, resy, resn, i):
        return _grow_without_cache(st, i)
    if _changed(flags, meta, i):
        cand = _take_dirty(nodes, meta, flags, i, max_depth)
        if cand.any():
            rows = np.arange(n)
            lab = lcls[i, resy[i, :n]]
            _search(i, rows, resleaf[i, :n], lab, meta[i, NCLS], np.arange(meta[i, NCLS]), cand,
                    resX[i], tcols, meta, msl, table, flags[VALID, i], bestf[GAIN, i], bestj[i],
                    bestf[THRESHOLD, i], bestc[0, i], bestc[1, i])
    leaf = _best_leaf(flags[VALID, i, : meta[i, SIZE]], bestf[GAIN, i], float(n))
    if leaf < 0 or bestf[GAIN, i, leaf] / float(n) <= 1e-12:
        return False
    flags[VALID, i, leaf] = False
    j, t = bestj[i, leaf], bestf[THRESHOLD, i, leaf]
    before = meta[i, RENUM]
    split(nodes, thr, counts, meta, tcls, i, leaf, j, t, bestc[0, i, leaf], bestc[1, i, leaf])
    if meta[i, RENUM] != before:
        sync(nodes, thr, tcols, meta, flags, resX, resn, resleaf, i)
        return True
    left, right = nodes[LEFT, i, leaf], nodes[RIGHT, i, leaf]
    c = tcols[i, j]
    for s in range(n):
        if resleaf[i, s] == leaf:
            resleaf[i, s] = left if resX[i, s, c] <= t else right
    flags[DIRTY, i, left] = flags[DIRTY, i, right] = True
    return True


@jit
def _grow_without_cache(st, i):
    """The full search of ``TreeBuilder.grow`` on the reservoir samples of the classes the tree
    knows; the cache finds the tree's leaves again next time."""
    (nodes, thr, counts, meta, tcols, tcls, lcls, flags, bestf, bestj, bestc,
     resX, resy, resn, resleaf, table, max_depth, msl) = st
    meta[i, VERSION] = -1
    lab = lcls[i, resy[i, :resn[i]]]
    rows = np.flatnonzero(lab >= 0)
    return grow_full(nodes, thr, counts, meta, tcols, tcls, i, resX[i][rows], lab[rows],
                     max_depth, msl, 0.0, table)


@jit
def grow_full(nodes, thr, counts, meta, tcols, tcls, i, X, y, max_depth, msl, min_gain, table):
    """``TreeBuilder.grow``: tree ``i`` splits the leaf (above ``max_depth``) whose best split
    on (``X`` global columns, ``y`` local classes) has the highest gain weighted by the leaf's
    share of the rows; False when none gains more than ``min_gain``."""
    m = y.size
    if m < 2 or meta[i, NFEAT] == 0 or meta[i, NCLS] == 0:
        return False
    leaf_of = np.empty(m, np.int64)
    for q in range(m):
        leaf_of[q] = walk(nodes, thr, tcols, i, X[q])
    S = nodes.shape[2]
    cand = np.zeros(S, np.bool_)
    for s in range(meta[i, SIZE]):
        cand[s] = nodes[FEAT, i, s] == -1 and nodes[DEPTH, i, s] < max_depth
    C = meta[i, NCLS]
    ok = np.zeros(S, np.bool_)
    gain, t, col = np.zeros(S), np.zeros(S), np.zeros(S, np.int64)
    lc, rc = np.zeros((S, C)), np.zeros((S, C))
    _search(i, np.arange(m), leaf_of, y, C, np.arange(C), cand, X, tcols, meta, msl, table,
            ok, gain, col, t, lc, rc)
    leaf = _best_leaf(ok, gain, float(m))
    if leaf < 0 or gain[leaf] / float(m) <= min_gain or gain[leaf] / float(m) <= 1e-12:
        return False
    split(nodes, thr, counts, meta, tcls, i, leaf, col[leaf], t[leaf], lc[leaf], rc[leaf])
    return True


@jit
def fit(nodes, thr, counts, meta, tcols, tcls, i, X, y, max_nodes, max_depth, msl, min_gain,
        table):
    """``TreeBuilder.fit``: tree ``i`` back to a root counting (``X`` global columns, ``y``
    local classes), grown best-first (each leaf's best split found once) until no split gains
    more than ``min_gain`` or it would exceed ``max_nodes`` (-1: no limit)."""
    m, C, S = y.size, meta[i, NCLS], nodes.shape[2]
    meta[i, SIZE] = meta[i, LIVE] = 1
    nodes[FEAT, i, 0] = nodes[LEFT, i, 0] = nodes[RIGHT, i, 0] = -1
    nodes[DEPTH, i, 0] = 0
    thr[i, 0] = 0.0
    counts[i, 0] = 0.0
    for r in range(m):
        counts[i, 0, tcls[i, y[r]]] += 1.0
    if m < 2 or meta[i, NFEAT] == 0:
        return
    leaf_of = np.zeros(m, np.int64)
    rows = np.arange(m)
    cand = np.zeros(S, np.bool_)
    ok = np.zeros(S, np.bool_)
    gain, t, col = np.zeros(S), np.zeros(S), np.zeros(S, np.int64)
    lc, rc = np.zeros((S, C)), np.zeros((S, C))
    cand[0] = True
    _search(i, rows, leaf_of, y, C, np.arange(C), cand, X, tcols, meta, msl, table,
            ok, gain, col, t, lc, rc)
    while max_nodes < 0 or meta[i, LIVE] + 2 <= max_nodes:
        for s in range(meta[i, SIZE]):
            ok[s] = ok[s] and nodes[DEPTH, i, s] < max_depth
        leaf = _best_leaf(ok, gain, float(m))
        if leaf < 0 or gain[leaf] / float(m) <= min_gain or gain[leaf] / float(m) <= 1e-12:
            return
        ok[leaf] = False
        f, thr_ = tcols[i, col[leaf]], t[leaf]
        split(nodes, thr, counts, meta, tcls, i, leaf, col[leaf], thr_, lc[leaf], rc[leaf])
        left, right = nodes[LEFT, i, leaf], nodes[RIGHT, i, leaf]
        for r in range(m):
            if leaf_of[r] == leaf:
                leaf_of[r] = left if X[r, f] <= thr_ else right
        cand[:] = False
        cand[left] = cand[right] = True
        _search(i, rows, leaf_of, y, C, np.arange(C), cand, X, tcols, meta, msl, table,
                ok, gain, col, t, lc, rc)


@jit
def may_grow(meta, resn, fitness, max_nodes, msl, i):
    """Under budget by a split's worth of slack, with samples for a split."""
    return (meta[i, LIVE] + 4 <= _budget(max_nodes, fitness[i]) and resn[i] >= 2 * msl)


@jit
def prefetch(st, trees, fitness, max_nodes):
    """The changed leaves of ``trees`` about to grow searched together, in the forest's class
    order (the former vectorized search of all of them at once)."""
    (nodes, thr, counts, meta, tcols, tcls, lcls, flags, bestf, bestj, bestc,
     resX, resy, resn, resleaf, table, max_depth, msl) = st
    C = counts.shape[2]
    for i in trees:
        if not may_grow(meta, resn, fitness, max_nodes, msl, i) or resn[i] < 2 \
                or meta[i, NFEAT] == 0 or meta[i, NCLS] == 0:
            continue
        sync(nodes, thr, tcols, meta, flags, resX, resn, resleaf, i)
        if not _changed(flags, meta, i) or _lacks_classes(meta, lcls, resy, resn, i):
            continue
        cand = _take_dirty(nodes, meta, flags, i, max_depth)
        if cand.any():
            n = resn[i]
            _search(i, np.arange(n), resleaf[i, :n], resy[i, :n], C, lcls[i], cand, resX[i], tcols,
                    meta, msl, table, flags[VALID, i], bestf[GAIN, i], bestj[i],
                    bestf[THRESHOLD, i], bestc[0, i], bestc[1, i])


@jit
def mutate(st, due, steps, pruned, fitness, max_nodes, vseg):
    """Step 5 for the trees ``due``, in rounds (``steps[i]`` mutations each at most): each
    round searches the changed leaves of the trees still growing together, then each grows by
    its best split. Trees in ``pruned`` were pruned already (their one mutation). Returns the
    trees changed."""
    nodes, thr, counts, meta = st[0], st[1], st[2], st[3]
    changed = np.zeros(meta.shape[0], np.bool_)
    cur = due.copy()
    first = True
    while cur.size:
        if cur.size > 1:
            prefetch(st, cur, fitness, max_nodes)
        again = np.empty(cur.size, np.int64)
        m = 0
        for i in cur:
            if first and pruned[i]:
                done = True
            elif may_grow(meta, st[13], fitness, max_nodes, st[17], i):
                done = grow(st, i)
            else:
                done = False
            if done:
                changed[i] = True
                steps[i] -= 1
                if steps[i]:
                    again[m] = i
                    m += 1
        cur = again[:m]
        first = False
    for i in range(changed.size):
        if changed[i]:
            refresh(nodes, thr, counts, meta, i, vseg, max_nodes)
    return changed


# ---------------------------------------------------------------------------- the vote
@jit
def fittest(fitness, m):
    """The ``m`` fittest trees (the first of equals first) and their weights (F, at least 0)."""
    voters = np.argsort(-fitness, kind="mergesort")[:m]
    return voters, np.maximum(fitness[voters], 0.0)


@jit
def vote_fittest(X, fitness, m, quorum, nodes, thr, tcols, counts):
    """:func:`vote` of the ``m`` fittest trees."""
    voters, w = fittest(fitness, m)
    return vote(X, voters, w.reshape(1, -1), quorum, nodes, thr, tcols, counts)


NEAR_BLOCK = 128  # rows whose distances to every sample are held at once (in cache)


@jit
def near_samples(resX, resn, voters, group, n_groups):
    """The voters' reservoirs' samples once each (``S``) and, for each of ``n_groups`` groups
    of voters (voter v is in ``group[v]``), which of them its voters hold (its ``S`` rows are
    ``which[starts[c]:starts[c + 1]]``, each once): a sample goes to several trees, so 10
    voters' 2,560 slots hold about 300 distinct samples."""
    V, G = voters.size, resX.shape[2]
    first = np.zeros(V + 1, np.int64)  # where each voter's rows begin
    for v in range(V):
        first[v + 1] = first[v] + resn[voters[v]]
    total = first[V]
    rows = np.empty((total, G))
    for v in range(V):
        rows[first[v] : first[v + 1]] = resX[voters[v], : resn[voters[v]]]
    bits = rows.view(np.int64)
    key = np.empty(total, np.int64)  # a hash of each row's bits (FNV-1a over its words)
    for i in range(total):
        k = -3750763034362895579
        for g in range(G):
            k = (k ^ bits[i, g]) * 1099511628211
        key[i] = k
    order = np.argsort(key, kind="mergesort")
    index = np.empty(total, np.int64)  # each row's place in S
    S = np.empty((total, G))
    U = 0
    run = 0  # the first place in S of the current run of rows with the same hash
    for a in range(total):
        i = order[a]
        if a == 0 or key[i] != key[order[a - 1]]:
            run = U
        found = -1
        for u in range(run, U):
            same = True
            for g in range(G):
                if rows[i, g] != S[u, g]:  # NaN is never the same: kept apart (harmless)
                    same = False
                    break
            if same:
                found = u
                break
        if found < 0:
            S[U] = rows[i]
            found = U
            U += 1
        index[i] = found
    seen = np.full(U, -1, np.int64)
    starts = np.zeros(n_groups + 1, np.int64)
    which = np.empty(total, np.int64)
    m = 0
    for c in range(n_groups):
        for v in range(V):
            if group[v] != c:
                continue
            for k in range(first[v], first[v + 1]):
                u = index[k]
                if seen[u] != c:
                    seen[u] = c
                    which[m] = u
                    m += 1
        starts[c + 1] = m
    return S[:U].copy(), which[:m].copy(), starts


@jit
def vote_near(X, voters, w, S, which, starts, group, h, quorum, nodes, thr, tcols, counts):
    """:func:`vote` with each voter's weight at a row scaled by exp(-(d^2 - d0^2) / (2 h^2)):
    d the distance from the row to the nearest sample its group's voters hold (a group: the
    trees of one origin), d0 to the nearest of any voter's (trees speak where their origin has
    met ground like this; beyond d0^2 + 20 h^2, a weight below e^-10, none). ``S``, ``which``,
    ``starts``: the groups' samples (:func:`near_samples`); voter v is in ``group[v]``. Rows
    go ``NEAR_BLOCK`` at a time and every inner loop runs across the rows of a block, which
    the compiler turns into vector instructions (row by row, the nearest of a voter's samples
    was a chain of 1,700 dependent minima a row: 3 times slower)."""
    n, V, G, U = X.shape[0], voters.size, X.shape[1], S.shape[0]
    NG, B = starts.size - 1, NEAR_BLOCK
    m = -(-n // B) * B
    XT = np.zeros((G, m))  # feature by feature, the rows padded to whole blocks
    XT[:, :n] = X.T
    W = np.empty((n, V))
    D = np.empty((U, B))  # squared distances, sample by row of the block
    best = np.empty((NG, B))
    d0 = np.empty(B)
    cut = 20.0 * h * h
    for r0 in range(0, m, B):
        D[:] = 0.0
        for g in range(G):
            xg = XT[g, r0 : r0 + B]
            for u in range(U):
                s = S[u, g]
                du = D[u]
                for r in range(B):
                    e = xg[r] - s
                    du[r] += e * e
        d0[:] = np.inf
        for c in range(NG):
            bc = best[c]
            bc[:] = np.inf
            for q in range(starts[c], starts[c + 1]):
                du = D[which[q]]
                for r in range(B):
                    d = du[r]
                    bc[r] = d if d < bc[r] else bc[r]
            for r in range(B):
                d0[r] = bc[r] if bc[r] < d0[r] else d0[r]
        for r in range(min(B, n - r0)):
            if d0[r] == np.inf:  # no sample to go by
                W[r0 + r, :] = w
                continue
            bound = d0[r] + cut
            for v in range(V):
                d = best[group[v], r]
                W[r0 + r, v] = w[v] * np.exp(-(d - d0[r]) / (2.0 * h * h)) if d <= bound else 0.0
    return vote(X, voters, W, quorum, nodes, thr, tcols, counts)


@jit
def vote(X, voters, w, quorum, nodes, thr, tcols, counts):
    """Step 6: per row and class, the voters' class shares at their leaves weighted by ``w``
    over the weight of the voters that know the class (at least ``quorum`` of all the weight),
    voter by voter, the additions of the numpy code; rows normalised over the classes when
    there are at most ``FEW`` (else numpy normalises them, in its order). ``w`` is (1, V), the
    same weights for every row, or (n, V)."""
    n, V, C = X.shape[0], voters.size, counts.shape[2]
    out = np.zeros((n, C))
    acc = np.zeros(2 * C + 1)
    for r in range(n):
        for v in range(V):
            i = voters[v]
            nd = walk(nodes, thr, tcols, i, X[r])
            tot = counts[i, nd, 0]
            for c in range(1, C):
                tot = tot + counts[i, nd, c]
            wn = w[min(r, w.shape[0] - 1), v] * (1.0 if tot > 0 else 0.0)
            den = tot if tot > 0 else 1.0
            for c in range(C):
                share = counts[i, nd, c] / den * wn
                knows = wn * (1.0 if counts[i, 0, c] > 0 else 0.0)
                acc[c] = share if v == 0 else acc[c] + share
                acc[C + c] = knows if v == 0 else acc[C + c] + knows
            acc[2 * C] = wn if v == 0 else acc[2 * C] + wn
        for c in range(C):
            weight = max(acc[C + c], quorum * acc[2 * C])
            out[r, c] = acc[c] / weight if weight > 0 else 0.0
        if C <= FEW:
            s = out[r, 0]
            for c in range(1, C):
                s = s + out[r, c]
            for c in range(C):
                out[r, c] = out[r, c] / s if s > 0 else 1.0 / C
    return out


# ---------------------------------------------------------------------------- pruning
@jit
def _entropy(c, n_cls, log2tab):
    """numpy's ``entropy`` of one row of integer counts (``log2tab``: numpy's log2 of ints)."""
    n = c[0]
    for q in range(1, n_cls):
        n = n + c[q]
    c_log_c = c[0] * log2tab[max(int(c[0]), 1)]
    for q in range(1, n_cls):
        c_log_c = c_log_c + c[q] * log2tab[max(int(c[q]), 1)]
    n_safe = n if n > 0 else 1.0
    return max(log2tab[int(n_safe)] - c_log_c / n_safe, 0.0)


@jit
def _node_gain(counts, tcls, i, s, left, right, n_cls, root, log2tab):
    """numpy's ``node_gains`` of node ``s``: information gain weighted by its share of the root."""
    cols = tcls[i, :n_cls]
    p, lc, rc = counts[i, s][cols], counts[i, left][cols], counts[i, right][cols]
    nl, nr, ps = lc[0], rc[0], p[0]
    for q in range(1, n_cls):
        nl, nr, ps = nl + lc[q], nr + rc[q], ps + p[q]
    n = nl + nr if nl + nr > 0 else 1.0
    ig = _entropy(p, n_cls, log2tab) - (nl * _entropy(lc, n_cls, log2tab)
                                        + nr * _entropy(rc, n_cls, log2tab)) / n
    return ig * ps / root


@jit
def _small_integer_counts(counts, tcls, meta, i, limit):
    """Whether tree ``i``'s counts (and their sums) are integers below ``limit``, over at most
    ``FEW`` classes: then :func:`prune` matches numpy's pruning."""
    n_cls = meta[i, NCLS]
    if n_cls > FEW or n_cls == 0:
        return False
    for s in range(meta[i, SIZE]):
        total = 0.0
        for q in range(n_cls):
            v = counts[i, s, tcls[i, q]]
            total += v
            if v != np.floor(v) or v >= limit:
                return False
        if total >= limit:
            return False
    return True


@jit
def prune(st, i, budget, log2tab):
    """Collapse tree ``i``'s twig (internal node with two leaves) of least weighted gain (ties:
    the newest) until it is within ``budget`` nodes, as ``TreeBuilder.prune`` does. False, with
    nothing done, when its counts are not small integers (numpy prunes it then)."""
    (nodes, thr, counts, meta, tcols, tcls, lcls, flags, bestf, bestj, bestc,
     resX, resy, resn, resleaf, table, max_depth, msl) = st
    if not _small_integer_counts(counts, tcls, meta, i, log2tab.size):
        return False
    sync(nodes, thr, tcols, meta, flags, resX, resn, resleaf, i)
    n_cls = meta[i, NCLS]
    root = counts[i, 0, tcls[i, 0]]
    for q in range(1, n_cls):
        root = root + counts[i, 0, tcls[i, q]]
    root = max(root, 1.0)
    while meta[i, LIVE] > budget:
        node, least = -1, np.inf
        for s in range(meta[i, SIZE]):
            if nodes[FEAT, i, s] < 0:
                continue
            left, right = nodes[LEFT, i, s], nodes[RIGHT, i, s]
            if nodes[FEAT, i, left] >= 0 or nodes[FEAT, i, right] >= 0:
                continue
            g = _node_gain(counts, tcls, i, s, left, right, n_cls, root, log2tab)
            if g <= least:
                node, least = s, g
        if node < 0:
            break
        left, right = nodes[LEFT, i, node], nodes[RIGHT, i, node]
        nodes[FEAT, i, left] = nodes[FEAT, i, right] = -2
        nodes[FEAT, i, node] = nodes[LEFT, i, node] = nodes[RIGHT, i, node] = -1
        thr[i, node] = 0.0
        meta[i, LIVE] -= 2
        for s in range(resn[i]):
            if resleaf[i, s] == left or resleaf[i, s] == right:
                resleaf[i, s] = node
        flags[VALID, i, left] = flags[VALID, i, right] = False
        flags[DIRTY, i, node] = True
    return True


# ------------------------------------------------------------- a batch after its routing
@jit
def learn(st, inbag, leaf, X, y, draws, since_mut, age, ring, ringX, ringy, fitness, period,
          max_nodes, log2tab, vseg):
    """Steps 2 and 5 of a routed batch: store and count it (:func:`store`), remember it among
    the recent samples, then mutate the trees due: prune those over budget, grow the others
    (:func:`mutate`). Returns the due trees numpy must prune (their counts are not small
    integers; then nothing was grown yet), their steps and the trees pruned here."""
    (nodes, thr, counts, meta, tcols, tcls, lcls, flags, bestf, bestj, bestc,
     resX, resy, resn, resleaf, table, max_depth, msl) = st
    store(inbag, leaf, X, y, draws, resX, resy, resn, resleaf, flags, counts, nodes, thr, tcols,
          since_mut)
    age[:] += y.size
    _remember(ring, ringX, ringy, X, y)
    P = meta.shape[0]
    steps = np.zeros(P, np.int64)
    pruned = np.zeros(P, np.bool_)
    numpy_prunes = np.zeros(P, np.bool_)
    due = np.flatnonzero(since_mut >= period)
    if not due.size:
        return numpy_prunes, due, steps, pruned
    for i in due:
        steps[i] = since_mut[i] // period
        since_mut[i] %= period
        budget = _budget(max_nodes, fitness[i])
        if meta[i, LIVE] > budget:
            pruned[i] = prune(st, i, budget, log2tab)
            numpy_prunes[i] = not pruned[i]
    if not numpy_prunes.any():
        mutate(st, due, steps, pruned, fitness, max_nodes, vseg)
    return numpy_prunes, due, steps, pruned


@jit
def _remember(ring, ringX, ringy, X, y):
    """The recent samples' ring (``ring``: how many it holds, where the next goes)."""
    B = ringy.size
    for r in range(max(0, y.size - B), y.size):
        ringX[ring[1]] = X[r]
        ringy[ring[1]] = y[r]
        ring[1] = (ring[1] + 1) % B
        ring[0] = min(ring[0] + 1, B)


# ------------------------------------------------------------------------------ warming
def warm() -> float:
    """Compile every kernel (the first time on a machine: numba keeps them in ``__pycache__``)
    or load them (every later process), by running a small forest through all of its paths and
    the planner's A* (:mod:`swarm.agent.planner`, compiled with :data:`jit` too) once; returns
    the seconds it took. ``python -m swarm.agent.kernels`` prints it."""
    import time

    from swarm.agent.forest import EvolutionaryForest
    from swarm.agent.planner import a_star

    start = time.perf_counter()
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 3))
    y = (X[:, 0] > 0).astype(int) + (X[:, 1] > 0.5)
    sender = EvolutionaryForest(seed=1, n_trees=4, k=2, reservoir_size=32, max_nodes=15,
                                recombination_period=20).learn_many(X, y)
    forest = EvolutionaryForest(seed=0, n_trees=4, k=2, reservoir_size=32, max_nodes=15,
                                recombination_period=20, mutation_period=1)
    for row, label in zip(X[:100], y[:100], strict=True):
        forest.learn_one({"0": float(row[0]), "1": float(row[1])}, int(label))
        forest.predict_one({"0": float(row[0])})
    forest.learn_many(X, y)
    member = sender.fittest(1)[0]
    forest.adopt(member.tree.to_dict(), "warm", member.samples)
    forest.predict_proba_many(X)
    # and the vote by nearness, which a forest takes only with an adopted tree among its voters
    origin = np.zeros(forest.n_trees, np.int64)
    forest._pack.vote(X, forest._fitness, 2, 0.0, (forest._res.X, forest._res.n, 0.05, origin))
    a_star(np.ones((3, 3)), (0, 0), (2, 2))
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"swarm.agent.kernels: compiled or loaded in {warm():.1f} s")
