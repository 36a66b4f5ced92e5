"""Rigidity of a network: particles without rigid support (floppy: a local check of every
particle's bonds; mechanisms: zero-energy modes the local check misses) and dropping them.

A scene's floppy particles are dropped with a :class:`~jaxlattice.network.FloppyWarning`
naming them (``[lattice] floppy = "drop"``, the default), or refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import _lattice as lat

__all__ = ["floppy_particles", "mechanism_particles", "drop_particles", "connected_components"]


def floppy_particles(lattice: lat.Lattice, fixed: np.ndarray, compliant: bool) -> np.ndarray:
    """Particles not held rigidly: not connected to the support, or (iteratively) with too
    few non-collinear bonds to pin their free degrees of freedom. Returns a bool mask."""
    N, D = lattice.positions.shape
    anchored = fixed.any(1) | ((lattice.row == 0) if compliant else False)
    alive = np.ones(N, bool)
    bonds = lattice.bonds
    n = lattice.bond_vectors()
    n = n / np.sqrt(np.einsum("bd,bd->b", n, n))[:, None]
    free = ~fixed
    while True:
        ok = alive[bonds[:, 0]] & alive[bonds[:, 1]]
        every = bool(ok.all())
        b = bonds if every else bonds[ok]
        comp = _components(b, N)
        held = np.zeros(comp.max() + 1, bool)
        held[comp[anchored & alive]] = True
        drop = alive & ~held[comp]
        # local rigidity: the bond stiffness on the free dofs of each particle is regular
        if lattice.tangential_ratio is None:
            low = _local_min_eigenvalue(b, n if every else n[ok], N, free, compliant,
                                        lattice.row)
        else:
            low = _local_min_eigenvalue_frictional(b, n[ok], N, free, compliant, lattice.row,
                                                   lattice.tangential_ratio[ok])
        drop |= alive & (low < 1e-9)
        if not drop.any():
            return ~alive
        alive &= ~drop


#: above this many particles the rigidity check labels components with scipy's csgraph
#: (its 0.2 s import is then small; 4 M particles: 1.1 s against numpy's 2.5 s)
_SCIPY_COMPONENTS_MIN = 200_000


def _components(b: np.ndarray, N: int) -> np.ndarray:
    if N < _SCIPY_COMPONENTS_MIN:
        return connected_components(b[:, 0], b[:, 1], N)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as scipy_components

    g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(N, N))
    return scipy_components(g, directed=False)[1]


def connected_components(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """The connected component of every node ``(n,)`` of the graph with edges ``(i[e],
    j[e])``, labelled by its smallest node index. Numpy only (scipy's csgraph costs 0.2 s
    to import, a fifth of the paper scene's first solve; the rigidity check uses it below
    :data:`_SCIPY_COMPONENTS_MIN` particles): every root hooks onto the
    smallest root it has an edge to, then every node jumps to its root, until no edge joins
    two roots (a few rounds on lattices: following smaller neighbours reaches a
    component's smallest node; each jump halves the remaining path)."""
    label = np.arange(n)
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    while len(i):
        li, lj = label[i], label[j]
        m = np.minimum(li, lj)
        if np.array_equal(li, lj):
            return label
        new = label.copy()
        np.minimum.at(new, li, m)
        np.minimum.at(new, lj, m)
        while True:  # new[x] <= x: the jumps end at the roots
            nxt = new[new]
            if np.array_equal(nxt, new):
                break
            new = nxt
        label = new
    return label


def _local_min_eigenvalue(b, n, N, free, compliant, row):
    """Smallest eigenvalue ``(N,)`` of each particle's own bond stiffness
    ``sum_bonds n n^T`` (plus the identity on the floor row of a compliant floor) restricted
    to its free dofs (held dofs: 1 on the diagonal)."""
    D = n.shape[1]
    A = np.empty((N, D, D))
    for c in range(D):
        for d in range(c, D):
            w = n[:, c] * n[:, d]
            A[:, c, d] = A[:, d, c] = (np.bincount(b[:, 0], w, N)
                                       + np.bincount(b[:, 1], w, N))
    if compliant:
        A[row == 0] += np.eye(D)
    f = free.astype(float)
    A = A * f[:, :, None] * f[:, None, :] + np.eye(D) * (1 - f)[:, None, :]
    if D == 2:  # closed form: (a + c) / 2 - sqrt(((a - c) / 2)^2 + b^2)
        a, c, off = A[:, 0, 0], A[:, 1, 1], A[:, 0, 1]
        return 0.5 * (a + c) - np.hypot(0.5 * (a - c), off)
    return np.linalg.eigvalsh(A)[:, 0]


def _local_min_eigenvalue_frictional(b, n, N, free, compliant, row, ratio) -> np.ndarray:
    """:func:`_local_min_eigenvalue` of a frictional network: a particle that a frictional
    contact turns (and the boundary does not hold) is held by it: its only local zero modes
    are rolling about its contact points, which the model holds
    (:func:`~jaxlattice.network._friction.rolling_modes`); the others (frictionless
    contacts alone) are checked on their translations."""
    from ._friction import turned_particles

    low = _local_min_eigenvalue(b, n, N, free, compliant, row)
    return np.where(turned_particles(b, ratio, N) & free.any(axis=1), np.inf, low)


def mechanism_particles(lattice: lat.Lattice, fixed: np.ndarray, compliant: bool,
                         eps: float = 1e-12, threshold: float = 1e7) -> np.ndarray:
    """Particles that move in a zero-energy mode (a global mechanism the local check misses:
    e.g. a cluster hinged to the rest by one particle).

    One step of shift-invert inverse iteration, robust to many degenerate zero modes: solve
    ``(K + eps I) x = b`` for four random right-hand sides, K the unit-constant linear
    stiffness on the free dofs. Components along zero modes are amplified by ``1/eps``
    (1e12), those along the softest genuine modes by ``1/lambda_min`` (<~ 1e5 for networks of
    up to ~1e6 particles); particles with amplitude above ``threshold`` move in a mechanism.
    Returns a bool mask."""
    from scipy.sparse.linalg import splu

    from ._stiffness import Structure, stiffness_matrix  # noqa: I001

    N, D = lattice.positions.shape
    free_dof = np.flatnonzero(~fixed.ravel())
    floor_free = np.zeros(0, np.int64)
    if compliant:
        pos = -np.ones(N * D, np.int64)
        pos[free_dof] = np.arange(len(free_dof))
        floor_free = pos[(np.flatnonzero(lattice.row == 0)[:, None] * D + np.arange(D)).ravel()]
        floor_free = floor_free[floor_free >= 0]
    vec = lattice.bond_vectors()
    friction = None
    if lattice.tangential_ratio is not None:
        from ._friction import build_friction

        # rolling holds of unit stiffness: a particle that can only roll is held (its
        # rolling is the model's to stiffen), not a mechanism
        friction = build_friction(vec, lattice.bonds, lattice.tangential_ratio, None,
                                  lattice.radii, fixed, 1.0, np.float64, hold_ratio=1.0)
    pat = Structure(vec, np.linalg.norm(vec, axis=1), lattice.bonds[:, 0], lattice.bonds[:, 1],
                    free_dof, floor_free, N, None, friction).pattern()
    K = stiffness_matrix(pat, np.ones(len(vec)), kf=1.0, shift=eps)
    rhs = np.random.default_rng(0).standard_normal((pat.n, 4))
    x = splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
             options=dict(SymmetricMode=True)).solve(rhs)
    amp = np.zeros((N * D, 4))
    amp[free_dof] = x[:len(free_dof)]
    out = np.abs(amp).reshape(N, D, 4).max(axis=(1, 2))
    if friction is not None:  # a particle that turns in a mechanism moves in it
        R = friction.arm_i.shape[2]
        rot = np.zeros((N * R, 4))
        rot[friction.free_rot] = x[len(free_dof):]
        out = np.maximum(out, np.abs(rot).reshape(N, R, 4).max(axis=(1, 2)))
    return out > threshold


