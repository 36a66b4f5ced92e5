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
  (True, 3)
"""

from __future__ import annotations

import numpy as np

__all__ = ["nested_dissection", "structure_positions", "free_dof_positions"]

#: parts of at most this many dofs are not dissected further
LEAF = 64


def structure_positions(structure) -> np.ndarray:
    """Node positions ``(N, D)`` of a :class:`~jaxlattice.network.Structure` (up to a
    translation per connected component), integrated from the bond vectors ``r_i - r_j``
    over a breadth-first spanning forest, depth by depth."""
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
    pos = np.zeros((N, D))
    # depth of every node, then accumulate from the roots down
    depth = np.zeros(N, np.int64)
    cur = np.where(has, pred, -1)
    anc = cur.copy()
    while np.any(anc >= 0):
        ok = anc >= 0
        depth[ok] += 1
        anc[ok] = np.where(pred[anc[ok]] >= 0, pred[anc[ok]], -1)
    for d in range(1, int(depth.max(initial=0)) + 1):
        at = np.flatnonzero(depth == d)
        pos[at] = pos[pred[at]] + step[at]
    return pos


def free_dof_positions(structure) -> np.ndarray:
    """The position ``(n, D)`` of every free dof's particle (:func:`structure_positions`)."""
    D = np.asarray(structure.ref_vec).shape[1]
    return structure_positions(structure)[np.asarray(structure.free_dof, np.int64) // D]


def _neighbours(indptr, indices, ids):
    """``(k, j)``: for every stored entry ``(ids[k], j)`` of a CSR pattern."""
    s = indptr[ids]
    n = indptr[ids + 1] - s
    k = np.repeat(np.arange(len(ids)), n)
    off = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    return k, indices[s[k] + off]


def nested_dissection(K, pos: np.ndarray, leaf: int = LEAF) -> np.ndarray:
    """A nested-dissection permutation ``p`` of the symmetric matrix ``K`` (scipy sparse,
    ``(n, n)``; only its pattern is read): row ``p[i]`` of ``K`` is eliminated ``i``-th.
    ``pos (n, D)``: a position for every row (the geometry that guides the bisection;
    any positions give a valid ordering, good ones a small fill). Parts of at most
    ``leaf`` rows keep their order."""
    import scipy.sparse as sp

    K = sp.csr_matrix(K)
    n = K.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    pos = np.asarray(pos, np.float64).reshape(n, -1)
    indptr, indices = K.indptr.astype(np.int64), K.indices.astype(np.int64)
    side = np.zeros(n, np.int8)
    order: list = []
    # an explicit stack: ("part", ids) to dissect, ("sep", ids) to emit once its halves are
    stack = [("part", np.arange(n, dtype=np.int64))]
    while stack:
        what, ids = stack.pop()
        if what == "sep" or len(ids) <= leaf:
            order.append(ids)
            continue
        p = pos[ids]
        axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        half = len(ids) // 2
        o = np.argpartition(p[:, axis], half)
        halves = [ids[o[:half]], ids[o[half:]]]
        side[halves[0]], side[halves[1]] = 1, 2
        # each half's rows coupled to the other half: either is a separator
        seps = []
        for h, other in ((halves[0], 2), (halves[1], 1)):
            k, j = _neighbours(indptr, indices, h)
            seps.append(np.unique(h[k[side[j] == other]]))
        side[ids] = 0
        s = int(len(seps[1]) < len(seps[0]))
        if len(seps[s]) == len(halves[s]):  # no progress (a dense part): keep it whole
            order.append(ids)
            continue
        halves[s] = np.setdiff1d(halves[s], seps[s], assume_unique=True)
        # popped in reverse: first half, second half, then the separator
        stack += [("sep", seps[s]), ("part", halves[1]), ("part", halves[0])]
    return np.concatenate(order)
