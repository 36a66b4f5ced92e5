r"""The linear stiffness of a network assembled on the host: its structure, sparsity pattern
and values (scipy sparse matrices).

The scaled linear stiffness on the free dofs is the Hessian of the energy at the reference
configuration (:class:`jaxlattice.energy.Stiffness` defines it; this module assembles it):

.. math::  K = A^T \operatorname{diag}(w) A \;[+\; k_f / k \text{ on the floor dofs}],

with ``A (R, n)`` the incidence of the bonds' directions: one row per bond along its
reference direction ``n_b`` (``+n_b`` on the free dofs of i, ``-n_b`` on those of j) with
weight ``w = k_b / k``, and for a prestressed network also one row per bond and transverse
direction ``t`` (an orthonormal basis of the plane normal to ``n_b``: ``D - 1`` rows) with
weight ``c_b k_b / k``, ``c_b = (|X_b| - l_b) / |X_b|`` the bond's prestrain ratio (its
stress stiffness ``-(f_b / |X_b|)(I - n_b n_b)``; :attr:`Structure.transverse`), and for a
frictional network one row per frictional bond and tangent direction ``t_a`` on the
translations and the rotations (``+t_a`` on i, ``-t_a`` on j, the lever arms ``w_a R_i``,
``w_a R_j`` on the rotations of i and j; :mod:`jaxlattice.network._friction`) with weight
``ratio_b k_b / k``, and one row per held rolling mode of a particle that can only roll
(the mode ``g`` on its own unknowns, weight ``hold_ratio k_b / k`` of its contact;
:mod:`jaxlattice.network._friction`); the rotations' columns follow the translations'.
K is linear in the constants ``k_b`` either way: :meth:`Pattern.weights` expands them to the rows.

A :class:`Structure` holds the arrays that fix K's pattern (bond vectors and ends, free and
floor dofs). It is hashed and compared by their content, so it can be a static field of a
model and part of a compile-cache key, and it *owns* what is built from them: the
:class:`Pattern` (the incidence and, once K has been assembled, the map from spring constants
to K's values) and the pattern's cached factorisations. Nothing is kept in a process-wide
registry: what a compiled solve needs lives as long as the structure it was compiled with.
"""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict
from typing import NamedTuple

import numpy as np

__all__ = ["Structure", "Pattern", "transverse_basis", "stiffness_matrix",
           "stiffness_to_factorise", "build_map",
           "live_structures"]

#: the largest number of incidence products (sum over bonds of (nonzero dofs)^2, 16 per
#: bond in 2D, 36 in 3D) for which a pattern builds the map constants -> K values (12 bytes
#: each; see :class:`Pattern`); a memory limit that changes no result
_MAP_MAX_ENTRIES = 4_000_000
# keyed by identity: structures compare equal by content, so a WeakSet would keep only the
# first of several equal ones and a cache clear would miss the others
_LIVE: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


