r"""The assembled linear stiffness on the host: sparsity pattern, assembly, factorisation and
the direct solve that JAX code calls through ``jax.pure_callback``.

The scaled linear stiffness on the free dofs is

.. math::  K = A^T \operatorname{diag}(k_b / k) A \;[+\; k_f / k \text{ on the floor dofs}],

with ``A (B, n)`` the bond-dof incidence (``+n_b`` on the free dofs of i, ``-n_b`` on those of
j, ``n_b`` the reference bond direction). Three levels of work, each cached by what it depends
on:

* the *pattern* (:class:`Pattern`) depends only on the lattice and the boundary: ``A`` and,
  once K has been assembled, CHOLMOD's symbolic analysis of it (the fill-reducing ordering:
  a third of a cold factorisation's time);
* the *numeric factorisation* depends on the spring constants (cached by their values, so the
  same scene solved again, or the adjoint of a solve, reuses it);
* each solve is two triangular solves.

A model built by :func:`jaxlattice.build_model` carries a static ``structure`` key under which
its structural arrays are registered here, so the callback passes only the spring constants
and the right-hand side (each callback operand costs ~40 us on the CPU); a model without one
sends its structural arrays with every call.
"""

from __future__ import annotations

import functools
import hashlib
from collections import OrderedDict
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .model import Model, bond_constants

__all__ = ["Pattern", "pattern", "stiffness_matrix", "direct_solve", "register_structure",
           "structure_key", "DIRECT_BACKEND"]

#: sparse direct factorisation: "auto" (CHOLMOD when scikit-sparse is installed, else
#: SuperLU), "cholmod" or "superlu"
DIRECT_BACKEND = "auto"


class Pattern(NamedTuple):
    """The linear stiffness's structure (see module docstring): the incidence ``A (B, n)``
    and its transpose (scipy CSR), the free-dof indices ``floor`` of the compliant floor's
    springs, and ``symbolic``: a list holding CHOLMOD's analysis ``(indptr, indices,
    factor)`` of the last pattern of K factorised (K's pattern can only shrink, where a
    spring constant is exactly zero; a different pattern is analysed anew)."""

    A: object  # scipy CSR (B, n)
    At: object  # scipy CSR (n, B)
    floor: np.ndarray
    n: int
    symbolic: list


_STRUCTURES: OrderedDict = OrderedDict()  # structure key -> structural arrays (numpy)
_PATTERNS: OrderedDict = OrderedDict()  # pattern key -> Pattern
_FACTORS: OrderedDict = OrderedDict()  # (pattern key, kb, kf) -> solve
_MAX_STRUCTURES = 64


def structure_key(ref_vec, bi, bj, free_dof, floor_free, n_particles: int) -> int:
    """A content hash (64-bit int, stable across processes) of the arrays that fix K's
    pattern."""
    h = hashlib.blake2b(digest_size=8)
    for a in (ref_vec, bi, bj, free_dof, floor_free):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    h.update(str(int(n_particles)).encode())
    return int.from_bytes(h.digest(), "little") or 1


def register_structure(ref_vec, ref_len, bi, bj, free_dof, floor_free, n_particles: int) -> int:
    """Register a model's structural arrays for keyed host solves; returns the key."""
    key = structure_key(ref_vec, bi, bj, free_dof, floor_free, n_particles)
    _STRUCTURES[key] = (ref_vec, ref_len, bi, bj, free_dof, floor_free, int(n_particles))
    _STRUCTURES.move_to_end(key)
    while len(_STRUCTURES) > _MAX_STRUCTURES:
        _STRUCTURES.popitem(last=False)
    return key


def pattern(ref_vec, ref_len, bi, bj, free_dof, floor_free, N, key: int | None = None
            ) -> Pattern:
    """The :class:`Pattern` of a network, cached by ``key`` (by default the content hash
    :func:`structure_key`, the key :func:`register_structure` gives the same arrays)."""
    import scipy.sparse as sp

    if key is None:
        key = structure_key(ref_vec, bi, bj, free_dof, floor_free, N)
    if key in _PATTERNS:
        _PATTERNS.move_to_end(key)
        return _PATTERNS[key]
    ref_vec, ref_len = np.asarray(ref_vec, np.float64), np.asarray(ref_len, np.float64)
    bi, bj, free_dof = np.asarray(bi), np.asarray(bj), np.asarray(free_dof)
    floor_free = np.asarray(floor_free)
    B, D = ref_vec.shape
    nf = len(free_dof)
    unit = ref_vec / ref_len[:, None]
    pos = -np.ones(N * D, np.int64)
    pos[free_dof] = np.arange(nf)
    a = np.arange(D)
    cols = pos[np.concatenate([bi[:, None] * D + a, bj[:, None] * D + a], axis=1)]  # (B, 2D)
    vals = np.concatenate([unit, -unit], axis=1)
    ok = (cols >= 0) & (vals != 0)  # exact zeros (axis-aligned bonds) add no fill
    indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))])
    A = sp.csr_matrix((vals[ok], cols[ok], indptr), shape=(B, nf))
    pat = Pattern(A, A.T.tocsr(), floor_free, nf, [])
    _PATTERNS[key] = pat
    while len(_PATTERNS) > 8:
        _PATTERNS.popitem(last=False)
    return pat


