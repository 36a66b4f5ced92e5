r"""The assembled linear stiffness on the host: sparsity pattern, assembly, factorisation and
the direct solve that JAX code calls on the host (a primitive lowered to a Python callback).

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
and the right-hand side; a model without one sends its structural arrays with every call.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.core import Primitive
from jax.interpreters import batching, mlir

from .model import Model, bond_constants

__all__ = ["Pattern", "pattern", "stiffness_matrix", "direct_solve", "register_structure",
           "structure_key", "prepare", "clear_caches", "DIRECT_BACKEND"]

#: sparse direct factorisation: "auto" (CHOLMOD when scikit-sparse is installed, else
#: SuperLU), "cholmod" or "superlu"
DIRECT_BACKEND = "auto"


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
      the positions of the diagonal entries. Built (up to :data:`MAP_MAX_ENTRIES`) when a
      pattern is assembled a second time, or by :func:`prepare`: it costs ~10 product
      assemblies to build and makes each later one 2-8x cheaper (41x15: ~40 us against
      ~300 us). Without it K is assembled as ``A^T diag(kb) A``.
    """

    A: object  # scipy CSR (B, n)
    At: object  # scipy CSR (n, B)
    floor: np.ndarray
    n: int
    cache: dict

    @property
    def symbolic(self) -> list:
        return self.cache["symbolic"]

    @property
    def kmap(self) -> tuple | None:
        return self.cache["kmap"]


_STRUCTURES: OrderedDict = OrderedDict()  # structure key -> structural arrays (numpy)
_PATTERNS: OrderedDict = OrderedDict()  # pattern key -> Pattern
_FACTORS: OrderedDict = OrderedDict()  # (pattern key, kb, kf) -> solve
_MAX_STRUCTURES = 64
#: the largest number of incidence products (sum over bonds of (nonzero dofs)^2, 16 per
#: bond in 2D, 36 in 3D) for which a pattern builds the map constants -> K values (12 bytes
#: each; see :class:`Pattern`)
MAP_MAX_ENTRIES = 4_000_000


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
    cache = {"symbolic": [], "kmap": None, "template": [], "assembled": 0}
    pat = Pattern(A, A.T.tocsr(), floor_free, nf, cache)
    _PATTERNS[key] = pat
    while len(_PATTERNS) > 8:
        _PATTERNS.popitem(last=False)
    return pat


def _build_map(pat: Pattern) -> bool:
    """Build ``pat``'s value map (see :class:`Pattern`) unless it is above the size limit;
    whether it has one."""
    c = pat.cache
    if c["kmap"] is None:
        counts = np.diff(pat.A.indptr)
        if int(np.sum(counts * counts)) <= MAP_MAX_ENTRIES:
            c["kmap"] = _value_map(pat.A, pat.n)
    return c["kmap"] is not None


def _mapped_values(pat: Pattern, kb: np.ndarray, kf: float, shift: float):
    """K's values on the mapped structure (:attr:`Pattern.kmap`) and the mask of the
    nonzeros."""
    indptr, indices, M, diag = pat.kmap
    data = M @ kb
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
    K = pat.At @ sp.diags(kb) @ pat.A
    diag = np.full(pat.n, float(shift))
    if len(pat.floor) and kf:
        diag[pat.floor] += kf
    if np.any(diag):
        K = K + sp.diags(diag)
    K = K.tocsc()
    K.sort_indices()
    return K


def _stiffness_to_factorise(pat: Pattern, kb: np.ndarray, kf: float):
    """:func:`stiffness_matrix` for a factorisation, which copies the values: with the same
    zeros as last time, the new values are written into the last call's matrix (no new
    scipy matrix: ~40 us at 41x15)."""
    pat.cache["assembled"] += 1
    if pat.kmap is None and not (pat.cache["assembled"] >= 2 and _build_map(pat)):
        return stiffness_matrix(pat, kb, kf)
    data, nz = _mapped_values(pat, np.asarray(kb, np.float64), kf, 0.0)
    last = pat.cache["template"]
    if last and np.array_equal(last[0], nz):
        last[1].data[:] = data[nz]
        return last[1]
    K = _mapped_matrix(pat, data, nz)
    last[:] = [nz, K]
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


def _analysis(pat: Pattern, K, cholmod):
    """CHOLMOD's symbolic analysis of K's pattern (cached on ``pat`` while K's pattern is
    the same)."""
    sym = pat.symbolic
    if not (sym and np.array_equal(sym[0], K.indptr) and np.array_equal(sym[1], K.indices)):
        sym[:] = [K.indptr.copy(), K.indices.copy(), cholmod.analyze(K)]
    return sym[2]


def factorise(pat: Pattern, K):
    """A solver ``b -> K^{-1} b`` for the SPD matrix K with ``pat``'s pattern: CHOLMOD (the
    symbolic analysis reused across calls) when scikit-sparse is installed, else SuperLU
    with a symmetric ordering."""
    cholmod = _cholmod()
    if cholmod is not None:
        return _analysis(pat, K, cholmod).cholesky(K)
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
    solve = factorise(pat, _stiffness_to_factorise(pat, kb, kf))
    _FACTORS[fkey] = solve
    while len(_FACTORS) > 4:
        _FACTORS.popitem(last=False)
    return solve