class Structure:
    """The arrays that fix the pattern of a network's linear stiffness (numpy, read-only):
    reference bond vectors ``ref_vec (B, D)`` and lengths ``ref_len (B,)``, bond ends
    ``bond_i, bond_j (B,)``, free dofs ``free_dof (n,)`` (flat indices into the ``N * D``
    displacements), the free-dof positions of a compliant floor's springs ``floor_free``,
    ``n_particles`` N, and ``transverse``: the prestrain ratios ``c_b (B,)`` of the bonds'
    stress stiffness (None: a stress-free network, no transverse rows).

    Hashable and compared by content (:attr:`key`, a 64-bit hash stable across processes),
    so equal lattices share compiled solves. :meth:`pattern` is built on first use and kept
    with the structure.
    """

    __slots__ = ("ref_vec", "ref_len", "bond_i", "bond_j", "free_dof", "floor_free",
                 "n_particles", "transverse", "friction", "holds", "key", "_pattern",
                 "__weakref__")

    def __init__(self, ref_vec, ref_len, bond_i, bond_j, free_dof, floor_free,
                 n_particles: int, transverse=None, friction=None):
        arrays = [np.asarray(a) for a in (ref_vec, ref_len, bond_i, bond_j, free_dof,
                                        floor_free)]
        if transverse is not None:
            transverse = np.asarray(transverse, np.float64)
            arrays.append(transverse)
        for a in arrays:
            a.setflags(write=False)
        (self.ref_vec, self.ref_len, self.bond_i, self.bond_j, self.free_dof,
         self.floor_free) = arrays[:6]
        self.transverse = transverse
        # frictional networks: (ratio (B,), t, arm_i, arm_j, free_rot) as numpy, read-only
        self.friction = None if friction is None else tuple(
            np.asarray(getattr(friction, k)) for k in ("ratio", "t", "arm_i", "arm_j",
                                                         "free_rot"))
        # their rolling holds: (hold_bond (H,), hold_cols, hold_vals, hold_ratio), or None
        self.holds = None if friction is None or friction.hold_bond is None else tuple(
            np.asarray(getattr(friction, k)) for k in ("hold_bond", "hold_cols", "hold_vals",
                                                         "hold_ratio"))
        self.n_particles = int(n_particles)
        h = hashlib.blake2b(digest_size=8)
        for a in (self.ref_vec, self.bond_i, self.bond_j, self.free_dof, self.floor_free,
                  *(() if transverse is None else (transverse,)),
                  *(self.friction or ()), *(self.holds or ())):
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype, a.shape)).encode())
            h.update(a.tobytes())
        h.update(str(self.n_particles).encode())
        self.key = int.from_bytes(h.digest(), "little") or 1
        self._pattern = None
        _LIVE[id(self)] = self

    def __hash__(self) -> int:
        return self.key

    def __eq__(self, other) -> bool:
        return isinstance(other, Structure) and other.key == self.key

    def __repr__(self) -> str:
        return (f"Structure({len(self.bond_i)} bonds, {len(self.free_dof)} free dofs, "
                f"key={self.key:016x})")

    def unknown_index(self) -> tuple[np.ndarray, np.ndarray | None]:
        """``(pos (N*D,), rpos (N*R,) or None)``: the column of each translation (and of a
        frictional network's rotations, which follow the translations) among the unknowns,
        -1 where it is held."""
        D = self.ref_vec.shape[1]
        nf = len(self.free_dof)
        pos = -np.ones(self.n_particles * D, np.int64)
        pos[np.asarray(self.free_dof)] = np.arange(nf)
        if self.friction is None:
            return pos, None
        return pos, rotation_columns(nf, self.friction[4],
                                     self.n_particles * self.friction[2].shape[2])

    def pattern(self) -> Pattern:
        """The :class:`Pattern` of K (built once, kept with the structure)."""
        if self._pattern is None:
            self._pattern = _pattern(self)
        return self._pattern

    def forget(self, patterns: bool = True) -> None:
        """Drop the cached factorisations (and, by default, the pattern with its symbolic
        analysis): benchmarks time cold solves this way."""
        if self._pattern is not None:
            factors = self._pattern.cache["factors"]
            for entry in factors.values():  # cvxopt's factor objects go back to the pool
                release = getattr(entry[0], "release", None)
                if release is not None:
                    release()
            factors.clear()
        if patterns:
            self._pattern = None


def rotation_columns(n_translations: int, free_rot: np.ndarray, size: int) -> np.ndarray:
    """The column of each of the ``size`` (N R) rotations among the unknowns, -1 where it
    is not one: the free rotations ``free_rot`` follow the ``n_translations`` free
    translations, in order (the rule of the unknowns, :mod:`jaxlattice.network._friction`)."""
    cols = -np.ones(size, np.int64)
    cols[np.asarray(free_rot)] = n_translations + np.arange(len(free_rot))
    return cols


def live_structures() -> list:
    """The structures alive in this process (for :func:`jaxlattice.solvers.clear_caches`)."""
    return list(_LIVE.values())


