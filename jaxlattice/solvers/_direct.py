"""The sparse direct solve of the linear stiffness on the host, callable from JAX code.

K (see :mod:`jaxlattice.network._stiffness`) is factorised by CHOLMOD or SuperLU (scipy,
symmetric ordering). CHOLMOD comes from whichever of two packages is installed:

* cvxopt (``pip install 'jaxlattice[fast]'``: its wheel bundles SuiteSparse and OpenBLAS,
  no system packages; GPL-3, hence optional), ordered by this library's geometric nested
  dissection (:mod:`jaxlattice.solvers._ordering`). Preferred when both are installed:
  measured on 2 cores (this machine, one process, median of 5), the numeric factorisation
  and solve of a 401 x 150 random network take 0.14 s against scikit-sparse's 0.26 s, of a
  401 x 150 triangular lattice 0.38 s against 0.74 s;
* scikit-sparse (needs the system's SuiteSparse, ``libsuitesparse-dev``), whose symbolic
  analysis is reused while the pattern is the same.

Without either, SuperLU (scipy) factorises K in symmetric mode without pivoting, above
:data:`_AMD_MAX` unknowns in the same nested-dissection order (K's values are carried to
the permuted matrix by a map built once per pattern): 3D 21 x 21 x 10 in 0.54 s instead of
5.9 s after SuperLU's minimum degree, 2D 401 x 150 in 0.71 s instead of 1.10 s.

The factorisation is cached with the structure by the constants' values, so the same scene
solved again, or the adjoint of a solve, reuses it. The solve is a JAX primitive
whose CPU lowering calls Python directly (XLA hands it numpy views; cheaper than
``jax.pure_callback``, which puts its operands on a device and back), with a batching rule
(a vmapped solve runs its entries one after the other). Inside sharded (SPMD) computations
it lowers to ``jax.pure_callback``.

The structure and the backend are parameters of the primitive, hence of every compiled
executable that calls it: a compiled solve keeps its structure alive, and cannot be reused
for another backend.
"""

from __future__ import annotations

import functools
import importlib

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.core import Primitive
from jax.interpreters import batching, mlir

from ..energy import Stiffness
from ..network import (
    Model,
    Params,
    Pattern,
    Structure,
    build_map,
    compressed,
    live_structures,
    stiffness_to_factorise,
)

__all__ = ["BACKENDS", "direct_solve", "factor", "prepare", "clear_caches",
           "cholmod_provider"]

#: sparse direct factorisations: "auto" (CHOLMOD when cvxopt or scikit-sparse is
#: installed, else SuperLU), "cholmod" or "superlu"
BACKENDS = ("auto", "cholmod", "superlu")
#: the packages that provide CHOLMOD, in the order they are preferred
PROVIDERS = ("cvxopt", "sksparse")
_FACTORS_KEPT = 4  # factorisations kept per structure (by the constants' values)
#: up to this many unknowns cvxopt's CHOLMOD keeps its own ordering (AMD): the nested
#: dissection pays from a few thousand 3D unknowns on (cubic 21x21x10, 11 907 unknowns:
#: numeric factorisation 0.14 s after it), and below costs its imports (scipy's csgraph
#: for the positions: 0.2 s of a 41x15 scene's first solve)
_AMD_MAX = 4000


@functools.cache
def _importable(name: str) -> bool:
    try:
        importlib.import_module(f"{name}.cholmod")
    except ImportError:
        return False
    return True


def cholmod_provider() -> str | None:
    """The installed package that provides CHOLMOD: ``"cvxopt"`` (``pip install
    'jaxlattice[fast]'``, a wheel), ``"sksparse"`` (scikit-sparse, on the system's
    SuiteSparse) or ``None`` (neither: the direct solve uses SuperLU)."""
    return next((p for p in PROVIDERS if _importable(p)), None)


def _provider(backend: str) -> str | None:
    """The CHOLMOD provider the direct solve of ``backend`` uses (``None``: SuperLU)."""
    if backend not in BACKENDS:
        raise ValueError(f"[solver] direct_backend must be one of {', '.join(BACKENDS)}, got "
                         f"{backend!r}")
    if backend == "superlu":
        return None
    provider = cholmod_provider()
    if provider is None and backend == "cholmod":
        raise ValueError("[solver] direct_backend = 'cholmod' needs CHOLMOD: pip install "
                         "'jaxlattice[fast]' (cvxopt's wheel, no system packages), or "
                         "scikit-sparse on the system's SuiteSparse; or use 'auto'")
    return provider


