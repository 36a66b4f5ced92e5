r"""Fill-reducing ordering of a network's stiffness: geometric nested dissection.

A sparse Cholesky factorisation ``P K P^T = L L^T`` costs what the ordering ``P`` lets the
factor fill in. Minimum-degree orderings (AMD, CHOLMOD's default without METIS) are good in
2D and poor in 3D: on a 21 x 21 x 20 cubic lattice CHOLMOD's numeric factorisation takes
7.3 s after AMD and 0.8 s after this ordering (0.6 s after METIS; 2 cores). Networks have
positions, so a nested dissection needs no graph partitioner: split the free dofs at the
median of their longest extent, take as separator the dofs of the smaller side that are
coupled to the other side (every path between the two halves crosses it), order both
halves (recursively) before the separator; parts of at most ``leaf`` dofs keep their order
(CHOLMOD's supernodal factorisation handles a small dense block well).

Any ordering gives the same factorisation up to round-off: this one only decides the fill,
hence the time and memory.

Example:
  >>> import numpy as np, scipy.sparse as sp
  >>> K = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(9, 9), format="csr")
  >>> p = nested_dissection(K, np.arange(9.0)[:, None], leaf=2)
  >>> sorted(p.tolist()) == list(range(9)), int(p[-1])   # a permutation; a middle row last
  (True, 4)
"""

from __future__ import annotations

import numpy as np

__all__ = ["nested_dissection", "structure_order", "structure_positions"]

#: parts of at most this many dofs are not dissected further
LEAF = 64