def prepare(model: Model, theta: dict) -> None:
    """Build the pattern of ``model`` (registered structure) and CHOLMOD's symbolic analysis
    of its stiffness for the constants in ``theta`` (concrete arrays): the per-lattice part
    of a direct solve, done once when a solve is compiled, so that a run pays only the
    numeric factorisation (~0.4 ms instead of ~2 ms cold at 41x15)."""
    if not (model.structure and model.structure in _STRUCTURES):
        return
    pat = pattern(*_STRUCTURES[model.structure], key=model.structure)
    _build_map(pat)
    kb = np.asarray(bond_constants(model, theta) / model.k_scale, np.float64)
    kf = float(theta["floor_stiffness"] / model.k_scale) if model.compliant else 0.0
    K = _stiffness_to_factorise(pat, kb, kf)
    cholmod = _cholmod()
    if cholmod is not None:
        _analysis(pat, K, cholmod)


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


def _host_solve(*args, key: int, N: int, nbatch: int):
    """The host side of :func:`direct_solve` on numpy arrays: operands ``(kbf, rhs)`` for a
    registered structure ``key``, else ``(ref_vec, ref_len, bond_i, bond_j, free_dof,
    floor_free, kbf, rhs)``; ``kbf = [kb..., kf]``. ``nbatch`` leading axes of ``kbf`` and
    ``rhs`` are a batch (vmap), solved one after the other."""
    *struct, kbf, rhs = (np.asarray(a) for a in args)

    def one(kbf, rhs):
        if key:
            return _solve_keyed(key, kbf, rhs)
        return _solve_arrays(*struct, N, kb=kbf[:-1], kf=kbf[-1], rhs=rhs)

    if not nbatch:
        return one(kbf, rhs)
    kb2, r2 = kbf.reshape(-1, kbf.shape[-1]), rhs.reshape(-1, rhs.shape[-1])
    return np.stack([one(k, r) for k, r in zip(kb2, r2, strict=True)]).reshape(rhs.shape)


# The host solve as a primitive whose CPU lowering calls Python directly (XLA hands it numpy
# views): ~25 us per call against ~80 us for jax.pure_callback, which puts its operands on a
# device and back (two calls per L-BFGS solve on the paper's lattice, where a whole
# equilibrium takes ~1 ms). Inside sharded (SPMD) computations the lowering is
# jax.pure_callback's, with its sharding rules.
_host_solve_p = Primitive("jaxlattice_host_solve")
_host_solve_p.def_impl(lambda *a, **p: jnp.asarray(_host_solve(*a, **p)))
_host_solve_p.def_abstract_eval(lambda *a, **p: jax.core.ShapedArray(a[-1].shape, a[-1].dtype))


def _host_solve_lowering(ctx, *args, **params):
    out_aval = ctx.avals_out[0]

    def callback(*a):
        return (np.asarray(_host_solve(*a, **params), out_aval.dtype),)

    if getattr(ctx.module_context.axis_context, "num_devices", 0) == 1:
        res, _, _ = mlir.emit_python_callback(ctx, callback, None, list(args), ctx.avals_in,
                                              ctx.avals_out, has_side_effect=False,
                                              returns_token=False)
        return res
    out = jax.ShapeDtypeStruct(out_aval.shape, out_aval.dtype)
    return mlir.lower_fun(lambda *a: jax.pure_callback(lambda *b: callback(*b)[0], out, *a),
                          multiple_results=False)(ctx, *args)


def _host_solve_batch(args, dims, **params):
    *struct, kbf, rhs = args
    *sdims, kdim, rdim = dims
    if any(d is not None for d in sdims):
        raise NotImplementedError("direct_solve: vmapping over the lattice structure")
    size = kbf.shape[kdim] if kdim is not None else rhs.shape[rdim]
    lead = lambda x, d: (jnp.moveaxis(x, d, 0) if d is not None
                         else jnp.broadcast_to(x, (size, *x.shape)))
    out = _host_solve_p.bind(*struct, lead(kbf, kdim), lead(rhs, rdim),
                             **{**params, "nbatch": params["nbatch"] + 1})
    return out, 0


mlir.register_lowering(_host_solve_p, _host_solve_lowering, platform="cpu", cacheable=False)
batching.primitive_batchers[_host_solve_p] = _host_solve_batch


def direct_solve(model: Model, theta: dict, rhs: jax.Array) -> jax.Array:
    """Solve ``K x = rhs`` with the assembled scaled linear stiffness K (free dofs), by a
    sparse direct factorisation on the host (not differentiable by itself; the equilibrium
    wraps it in ``custom_root``/``custom_linear_solve``). ``rhs (n,)`` in units of the load;
    returns ``x (n,)`` in scaled displacement units."""
    kb = jax.lax.stop_gradient(bond_constants(model, theta) / model.k_scale)
    kf = (jax.lax.stop_gradient(theta["floor_stiffness"]) / model.k_scale if model.compliant
          else jnp.zeros((), kb.dtype))
    kbf = jnp.concatenate([kb, jnp.reshape(kf, (1,)).astype(kb.dtype)])
    rhs = jax.lax.stop_gradient(rhs)
    if model.structure and model.structure in _STRUCTURES:
        return _host_solve_p.bind(kbf, rhs, key=int(model.structure), N=model.n_particles,
                                  nbatch=0)
    return _host_solve_p.bind(model.ref_vec, model.ref_len, model.bond_i, model.bond_j,
                              model.free_dof, model.floor_free, kbf, rhs, key=0,
                              N=model.n_particles, nbatch=0)