def _cholmod(backend: str):
    """Validate ``backend``; scikit-sparse's ``cholmod`` module when it is the provider."""
    if _provider(backend) != "sksparse":
        return None
    from sksparse import cholmod

    return cholmod


class _CvxoptFactor:
    """A CHOLMOD factorisation held by cvxopt: ``b -> K^{-1} b`` for ``b (n,)`` or ``(n,
    k)``. cvxopt's numeric factorisation overwrites the symbolic object it is given, so each
    factorisation owns one; :meth:`release` (when it leaves its structure's cache) returns
    the object to the pattern's pool for the next factorisation of the same pattern, and
    the released factor refuses to solve (never a silent answer for other constants)."""

    __slots__ = ("F", "pool", "key")

    def __init__(self, F, pool: list, key: tuple):
        self.F, self.pool, self.key = F, pool, key

    def __call__(self, b):
        from cvxopt import cholmod, matrix

        if self.F is None:
            raise RuntimeError("this CHOLMOD factorisation was released (it left its "
                               "structure's cache): factorise again")
        b = np.asarray(b, np.float64)
        X = matrix(b.reshape(len(b), -1))
        cholmod.solve(self.F, X)
        return np.array(X).reshape(b.shape)

    def release(self) -> None:
        if self.F is not None:
            if len(self.pool) <= _FACTORS_KEPT:
                self.pool.append((self.key, self.F))
            self.F = None


def _release(entry) -> None:
    """Hand a cached factorisation's resources back (cvxopt's factor object)."""
    release = getattr(entry[0], "release", None)
    if release is not None:
        release()


def _cvxopt_lower(K):
    """The lower triangle of the CSC matrix ``K`` as a cvxopt sparse matrix."""
    from cvxopt import spmatrix

    n = K.shape[0]
    cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(K.indptr))
    rows = K.indices.astype(np.int64)
    low = rows >= cols
    return spmatrix(np.ascontiguousarray(K.data[low], np.float64), rows[low], cols[low],
                    (n, n))


def _nd_order(structure: Structure, pat: Pattern) -> np.ndarray:
    """This library's nested-dissection order of ``pat``'s unknowns (computed once per
    pattern, shared by cvxopt's CHOLMOD and SuperLU)."""
    from ._ordering import structure_order

    if pat.cache.get("perm") is None:
        pat.cache["perm"] = structure_order(structure)
    return pat.cache["perm"]


def _cvxopt_symbolic(structure: Structure, pat: Pattern, K, A):
    """A symbolic CHOLMOD factorisation of K's pattern (``A``: K's lower triangle in
    cvxopt): one from the pool when it has one of this pattern, else a new analysis, in
    this library's nested-dissection order (computed once per pattern)."""
    from cvxopt import cholmod, matrix

    c = pat.cache.setdefault("cvxopt", {"pool": []})
    for i, ((ip, ix), F) in enumerate(c["pool"]):
        if np.array_equal(ip, K.indptr) and np.array_equal(ix, K.indices):
            c["pool"].pop(i)
            return F, (ip, ix)
    key = (K.indptr.copy(), K.indices.copy())
    if pat.n <= _AMD_MAX:  # small: CHOLMOD's own AMD does as well
        return cholmod.symbolic(A, uplo="L"), key
    return cholmod.symbolic(A, p=matrix(_nd_order(structure, pat)), uplo="L"), key


def _permuted(structure: Structure, pat: Pattern, K):
    """``(P K P^T, p)`` in this library's nested-dissection order ``p`` (CSC): the map from
    K's values to the permuted matrix's is built once per pattern of K."""
    import scipy.sparse as sp

    p = _nd_order(structure, pat)
    c = pat.cache.setdefault("superlu", {})
    hit = c.get("map")
    if not (hit and np.array_equal(hit[0], K.indptr) and np.array_equal(hit[1], K.indices)):
        ids = sp.csc_matrix((np.arange(1.0, K.nnz + 1.0), K.indices, K.indptr), K.shape)
        Kp = ids[p][:, p].tocsc()
        Kp.sort_indices()
        c["map"] = hit = (K.indptr.copy(), K.indices.copy(), Kp.indptr, Kp.indices,
                          Kp.data.astype(np.int64) - 1)
    return sp.csc_matrix((K.data[hit[4]], hit[3], hit[2]), K.shape), p