def drop_particles(lattice: lat.Lattice, drop: np.ndarray) -> tuple[lat.Lattice, np.ndarray]:
    """The lattice without the particles where ``drop`` (``(N,)`` bool) is True, and the
    old indices of the particles kept ``(N_kept,)`` (in order). Bonds with a dropped end go
    with it; per-particle arrays (rows, sites, masses) follow the kept particles; the
    regular block structure (stencil form) is dropped."""
    keep = np.flatnonzero(~drop)
    new_index = -np.ones(lattice.n_particles, np.int64)
    new_index[keep] = np.arange(len(keep))
    ok = ~drop[lattice.bonds[:, 0]] & ~drop[lattice.bonds[:, 1]]
    new = dataclasses.replace(
        lattice, positions=lattice.positions[keep], row=lattice.row[keep],
        bonds=new_index[lattice.bonds[ok]].astype(np.int32), family=lattice.family[ok],
        bond_layer=lattice.bond_layer[ok], rest_length=lattice.rest_length[ok],
        site=lattice.site[keep], blocks=(),
        bond_factor=None if lattice.bond_factor is None else lattice.bond_factor[ok],
        plane=None if lattice.plane is None else lattice.plane[ok],
        tangential_ratio=_kept(lattice.tangential_ratio, ok),
        tangential_force=_kept(lattice.tangential_force, ok),
        radii=_kept(lattice.radii, keep), slide=_kept(lattice.slide, ok),
        growth=_kept(lattice.growth, ok),
        ids=None if lattice.ids is None else lattice.ids[keep],
        mass=None if lattice.mass is None else lattice.mass[keep])
    return new, keep


def _kept(a, which):
    return None if a is None else a[which]