def structure_positions(structure) -> np.ndarray:
    """Node positions ``(N, D)`` of a :class:`~jaxlattice.network.Structure` (up to a
    translation per connected component), integrated from the bond vectors ``r_i - r_j``
    over a breadth-first spanning forest (summed along the paths to the roots by pointer
    jumping: ``log2(depth)`` vectorised rounds)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    N = structure.n_particles
    bi, bj = np.asarray(structure.bond_i, np.int64), np.asarray(structure.bond_j, np.int64)
    vec = np.asarray(structure.ref_vec, np.float64)
    D = vec.shape[1]
    if len(bi) == 0:
        return np.zeros((N, D))
    ids = np.arange(len(bi)) + 1
    G = sp.csr_matrix((np.concatenate([ids, -ids]).astype(np.float64),
                       (np.concatenate([bi, bj]), np.concatenate([bj, bi]))), shape=(N, N))
    ncomp, labels = connected_components(G, directed=False)
    pred = np.full(N, -9999, np.int64)
    for root in np.unique(labels, return_index=True)[1]:
        _, p = breadth_first_order(G, int(root), directed=False)
        sel = labels == labels[root]
        pred[sel] = p[sel]
    # the bond joining each node to its predecessor
    has = pred >= 0
    v = np.flatnonzero(has)
    u = pred[v]
    Gc = G.tocsr()
    e = np.asarray(Gc[u, v]).ravel()
    step = np.zeros((N, D))
    # u = j, v = i (e < 0): r_v = r_u + vec; u = i, v = j: r_v = r_u - vec
    step[v] = np.where((e < 0)[:, None], 1.0, -1.0) * vec[np.abs(e).astype(np.int64) - 1]
    # pointer jumping: after round t, acc[v] sums the steps of the 2^t nodes above v on
    # its path to the root and anc[v] is the node 2^t above (-1: past the root)
    acc = step
    anc = np.where(has, pred, -1)
    while np.any(anc >= 0):
        up = np.flatnonzero(anc >= 0)
        acc[up] += acc[anc[up]]
        anc[up] = anc[anc[up]]
    return acc


def structure_order(structure, leaf: int = LEAF) -> np.ndarray:
    """A nested-dissection order of the free dofs of a :class:`~jaxlattice.network.
    Structure` (indices into its free dofs, as its stiffness numbers them): the particles
    (those with a free dof) dissected on the bond graph at their positions
    (:func:`nested_dissection`, parts of at most ``leaf`` dofs), each particle's free dofs
    together in its place."""
    import scipy.sparse as sp

    D = np.asarray(structure.ref_vec).shape[1]
    node = np.asarray(structure.free_dof, np.int64) // D
    if structure.friction is not None:  # the free rotations follow, with their particles'
        free_rot = np.asarray(structure.friction[4], np.int64)
        node = np.concatenate([node, free_rot // np.asarray(structure.friction[2]).shape[2]])
    alive, local = np.unique(node, return_inverse=True)
    where = np.full(structure.n_particles, -1, np.int64)
    where[alive] = np.arange(len(alive))
    bi, bj = where[np.asarray(structure.bond_i)], where[np.asarray(structure.bond_j)]
    ok = (bi >= 0) & (bj >= 0)
    m = len(alive)
    G = sp.coo_matrix((np.ones(2 * int(ok.sum())), (np.concatenate([bi[ok], bj[ok]]),
                                                    np.concatenate([bj[ok], bi[ok]]))),
                      shape=(m, m))
    pos = structure_positions(structure)[alive]
    rank = np.empty(m, np.int64)
    rank[nested_dissection(G, pos, max(1, leaf // D))] = np.arange(m)
    return np.argsort(rank[local], kind="stable").astype(np.int64)


def nested_dissection(K, pos: np.ndarray, leaf: int = LEAF) -> np.ndarray:
    """A nested-dissection permutation ``p`` of the symmetric matrix ``K`` (scipy sparse,
    ``(n, n)``; only its pattern is read): row ``p[i]`` of ``K`` is eliminated ``i``-th.
    ``pos (n, D)``: a position for every row (the geometry that guides the bisection;
    any positions give a valid ordering, good ones a small fill). Parts of at most
    ``leaf`` rows keep their order.

    Each part is split at the middle of its longest extent (no sort). Every part of one
    level of the dissection tree is split at once (vectorised over the
    parts: ~log2(n / leaf) rounds), each row labelled with the tree node that eliminates
    it (its path from the root, as bits); the order is the tree's postorder (a node after
    its subtree, a left subtree before the right one), rows of one node in their order."""
    import scipy.sparse as sp

    K = sp.coo_matrix(K)
    n = K.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    pos = np.asarray(pos, np.float64).reshape(n, -1)
    off = K.row != K.col
    r, c = K.row[off].astype(np.int64), K.col[off].astype(np.int64)
    D = pos.shape[1]
    part = np.zeros(n, np.int64)  # the part of every row still to be placed
    path = np.zeros(n, np.int64)  # tree node of every row: path bits from the root ...
    depth = np.zeros(n, np.int64)  # ... and their number
    done = np.zeros(n, bool)
    side = np.zeros(n, np.int8)  # this round: 1 first half, 2 second half, 0 not split
    while True:
        act = np.flatnonzero(~done)
        if len(act) == 0:
            break
        lab = part[act]
        P = int(lab.max()) + 1
        size = np.bincount(lab, minlength=P)
        # each part split at the middle of its longest extent
        p_act = pos[act]
        lo, hi = np.full((D, P), np.inf), np.full((D, P), -np.inf)
        for d in range(D):
            np.minimum.at(lo[d], lab, p_act[:, d])
            np.maximum.at(hi[d], lab, p_act[:, d])
        axis = np.argmax(hi - lo, axis=0)
        mid = 0.5 * (lo + hi)[axis, np.arange(P)]
        second = p_act[np.arange(len(act)), axis[lab]] > mid[lab]
        n2 = np.bincount(lab[second], minlength=P)
        n1 = size - n2
        whole = (size <= leaf) | (n1 == 0) | (n2 == 0)  # a leaf (or all at one point)
        side[act] = np.where(whole[lab], 0, np.where(second, 2, 1))
        # rows coupled to the other half of their part: either side's are a separator
        # (every coupling left in r, c is inside one part)
        sr, sc = side[r], side[c]
        cross = (sr != sc) & (sr > 0) & (sc > 0)
        boundary = np.zeros(n, bool)
        boundary[r[cross]] = True
        b_act, s_act = boundary[act], side[act]
        count1 = np.bincount(lab[b_act & (s_act == 1)], minlength=P)
        count2 = np.bincount(lab[b_act & (s_act == 2)], minlength=P)
        sep_side = np.where(count2 < count1, 2, 1)
        # no progress (a dense part: its separator a whole half): kept whole
        stuck = np.where(sep_side == 2, count2 >= n2, count1 >= n1) & ~whole
        final = whole | stuck
        sep = b_act & (s_act == sep_side[lab]) & ~final[lab]
        # eliminated at the present node: a leaf, or a separator
        done[act] = final[lab] | sep
        go = ~done[act]
        rest, bit = act[go], (s_act[go] == 2).astype(np.int64)
        path[rest] = 2 * path[rest] + bit
        depth[rest] += 1
        child = 2 * lab[go] + bit
        present = np.zeros(2 * P, bool)
        present[child] = True
        part[rest] = (np.cumsum(present) - 1)[child]
        # couplings inside one half of a part, between rows still to be placed
        k = np.flatnonzero((sr == sc) & (sr > 0))
        k = k[~done[r[k]] & ~done[c[k]]]
        r, c = r[k], c[k]
        side[act] = 0
    # postorder: by the last leaf slot of each node's subtree, deeper nodes first on ties
    top = int(depth.max())
    end = ((path + 1) << (top - depth)) - 1
    return np.lexsort((np.arange(n), -depth, end)).astype(np.int64)