def _superlu(structure: Structure, pat: Pattern, K):
    """SuperLU's factorisation of the SPD matrix K as a solver ``b -> K^{-1} b`` (``b (n,)``
    or ``(n, k)``): symmetric mode without pivoting, ordered by minimum degree up to
    :data:`_AMD_MAX` unknowns and by this library's nested dissection above (3D 21x21x10,
    11 907 unknowns: 1.0 s against 16 s; 2D 401x150: 0.7 against 1.2 s, 2 cores)."""
    from scipy.sparse.linalg import splu

    opts = dict(diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
    if pat.n <= _AMD_MAX:
        return splu(K, permc_spec="MMD_AT_PLUS_A", **opts).solve
    Kp, p = _permuted(structure, pat, K)
    lu = splu(Kp, permc_spec="NATURAL", **opts)

    def solve(b):
        x = np.empty_like(b, dtype=np.float64)
        x[p] = lu.solve(np.asarray(b, np.float64)[p])
        return x

    return solve


def _analysis(pat: Pattern, K, cholmod):
    """CHOLMOD's symbolic analysis of K's pattern (cached on ``pat`` while K's pattern is
    the same)."""
    sym = pat.symbolic
    if not (sym and np.array_equal(sym[0], K.indptr) and np.array_equal(sym[1], K.indices)):
        sym[:] = [K.indptr.copy(), K.indices.copy(), cholmod.analyze(K)]
    return sym[2]


def _factorise(structure: Structure, pat: Pattern, K, backend: str):
    """A solver ``b -> K^{-1} b`` for the symmetric matrix K with ``pat``'s pattern: a
    Cholesky factorisation (CHOLMOD) where K is positive definite, SuperLU otherwise. A
    network with compressive prestress (``Stiffness.positive_definite`` False: the stress
    stiffness of compressed contacts) may be indefinite and still regular -- a particle
    that can only roll, whose rolling only that stress stiffness decides -- and is factorised
    by SuperLU when CHOLMOD finds K not positive definite."""
    provider = _provider(backend)
    indefinite = compressed(structure.transverse)  # Stiffness.positive_definite's rule
    try:
        if provider == "sksparse":
            return _analysis(pat, K, _cholmod(backend)).cholesky(K)
        if provider == "cvxopt":
            from cvxopt import cholmod

            A = _cvxopt_lower(K)
            F, key = _cvxopt_symbolic(structure, pat, K, A)
            cholmod.numeric(A, F)  # ArithmeticError: not positive definite (F is dropped)
            return _CvxoptFactor(F, pat.cache["cvxopt"]["pool"], key)
    except Exception as err:  # CHOLMOD: not positive definite
        not_definite = (isinstance(err, ArithmeticError) or "PositiveDefinite" in
                        type(err).__name__ or "positive definite" in str(err))
        if not (indefinite and not_definite):
            raise
    return _superlu(structure, pat, K)


def _cached_factor(structure: Structure, kb: np.ndarray, kf: float, backend: str):
    """``(solve, K, stamp)``: the cached factorisation of the scaled stiffness for constants
    ``kb`` (by value), the matrix it factorised and the assembly count when it was made
    (the pattern reuses one matrix for every assembly: K holds these constants' values
    only while no other assembly came after)."""
    pat = structure.pattern()
    cache = pat.cache["factors"]
    fkey = (backend, hash(kb.tobytes()), float(kf))
    if fkey in cache:
        cache.move_to_end(fkey)
        return cache[fkey]
    K = stiffness_to_factorise(pat, kb, kf)
    cache[fkey] = (_factorise(structure, pat, K, backend), K, pat.cache["assembled"])
    while len(cache) > _FACTORS_KEPT:
        _release(cache.popitem(last=False)[1])
    return cache[fkey]


def factor(structure: Structure, kb: np.ndarray, kf: float, backend: str = "auto"):
    """The factorisation ``b -> K^{-1} b`` of the scaled stiffness K of ``structure`` for
    constants ``kb`` (cached with the structure by value)."""
    return _cached_factor(structure, kb, kf, backend)[0]


def residual(structure: Structure, kb: np.ndarray, kf: float, x: np.ndarray,
             b: np.ndarray, K=None) -> float:
    """``max |K x - b|``: with the assembled matrix ``K`` when given, else with ``K = A^T
    diag(kb) A (+ kf on the floor dofs)`` applied bond by bond through the incidence."""
    if K is not None:
        r = K @ x - b
    else:
        pat = structure.pattern()
        r = pat.At @ (pat.weights(kb) * (pat.A @ x)) - b
        if len(pat.floor) and kf:
            r[pat.floor] += kf * x[pat.floor]
    return float(np.max(np.abs(r))) if r.size else 0.0


def prepare(model: Model, theta: Params, backend: str = "auto") -> None:
    """Build the pattern of ``model``'s structure and CHOLMOD's symbolic analysis of its
    stiffness for the constants in ``theta`` (concrete arrays), or SuperLU's ordering and
    permutation map: the per-lattice part of a
    direct solve, done when a solve is compiled, so that a run pays only the numeric
    factorisation."""
    if model.structure is None:
        return
    pat = model.structure.pattern()
    build_map(pat)
    K = stiffness_to_factorise(pat, *Stiffness(model, theta).host_constants())
    provider = _provider(backend)
    if provider == "sksparse":
        _analysis(pat, K, _cholmod(backend))
    elif provider == "cvxopt":
        c = pat.cache.get("cvxopt")
        if not (c and any(np.array_equal(k[0], K.indptr) and np.array_equal(k[1], K.indices)
                          for k, _ in c["pool"])):
            F, key = _cvxopt_symbolic(structure=model.structure, pat=pat, K=K,
                                      A=_cvxopt_lower(K))
            pat.cache["cvxopt"]["pool"].append((key, F))
    else:
        import scipy.sparse.linalg  # noqa: F401  (SuperLU's import: 0.08 s of a first solve)

        if pat.n > _AMD_MAX:
            _permuted(model.structure, pat, K)


def clear_caches(patterns: bool = True, compiled: bool = False) -> None:
    """Forget every structure's cached factorisations (and, by default, patterns with their
    symbolic analyses and the algebraic multigrid's host set-ups): benchmarks time cold
    solves this way. Never needed for correctness.

    ``compiled=True`` also drops every compiled executable (``jax.clear_caches()``): each
    one holds about three memory mappings of machine code, and a process that compiles
    thousands of distinct programs (a long notebook session over many lattice sizes, a
    test suite) reaches the kernel's limit of 65530 mappings per process
    (``/proc/sys/vm/max_map_count``), where XLA's compiler crashes the process instead of
    raising. The next solve of each scene compiles again.

    Example::

        >>> import jaxlattice as jl
        >>> jl.solvers.clear_caches(compiled=True)
    """
    for s in live_structures():
        s.forget(patterns)
    if patterns:
        from . import _amg  # the AMG set-ups are per structure too

        _amg.clear_cache()
    if compiled:
        import gc

        jax.clear_caches()
        gc.collect()  # the executables go with their last reference


def _solve_one(structure: Structure, kbf, rhs, backend: str, with_residual: bool = True):
    """One solve -> ``(x, residual)``, the residual ``max |K x - rhs|`` of the solution
    (:func:`residual`: the factorisation's round-off, measured where it is made). NaN
    (never an exception, which would lose a whole vmapped batch) when the constants are
    not finite or the stiffness is singular or not positive definite (zero constants
    leaving the network floppy): the solve then reports ``nonfinite``."""
    kbf, rhs = np.asarray(kbf), np.asarray(rhs)
    nan = lambda: (np.full(rhs.shape, np.nan, rhs.dtype), np.nan)
    # (a finite sum proves every entry finite; only an overflowing one needs the full test)
    if not (np.isfinite(kbf.sum() + rhs.sum())
            or (np.isfinite(kbf).all() and np.isfinite(rhs).all())):
        return nan()
    try:
        kb, kf = np.asarray(kbf[:-1], np.float64), float(kbf[-1])
        b = rhs.astype(np.float64)
        solve, K, stamp = _cached_factor(structure, kb, kf, backend)
        x = np.asarray(solve(b), rhs.dtype)
    except ValueError:
        raise  # a bad backend name: the caller's error
    except Exception:  # SuperLU "exactly singular", CHOLMOD "not positive definite"
        return nan()
    if not with_residual:
        return x, np.nan
    # of the solution returned (float32 or float64); the factorised matrix if it still
    # holds these constants' values (one sparse product), else bond by bond
    intact = stamp == structure.pattern().cache["assembled"]
    return x, residual(structure, kb, kf, x.astype(np.float64), b, K if intact else None)


def _host_solve(*args, structure, N: int, nbatch: int, backend: str, with_residual: bool):
    """The host side of :func:`direct_solve` on numpy arrays -> ``(x, residual)``: operands
    ``(kbf, rhs)`` for a model with a ``structure``, else ``(ref_vec, ref_len, bond_i,
    bond_j, free_dof, floor_free[, stress_ratio], kbf, rhs)``; ``kbf = [kb..., kf]``.
    ``nbatch`` leading axes of ``kbf`` and ``rhs`` are a batch (vmap), solved one after the other;
    ``with_residual=False``: the residual is not computed (NaN; a preconditioner's solves)."""
    *struct, kbf, rhs = (np.asarray(a) for a in args)
    if structure is None:  # the arrays of Structure (the stress ratios last, if any)
        structure = Structure(*struct[:6], N, *struct[6:])
    if not nbatch:
        x, res = _solve_one(structure, kbf, rhs, backend, with_residual)
        return x, np.asarray(res, rhs.dtype)
    kb2, r2 = kbf.reshape(-1, kbf.shape[-1]), rhs.reshape(-1, rhs.shape[-1])
    xs, rs = zip(*(_solve_one(structure, k, r, backend, with_residual)
                   for k, r in zip(kb2, r2, strict=True)), strict=True)
    return (np.stack(xs).reshape(rhs.shape),
            np.asarray(rs, rhs.dtype).reshape(rhs.shape[:-1]))


def _avals(*a, **p):
    rhs = a[-1]
    return (jax.core.ShapedArray(rhs.shape, rhs.dtype),
            jax.core.ShapedArray(rhs.shape[:-1], rhs.dtype))


_host_solve_p = Primitive("jaxlattice_host_solve")
_host_solve_p.multiple_results = True
_host_solve_p.def_impl(lambda *a, **p: tuple(jnp.asarray(o) for o in _host_solve(*a, **p)))
_host_solve_p.def_abstract_eval(_avals)


def _host_solve_lowering(ctx, *args, **params):
    dtypes = [aval.dtype for aval in ctx.avals_out]

    def callback(*a):
        return tuple(np.asarray(o, dt) for o, dt in
                     zip(_host_solve(*a, **params), dtypes, strict=True))

    if getattr(ctx.module_context.axis_context, "num_devices", 0) == 1:
        res, _, _ = mlir.emit_python_callback(ctx, callback, None, list(args), ctx.avals_in,
                                              ctx.avals_out, has_side_effect=False,
                                              returns_token=False)
        return res
    out = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in ctx.avals_out)
    return mlir.lower_fun(lambda *a: jax.pure_callback(callback, out, *a),
                          multiple_results=True)(ctx, *args)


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
    return out, (0, 0)