class Pattern(NamedTuple):
    """The linear stiffness's structure (see module docstring): the incidence ``A (B, n)``
    and its transpose (scipy CSR), the free-dof indices ``floor`` of the compliant floor's
    springs, ``n`` free dofs, and ``cache``, a dict of what is built from them on demand:

    * ``symbolic`` (:attr:`symbolic`): CHOLMOD's analysis ``(indptr, indices, factor)`` of
      the last pattern of K factorised (exact zeros are dropped from K, so its pattern can
      shrink where a constant is zero or incidences cancel; a different pattern is analysed
      anew);
    * ``kmap`` (:attr:`kmap`): K's fixed CSC structure and the linear map from the constants
      to its values, ``(indptr, indices, M, diag)`` with ``K.data = M @ kb`` and ``diag``
      the positions of the diagonal entries. Built (up to a size limit) when a pattern
      is assembled a second time, or by :func:`jaxlattice.solvers.prepare`: it costs ~10
      product assemblies to build and makes each later one several times cheaper. Without it K is
      assembled as ``A^T diag(kb) A``;
    * ``factors``: the factorisations of K for the last few sets of constants (by value).
    """

    A: object  # scipy CSR (R, n): R = B rows, or B D rows with transverse directions
    At: object  # scipy CSR (n, R)
    floor: np.ndarray
    n: int
    cache: dict
    transverse: np.ndarray | None = None  # (B,) prestrain ratios c_b, or None
    # frictional networks: (bonds (Bf,), ratios (Bf,)) of the tangential rows, or None
    tangential: tuple | None = None
    dim: int = 2
    # their rolling holds: (bonds (H,), ratios (H,)) of the hold rows, or None
    hold: tuple | None = None

    def weights(self, kb: np.ndarray) -> np.ndarray:
        """The rows' weights ``(R,)`` for bond constants ``kb (B,)`` (module docstring)."""
        kb = np.asarray(kb, np.float64)
        parts = [kb]
        if self.transverse is not None:
            parts += [kb * self.transverse] * (self.dim - 1)
        if self.tangential is not None:
            bonds, ratio = self.tangential
            parts += [kb[bonds] * ratio] * (self.dim - 1)
        if self.hold is not None:
            bonds, ratio = self.hold
            parts.append(kb[bonds] * ratio)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    @property
    def symbolic(self) -> list:
        return self.cache["symbolic"]

    @property
    def kmap(self) -> tuple | None:
        return self.cache["kmap"]


def _pattern(structure: Structure) -> Pattern:
    """The incidence of a structure (see module docstring)."""
    import scipy.sparse as sp

    s = structure
    ref_vec, ref_len = np.asarray(s.ref_vec, np.float64), np.asarray(s.ref_len, np.float64)
    bi, bj = np.asarray(s.bond_i), np.asarray(s.bond_j)
    floor_free = np.asarray(s.floor_free)
    D = ref_vec.shape[1]
    nf = len(s.free_dof)
    unit = ref_vec / ref_len[:, None]
    ends_i, ends_j = bi, bj
    if s.transverse is not None:  # the rows of the stress stiffness (module docstring)
        unit = np.concatenate([unit] + list(transverse_basis(unit)), axis=0)
        ends_i, ends_j = np.tile(bi, D), np.tile(bj, D)
    pos, rpos = s.unknown_index()
    a = np.arange(D)
    cols = pos[np.concatenate([ends_i[:, None] * D + a, ends_j[:, None] * D + a], axis=1)]
    vals = np.concatenate([unit, -unit], axis=1)
    tangential, hold, n = None, None, nf
    if s.friction is not None:
        tcols, tvals, tangential, n = _tangential_rows(s, pos, rpos)
        parts = [(cols, vals), (tcols, tvals)]
        if s.holds is not None:  # one row per held rolling mode (its own columns)
            hold = (np.asarray(s.holds[0], np.int64), np.asarray(s.holds[3], np.float64))
            parts.append((np.asarray(s.holds[1], np.int64),
                          np.asarray(s.holds[2], np.float64)))
        width = max(c.shape[1] for c, _ in parts)
        cols = np.concatenate([_pad(c, width, -1) for c, _ in parts])
        vals = np.concatenate([_pad(v, width, 0.0) for _, v in parts])
    ok = (cols >= 0) & (vals != 0)  # exact zeros (axis-aligned bonds) add no fill
    indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))])
    A = sp.csr_matrix((vals[ok], cols[ok], indptr), shape=(len(cols), n))
    cache = {"symbolic": [], "kmap": None, "template": [], "assembled": 0,
             "factors": OrderedDict()}
    return Pattern(A, A.T.tocsr(), floor_free, n, cache, s.transverse, tangential, D, hold)