def stiffness_matrix(pat: Pattern, kb: np.ndarray, kf: float = 0.0, shift: float = 0.0):
    """The scaled linear stiffness on the free dofs as a scipy CSC matrix (sorted indices):
    ``A^T diag(kb) A + kf`` on the floor dofs ``+ shift I``."""
    import scipy.sparse as sp

    K = pat.At @ sp.diags(np.asarray(kb, np.float64)) @ pat.A
    diag = np.full(pat.n, float(shift))
    if len(pat.floor) and kf:
        diag[pat.floor] += kf
    if np.any(diag):
        K = K + sp.diags(diag)
    K = K.tocsc()
    K.sort_indices()
    return K


def _cholmod():
    if DIRECT_BACKEND not in ("auto", "cholmod", "superlu"):
        raise ValueError(f"DIRECT_BACKEND must be 'auto', 'cholmod' or 'superlu', got "
                         f"{DIRECT_BACKEND!r}")
    if DIRECT_BACKEND == "superlu":
        return None
    try:
        from sksparse import cholmod
    except ImportError:
        if DIRECT_BACKEND == "cholmod":
            raise ValueError("DIRECT_BACKEND = 'cholmod' needs scikit-sparse: pip install "
                             "'jaxlattice[fast]' (and libsuitesparse-dev)") from None
        return None
    return cholmod


def factorise(pat: Pattern, K):
    """A solver ``b -> K^{-1} b`` for the SPD matrix K with ``pat``'s pattern: CHOLMOD (the
    symbolic analysis reused across calls) when scikit-sparse is installed, else SuperLU
    with a symmetric ordering."""
    cholmod = _cholmod()
    if cholmod is not None:
        sym = pat.symbolic
        if not (sym and np.array_equal(sym[0], K.indptr) and np.array_equal(sym[1], K.indices)):
            sym[:] = [K.indptr.copy(), K.indices.copy(), cholmod.analyze(K)]
        return sym[2].cholesky(K)
    from scipy.sparse.linalg import splu

    lu = splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options=dict(SymmetricMode=True))
    return lu.solve


def factor(pat: Pattern, kb: np.ndarray, kf: float, key: int):
    """The factorisation of the scaled stiffness for constants ``kb`` (cached by value, under
    the pattern's ``key``)."""
    fkey = (key, DIRECT_BACKEND, hash(kb.tobytes()), float(kf))
    if fkey in _FACTORS:
        _FACTORS.move_to_end(fkey)
        return _FACTORS[fkey]
    solve = factorise(pat, stiffness_matrix(pat, kb, kf))
    _FACTORS[fkey] = solve
    while len(_FACTORS) > 4:
        _FACTORS.popitem(last=False)
    return solve


def clear_caches(patterns: bool = True) -> None:
    """Forget cached factorisations (and, by default, patterns with their symbolic
    analyses): benchmarks time cold solves this way."""
    _FACTORS.clear()
    if patterns:
        _PATTERNS.clear()


def _solve_arrays(ref_vec, ref_len, bi, bj, free_dof, floor_free, N, kb, kf, rhs, key=None):
    if key is None:
        key = structure_key(ref_vec, bi, bj, free_dof, floor_free, N)
    pat = pattern(ref_vec, ref_len, bi, bj, free_dof, floor_free, N, key)
    solve = factor(pat, np.asarray(kb, np.float64), float(kf), key)
    rhs = np.asarray(rhs)
    return np.asarray(solve(rhs.astype(np.float64)), rhs.dtype)


def _solve_keyed(key, kbf, rhs):
    arrays = _STRUCTURES.get(key)
    if arrays is None:
        raise RuntimeError("jaxlattice: the model's structure is no longer registered (more "
                           f"than {_MAX_STRUCTURES} lattices built since); rebuild the model "
                           "with jaxlattice.build_model")
    kbf = np.asarray(kbf)
    return _solve_arrays(*arrays, kb=kbf[:-1], kf=kbf[-1], rhs=rhs, key=key)


def direct_solve(model: Model, theta: dict, rhs: jax.Array) -> jax.Array:
    """Solve ``K x = rhs`` with the assembled scaled linear stiffness K (free dofs), by a
    sparse direct factorisation on the host (not differentiable by itself; the equilibrium
    wraps it in ``custom_root``/``custom_linear_solve``). ``rhs (n,)`` in units of the load;
    returns ``x (n,)`` in scaled displacement units."""
    kb = jax.lax.stop_gradient(bond_constants(model, theta) / model.k_scale)
    kf = (jax.lax.stop_gradient(theta["floor_stiffness"]) / model.k_scale if model.compliant
          else jnp.zeros((), kb.dtype))
    out = jax.ShapeDtypeStruct(rhs.shape, rhs.dtype)
    rhs = jax.lax.stop_gradient(rhs)
    if model.structure and model.structure in _STRUCTURES:
        kbf = jnp.concatenate([kb, jnp.reshape(kf, (1,)).astype(kb.dtype)])
        return jax.pure_callback(functools.partial(_solve_keyed, model.structure), out, kbf,
                                 rhs, vmap_method="sequential")
    cb = functools.partial(_solve_arrays, N=model.n_particles)
    return jax.pure_callback(
        lambda rv, rl, bi, bj, fd, ff, kb, kf, b: cb(rv, rl, bi, bj, fd, ff, kb=kb, kf=kf,
                                                     rhs=b),
        out, model.ref_vec, model.ref_len, model.bond_i, model.bond_j, model.free_dof,
        model.floor_free, kb, kf, rhs, vmap_method="sequential")