mlir.register_lowering(_host_solve_p, _host_solve_lowering, platform="cpu", cacheable=False)
batching.primitive_batchers[_host_solve_p] = _host_solve_batch


def direct_solve(model: Model, theta: Params, rhs: jax.Array, backend: str = "auto",
                 residual: bool = False):
    """Solve ``K x = rhs`` with the assembled scaled linear stiffness K (free dofs), by a
    sparse direct factorisation on the host (not differentiable by itself; the equilibrium
    wraps it in ``custom_root``/``custom_linear_solve``). ``rhs (n,)`` in units of the load;
    returns ``x (n,)`` in scaled displacement units, with ``residual=True`` also
    ``max |K x - rhs|`` (computed on the host, bond by bond). ``backend``: one
    of :data:`BACKENDS`."""
    _cholmod(backend)  # a bad backend name fails here, at trace time
    if model.structure is None and model.friction is not None:
        raise ValueError("direct_solve: a frictional model needs its structure (build it "
                         "with build_model)")
    op = Stiffness(model, jax.lax.stop_gradient(theta))
    kb, kf = op.bond_constants(), op.floor_constant()
    kf = jnp.zeros((), kb.dtype) if kf is None else kf
    kbf = jnp.concatenate([kb, jnp.reshape(kf, (1,)).astype(kb.dtype)])
    rhs = jax.lax.stop_gradient(rhs)
    params = dict(structure=model.structure, N=model.n_particles, nbatch=0, backend=backend,
                  with_residual=bool(residual))
    struct = () if model.structure is not None else (
        model.ref_vec, model.ref_len, model.bond_i, model.bond_j, model.free_dof,
        model.floor_free) + (() if model.stress_ratio is None else (model.stress_ratio,))
    x, res = _host_solve_p.bind(*struct, kbf, rhs, **params)
    return (x, res) if residual else x