def _pad(a: np.ndarray, width: int, fill) -> np.ndarray:
    return np.pad(a, ((0, 0), (0, width - a.shape[1])), constant_values=fill)


def _tangential_rows(s: Structure, pos: np.ndarray, rpos: np.ndarray):
    """The incidence rows of a frictional structure's tangential springs (module
    docstring): ``(cols, vals, (bonds, ratios), n)``, one row per frictional bond and
    tangent direction (direction-major), ``n`` the unknowns with the rotations; ``pos``,
    ``rpos``: :meth:`Structure.unknown_index`."""
    ratio, t, arm_i, arm_j, free_rot = s.friction
    D = t.shape[2]
    R = arm_i.shape[2]
    nf = len(s.free_dof)
    fb = np.flatnonzero(ratio > 0)
    bi, bj = np.asarray(s.bond_i)[fb], np.asarray(s.bond_j)[fb]
    a, r = np.arange(D), np.arange(R)
    cols, vals = [], []
    for d in range(D - 1):  # direction-major, as Pattern.weights repeats the ratios
        cols.append(np.concatenate([pos[bi[:, None] * D + a], pos[bj[:, None] * D + a],
                                    rpos[bi[:, None] * R + r], rpos[bj[:, None] * R + r]],
                                   axis=1))
        tt = t[fb, d]
        vals.append(np.concatenate([tt, -tt, arm_i[fb, d], arm_j[fb, d]], axis=1))
    return (np.concatenate(cols), np.concatenate(vals).astype(np.float64),
            (fb, ratio[fb].astype(np.float64)), nf + len(free_rot))


def transverse_basis(unit: np.ndarray) -> tuple[np.ndarray, ...]:
    """An orthonormal basis of the plane normal to each unit vector ``unit (B, D)``: one
    ``(B, D)`` array in 2D (``n`` turned by 90 degrees), two in 3D (``t1`` from the axis
    least aligned with ``n``, ``t2 = n x t1``); ``sum_t t t^T = I - n n^T``."""
    if unit.shape[1] == 2:
        return (np.stack([-unit[:, 1], unit[:, 0]], axis=1),)
    axis = np.eye(3)[np.argmin(np.abs(unit), axis=1)]
    t1 = axis - np.sum(axis * unit, axis=1, keepdims=True) * unit
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(unit, t1)


def _value_map(A, nf: int):
    """K's CSC structure (every diagonal entry included) and the map ``M`` with
    ``K.data = M @ kb``: bond b adds ``kb_b u_r u_c`` to entry (r, c) for every pair (r, c)
    of the free dofs in its row of the incidence ``A`` (values ``u``)."""
    import scipy.sparse as sp

    # A's rows as a padded (B, q) table of free-dof columns and values
    B, counts = A.shape[0], np.diff(A.indptr)
    row = np.repeat(np.arange(B), counts)
    slot = np.arange(A.nnz) - np.repeat(A.indptr[:-1], counts)
    cols = np.full((B, int(counts.max(initial=0))), -1, np.int64)
    vals = np.zeros(cols.shape)
    cols[row, slot], vals[row, slot] = A.indices, A.data
    b, i, j = np.nonzero((cols >= 0)[:, :, None] & (cols >= 0)[:, None, :])
    r, c = cols[b, i], cols[b, j]
    w = vals[b, i] * vals[b, j]
    # the diagonal is always present (floor springs, shifts and empty rows land there)
    d = np.arange(nf)
    lin = np.concatenate([c * nf + r, d * nf + d])
    uniq, inv = np.unique(lin, return_inverse=True)
    rows, ccol = uniq % nf, uniq // nf
    indptr = np.concatenate([[0], np.cumsum(np.bincount(ccol, minlength=nf))])
    M = sp.csr_matrix((w, (inv[:len(w)], b)), shape=(len(uniq), B))
    diag = inv[len(w):]
    return indptr, rows.astype(np.int32), M, diag


def build_map(pat: Pattern) -> bool:
    """Build ``pat``'s value map (see :class:`Pattern`) unless it is above the size limit;
    whether it has one."""
    c = pat.cache
    if c["kmap"] is None:
        counts = np.diff(pat.A.indptr)
        if int(np.sum(counts * counts)) <= _MAP_MAX_ENTRIES:
            c["kmap"] = _value_map(pat.A, pat.n)
    return c["kmap"] is not None


def _mapped_values(pat: Pattern, kb: np.ndarray, kf: float, shift: float):
    """K's values on the mapped structure (:attr:`Pattern.kmap`) and the mask of the
    nonzeros."""
    indptr, indices, M, diag = pat.kmap
    data = M @ pat.weights(kb)
    if len(pat.floor) and kf:
        data[diag[pat.floor]] += kf
    if shift:
        data[diag] += shift
    return data, data != 0


def _mapped_matrix(pat: Pattern, data, nz):
    """The CSC matrix of the mapped values without their exact zeros (cancelling
    incidences, zero constants: the product form drops them too; kept, they would only add
    fill)."""
    import scipy.sparse as sp

    indptr, indices = pat.kmap[:2]
    if not nz.all():
        counts = np.add.reduceat(nz, indptr[:-1])  # every column holds its diagonal
        indices, indptr = indices[nz], np.concatenate([[0], np.cumsum(counts)])
    K = sp.csc_matrix((data[nz], indices.copy(), indptr.copy()), shape=(pat.n, pat.n))
    K.has_sorted_indices = True
    return K


def stiffness_matrix(pat: Pattern, kb: np.ndarray, kf: float = 0.0, shift: float = 0.0):
    """The scaled linear stiffness on the free dofs as a scipy CSC matrix (sorted indices):
    ``A^T diag(kb) A + kf`` on the floor dofs ``+ shift I``."""
    import scipy.sparse as sp

    kb = np.asarray(kb, np.float64)
    if pat.kmap is not None:
        return _mapped_matrix(pat, *_mapped_values(pat, kb, kf, shift))
    K = pat.At @ sp.diags(pat.weights(kb)) @ pat.A
    diag = np.full(pat.n, float(shift))
    if len(pat.floor) and kf:
        diag[pat.floor] += kf
    if np.any(diag):
        K = K + sp.diags(diag)
    K = K.tocsc()
    K.sort_indices()
    return K


def stiffness_to_factorise(pat: Pattern, kb: np.ndarray, kf: float):
    """:func:`stiffness_matrix` for a factorisation, which copies the values: with the same
    zeros as last time, the new values are written into the last call's matrix (no new
    scipy matrix)."""
    pat.cache["assembled"] += 1
    if pat.kmap is None and not (pat.cache["assembled"] >= 2 and build_map(pat)):
        return stiffness_matrix(pat, kb, kf)
    data, nz = _mapped_values(pat, np.asarray(kb, np.float64), kf, 0.0)
    last = pat.cache["template"]
    if last and np.array_equal(last[0], nz):
        last[1].data[:] = data[nz]
        return last[1]
    K = _mapped_matrix(pat, data, nz)
    last[:] = [nz, K]
    return K
