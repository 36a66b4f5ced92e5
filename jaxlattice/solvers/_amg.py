r"""Algebraic multigrid (smoothed aggregation) preconditioner for irregular networks.

The counterpart of the geometric multigrid (:mod:`jaxlattice.solvers._multigrid`,
:mod:`jaxlattice.solvers._multigrid_tri`) for networks without a lattice grid -- randomly
perturbed lattices (``kind = "random"``), imported networks and packings (``kind =
"network"``), in 2D and 3D -- and usable on the regular lattices too: an approximate inverse
of the scaled linear (reference) stiffness ``K`` on the free dofs, applied as one symmetric
V-cycle, for preconditioned conjugate gradients and as L-BFGS's initial inverse Hessian.

Set-up on the host, once per network structure (cached with it). The aggregates and the
tentative prolongators come from pyamg (Vanek, Mandel & Brezina, Computing 56, 179 (1996)),
computed from the structure alone -- bond directions and ends, free dofs, the compliant
floor's dofs -- with every spring constant 1:

* the stiffness on all ``N * D`` dofs, in ``D x D`` node blocks, held dofs removed (their
  rows and columns are zero); the near-nullspace are the rigid-body modes (2D: two
  translations and the rotation; 3D: three and three) restricted to the free dofs, the
  positions integrated from the bond vectors;
* per level: pyamg's symmetric strength of connection (threshold ``strength``), its standard
  aggregation (a node and its strongly connected neighbours), and its ``fit_candidates``,
  the tentative prolongator ``T`` (per aggregate the orthonormalised modes: ``m = 3`` coarse
  dofs per aggregate in 2D, 6 in 3D; a mode an aggregate cannot carry -- e.g. the vertical
  translation of floor nodes whose vertical dof is held -- is a dead coarse dof);
* the block sparsity patterns of every product below, and for each level the weight
  ``omega = 4 / (3 rho)`` of the prolongator smoothing, ``rho`` the spectral radius of
  ``D_1^{-1} A`` at unit constants (Lanczos, pyamg); coarsening stops when a level has at
  most ``coarse_dofs`` dofs or aggregation no longer reduces it.

Inside JAX, from the traced spring constants (so the preconditioner follows ``theta`` under
``jit``, ``vmap`` and in fits, with no host call): the fine matrix ``A_0 = K`` in node
blocks (the operator's view :meth:`jaxlattice.energy.Stiffness.node_blocks`), and per level
the smoothed prolongator ``P_l = T_l - omega_l D_1^{-1} A_l T_l`` (this module's choice) and
the Galerkin product ``A_{l+1} = P_l^T A_l P_l`` (the view
:meth:`jaxlattice.energy.BlockStiffness.galerkin`) -- block products on the precomputed
patterns (gathers, small matrix products and sorted segment sums). Each ``A_{l+1}`` is
symmetric positive definite on its live dofs whenever ``K`` is. The coarsest level is
solved exactly (dense Cholesky of ``A_L + (I - M)``, ``M`` the live-dof mask).

Smoother: the geometric modules' Chebyshev polynomial in ``D_1^{-1} A`` on ``[lower, 1]``,
``D_1`` the l1 diagonal (row sums of ``|A|``, computed from the traced values): by Gershgorin
``lambda_max(D_1^{-1} A) <= 1`` for any constants, so no eigenvalue estimate is needed at run
time; the same smoother before and after the coarse correction makes the V-cycle symmetric
positive definite, as CG and L-BFGS require.

Convergence. On networks with the rigidity of an elastic solid (the triangular lattice, a
lattice perturbed by ``amplitude`` up to ~0.1 d, packings) CG takes 15 - 30 iterations
at any size. The paper's random network (amplitude d/4, ``c_max = 1.2 d``, mean
coordination 4.8, near the isostatic 4) has quasi-localised soft modes (clusters of 5 - 40
particles hinged to the rest, energy ~1e-3 of a bond's) whose number grows with the area:
rigid-body modes per aggregate do not represent them, and the iterations grow like ~1.6x per
4x particles (see ``experiments/results/bench_2d_scale.md``).

Example:
  >>> import jaxlattice as jl
  >>> from jaxlattice.solvers import CG, AMG
  >>> scene = jl.load_scene({"lattice": {"kind": "random", "width": 21, "layers": 8}})
  >>> jl.solve(scene, solver=CG(tol=1e-9, precondition=AMG())).status
  'converged'
"""

from __future__ import annotations

import dataclasses
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from ..energy import BlockStiffness, Stiffness
from ..network import Params
from . import _multigrid as _mg
from ._ordering import structure_positions

__all__ = ["Plan", "plan", "hierarchy", "preconditioner", "vcycle", "clear_cache",
           "check_supported"]

# the defaults of jaxlattice.solvers.AMG (the class takes them from here: one place)
#: lower end of the smoother's Chebyshev interval [lower, 1] for D_1^-1 A
_LOWER = 1.0 / 30.0
#: degrees of the Chebyshev smoother (finest level, coarser levels)
_DEGREE = (2, 2)
#: coarsening stops at this many dofs (the coarsest level is solved by dense Cholesky)
_COARSE_DOFS = 600
#: most dofs the dense coarsest solve accepts
_MAX_COARSEST = 4000
#: a level that keeps more than this fraction of its dofs ends the coarsening
_STAGNATION = 0.8
#: plans kept per structure (one per set of options)
_PLANS_KEPT = 4


# -- the host set-up ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Product:
    """The plan of a block product ``C = X Y`` on fixed patterns: ``C[out[t]] += X[xi[t]]
    @ Y[yi[t]]`` over the triples ``t`` (sorted by ``out``), ``C`` with ``n_out`` blocks at
    rows ``rows``, columns ``cols`` (row-major). ``x_transposed``: ``X[xi]^T`` instead.
    The products of the operator's values are its views
    (:class:`~jaxlattice.energy.BlockStiffness`)."""

    xi: np.ndarray
    yi: np.ndarray
    out: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    x_transposed: bool = False

    @property
    def n_out(self) -> int:
        return len(self.rows)


@dataclasses.dataclass(frozen=True, eq=False)
class LevelPlan:
    """What level ``l`` needs (numpy): its matrix's block pattern (``rows``, ``cols``, sorted
    by row, every diagonal block present), ``nb`` blocks of size ``b``, the live-dof mask
    ``(nb, b)``, and -- unless it is the coarsest -- the tentative prolongator ``t (nb, b,
    m)`` (node r belongs to aggregate ``agg[r]``, -1: none), its smoothing weight ``omega``
    and the products ``at = A T``, ``y = A P``, ``c = P^T Y`` (the next level's matrix)."""

    rows: np.ndarray
    cols: np.ndarray
    nb: int
    b: int
    mask: np.ndarray
    t: np.ndarray | None = None
    agg: np.ndarray | None = None
    t_pos: np.ndarray | None = None
    omega: float = 0.0
    at: Product | None = None
    y: Product | None = None
    c: Product | None = None
    by_col: np.ndarray | None = None  # P's blocks ordered by column (for the restriction)
    n_coarse: int = 0


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """The host set-up of one structure (see module docstring): the fine matrix's assembly
    (bond ``b`` adds ``+-k_b n_b n_b^T`` to blocks ``fine_pos[:, b]`` = (ii, jj, ij, ji)),
    the full dof index of every free dof, the compliant floor's full dofs, and the levels
    (finest first; the last is solved exactly)."""

    n_nodes: int
    dim: int
    free_dof: np.ndarray
    floor_dof: np.ndarray
    unit: np.ndarray
    fine_pos: np.ndarray
    levels: tuple

    def describe(self) -> str:
        """One line per level: dofs, live dofs, blocks, nonzeros."""
        out = []
        for i, lv in enumerate(self.levels):
            out.append(f"level {i}: {lv.nb * lv.b} dofs ({int(lv.mask.sum())} live), "
                       f"{len(lv.rows)} blocks of {lv.b}x{lv.b}")
        return "\n".join(out)

    @property
    def n_dofs(self) -> tuple:
        return tuple(int(lv.mask.sum()) for lv in self.levels)

    @property
    def operator_complexity(self) -> float:
        nnz = [len(lv.rows) * lv.b * lv.b for lv in self.levels]
        return float(sum(nnz) / nnz[0])


def _rigid_modes(pos: np.ndarray) -> np.ndarray:
    """Rigid-body modes ``(N * D, 3 or 6)`` of nodes at ``pos`` (centred)."""
    N, D = pos.shape
    c = pos - pos.mean(axis=0)
    if D == 2:
        B = np.zeros((N, 2, 3))
        B[:, 0, 0] = B[:, 1, 1] = 1.0
        B[:, 0, 2], B[:, 1, 2] = -c[:, 1], c[:, 0]
    else:
        B = np.zeros((N, 3, 6))
        B[:, 0, 0] = B[:, 1, 1] = B[:, 2, 2] = 1.0
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        B[:, 1, 3], B[:, 2, 3] = -z, y          # about x
        B[:, 0, 4], B[:, 2, 4] = z, -x          # about y
        B[:, 0, 5], B[:, 1, 5] = -y, x          # about z
    return B.reshape(N * D, -1)


def _product(x_rows, x_cols, y_ptr, y_cols, n_cols) -> Product:
    """Triples of ``C = X Y``: for each block ``k`` of X at ``(r, c)`` and each block ``q``
    of Y's row ``c``: ``C[r, y_cols[q]] += X[k] Y[q]`` (Y given by row pointers)."""
    counts = y_ptr[x_cols + 1] - y_ptr[x_cols]
    k = np.repeat(np.arange(len(x_rows)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    q = y_ptr[x_cols[k]] + np.arange(len(k)) - start
    return _finish_product(k, q, x_rows[k], y_cols[q], n_cols)


def _transposed_product(x_ptr, x_cols, y_ptr, y_cols, n_rows, n_cols) -> Product:
    """Triples of ``C = X^T Y`` for X and Y with the same block rows: for each row ``r``,
    each block ``p`` of X's row and ``q`` of Y's row: ``C[x_cols[p], y_cols[q]] += X[p]^T
    Y[q]``."""
    nx, ny = np.diff(x_ptr), np.diff(y_ptr)
    counts = nx * ny
    r = np.repeat(np.arange(n_rows), counts)
    local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    p = x_ptr[r] + local // ny[r]
    q = y_ptr[r] + local % ny[r]
    out = _finish_product(p, q, x_cols[p], y_cols[q], n_cols)
    return dataclasses.replace(out, x_transposed=True)


def _finish_product(xi, yi, r, c, n_cols) -> Product:
    key = r.astype(np.int64) * n_cols + c
    uniq, inv = np.unique(key, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    i32 = lambda a: np.ascontiguousarray(a, np.int32)
    return Product(xi=i32(xi[order]), yi=i32(yi[order]), out=i32(inv[order]),
                   rows=i32(uniq // n_cols), cols=i32(uniq % n_cols))


def _row_ptr(rows: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))]).astype(np.int64)


def _bsr(rows, cols, vals, nb, b_row, b_col):
    """scipy BSR matrix of ``nb`` block rows from a row-major block pattern."""
    import scipy.sparse as sp

    n_cols = int(cols.max(initial=-1)) + 1
    return sp.bsr_matrix((vals, cols.astype(np.int64), _row_ptr(rows, nb)),
                         shape=(nb * b_row, max(n_cols, nb) * b_col))


def _level_values_ref(prod: Product, X, Y):
    """numpy version of :meth:`Product.__call__` (the host reference run)."""
    a = X[prod.xi]
    if prod.x_transposed:
        a = np.swapaxes(a, -1, -2)
    out = np.zeros((prod.n_out,) + (a.shape[1], Y.shape[2]))
    np.add.at(out, prod.out, a @ Y[prod.yi])
    return out


def _segment_rows(vals, rows, nb):
    out = np.zeros((nb,) + vals.shape[1:-1])
    np.add.at(out, rows, np.abs(vals).sum(-1))
    return out


def _build_plan(structure, strength: float, coarse_dofs: int, max_coarsest: int) -> Plan:
    """The host set-up (module docstring) of a :class:`~jaxlattice.network.Structure`: the
    fine level's pattern, then aggregation level by level until ``coarse_dofs``."""
    fine = _fine_level(structure)
    rows, cols, vals, mask, modes = (fine[k] for k in ("rows", "cols", "vals", "mask",
                                                        "modes"))
    levels, nb, b = [], fine["N"], fine["D"]
    while True:
        lev = dict(rows=rows.astype(np.int32), cols=cols.astype(np.int32), nb=nb, b=b,
                   mask=mask.copy())
        coarse = None if int(mask.sum()) <= coarse_dofs else _coarsen(
            rows, cols, vals, nb, b, mask, modes, strength)
        if coarse is None:  # small enough, or aggregation stagnates
            levels.append(LevelPlan(**lev))
            break
        extra, (rows, cols, vals, nb, b, mask, modes) = coarse
        levels.append(LevelPlan(**lev, **extra))
    size = levels[-1].nb * levels[-1].b
    if size > max_coarsest:
        raise ValueError(f"precondition AMG(): the network coarsens only to {size} dofs "
                         f"(aggregation stops reducing it), more than max_coarsest = "
                         f"{max_coarsest} for the dense coarsest solve; raise "
                         f"AMG(max_coarsest=...) or use the direct solve (method = 'linear')")
    return Plan(n_nodes=fine["N"], dim=fine["D"], free_dof=fine["free_dof"].astype(np.int32),
                floor_dof=fine["floor_dof"].astype(np.int32), unit=fine["unit"],
                fine_pos=fine["fine_pos"], levels=tuple(levels))


def _fine_level(s) -> dict:
    """Level 0 of a structure: node blocks (every diagonal, both orders of every bond),
    row-major, their values at unit constants (and a compliant floor's 1), the live-dof
    mask, the rigid-body modes and the positions of each bond's four blocks."""
    N = s.n_particles
    vec = np.asarray(s.ref_vec, np.float64)
    D = vec.shape[1]
    unit = vec / np.asarray(s.ref_len, np.float64)[:, None]
    bi, bj = np.asarray(s.bond_i, np.int64), np.asarray(s.bond_j, np.int64)
    free_dof = np.asarray(s.free_dof, np.int64)
    mask0 = np.zeros(N * D)
    mask0[free_dof] = 1.0
    floor_dof = free_dof[np.asarray(s.floor_free, np.int64)] if len(s.floor_free) else \
        np.zeros(0, np.int64)
    diag = np.arange(N, dtype=np.int64)
    keys = np.concatenate([diag * N + diag, bi * N + bj, bj * N + bi])
    uniq, inv = np.unique(keys, return_inverse=True)
    B = len(bi)
    fine_pos = np.stack([inv[bi], inv[bj], inv[N:N + B], inv[N + B:]]).astype(np.int32)
    rows, cols = uniq // N, uniq % N
    nn = unit[:, :, None] * unit[:, None, :]
    vals = np.zeros((len(uniq), D, D))
    for p, sign in zip(fine_pos, (1.0, 1.0, -1.0, -1.0), strict=True):
        np.add.at(vals, p, sign * nn)
    m = mask0.reshape(N, D)
    vals *= m[rows][:, :, None] * m[cols][:, None, :]
    if len(floor_dof):
        node, comp = np.divmod(floor_dof, D)
        vals[inv[node], comp, comp] += 1.0
    return dict(N=N, D=D, unit=unit, free_dof=free_dof, floor_dof=floor_dof,
                fine_pos=fine_pos, rows=rows, cols=cols, vals=vals, mask=m,
                modes=_rigid_modes(structure_positions(s)) * mask0[:, None])


def _coarsen(rows, cols, vals, nb: int, b: int, mask, modes, strength: float):
    """One level of smoothed aggregation at unit constants: pyamg's aggregates and
    tentative prolongator, the smoothing weight, the patterns of ``A T``, ``A P`` and the
    Galerkin product. Returns ``(the level's plan fields, (rows, cols, vals, nb, b, mask,
    modes) of the next level)``, or None when aggregation stagnates."""
    import scipy.sparse as sp
    from pyamg.aggregation import fit_candidates, standard_aggregation
    from pyamg.strength import symmetric_strength_of_connection
    from pyamg.util.linalg import approximate_spectral_radius

    n_live = int(mask.sum())
    A = _bsr(rows, cols, vals, nb, b, b)
    dead = (mask.reshape(-1) == 0).astype(float)
    A_agg = (A + sp.diags(dead)).tobsr(blocksize=(b, b))
    C = symmetric_strength_of_connection(A_agg, strength)
    AggOp = standard_aggregation(C)[0].tocsr()
    T, R = fit_candidates(AggOp, modes)
    T = T.tobsr(blocksize=(b, modes.shape[1]))
    mc = modes.shape[1]
    n_agg = AggOp.shape[1]
    agg = np.full(nb, -1, np.int64)
    has = np.diff(AggOp.indptr) > 0
    agg[has] = AggOp.indices
    tv = np.zeros((nb, b, mc))
    trow = np.repeat(np.arange(nb), np.diff(T.indptr))
    tv[trow] = T.data
    live_c = np.zeros(n_agg * mc)
    np.add.at(live_c, (agg[has][:, None] * mc + np.arange(mc)).ravel(),
              (tv[has] ** 2).sum(axis=1).ravel())
    mask_c = (live_c > 1e-20).astype(float).reshape(n_agg, mc)
    if mask_c.sum() > _STAGNATION * n_live:
        return None
    # A T: block (r, c) of A times T's block of node c -> (r, agg[c])
    ok = agg[cols] >= 0
    k = np.flatnonzero(ok)
    at = _finish_product(k, cols[k], rows[k], agg[cols[k]], n_agg)
    # the tentative block of node r inside P's pattern (A's diagonal block exists)
    t_pos = np.full(nb, -1, np.int64)
    key_at = at.rows.astype(np.int64) * n_agg + at.cols
    hk = np.flatnonzero(has)
    t_pos[hk] = np.searchsorted(key_at, hk * n_agg + agg[hk])
    assert np.all(key_at[t_pos[hk]] == hk * n_agg + agg[hk])
    # the smoothing weight from the spectral radius of D_1^-1 A (unit constants)
    d1 = _segment_rows(vals, rows, nb).reshape(-1)
    dinv = np.where(d1 > 0, 1.0 / np.where(d1 > 0, d1, 1.0), 0.0)
    rho = float(approximate_spectral_radius(sp.diags(dinv) @ A.tocsr(), maxiter=30,
                                            symmetric=False)) if n_live else 1.0
    omega = 4.0 / (3.0 * max(rho, 1e-3))
    at_v = _level_values_ref(at, vals, tv)
    pv = -omega * dinv.reshape(nb, b)[at.rows][:, :, None] * at_v
    pv[t_pos[hk]] += tv[hk]
    p_ptr = _row_ptr(at.rows, nb)
    y = _product(rows.astype(np.int64), cols.astype(np.int64), p_ptr,
                 at.cols.astype(np.int64), n_agg)
    yv = _level_values_ref(y, vals, pv)
    c = _transposed_product(p_ptr, at.cols.astype(np.int64), _row_ptr(y.rows, nb),
                            y.cols.astype(np.int64), nb, n_agg)
    cv = _level_values_ref(c, pv, yv)
    by_col = np.argsort(at.cols, kind="stable").astype(np.int32)
    extra = dict(t=tv, agg=agg.astype(np.int32), t_pos=t_pos.astype(np.int32), omega=omega,
                 at=at, y=y, c=c, by_col=by_col, n_coarse=n_agg)
    # the next level: the Galerkin product at unit constants, its modes R
    rows, cols = c.rows.astype(np.int64), c.cols.astype(np.int64)
    vals = 0.5 * (cv + np.swapaxes(cv, 1, 2)[_transpose_index(rows, cols, n_agg)])
    return extra, (rows, cols, vals, n_agg, mc, mask_c, R * mask_c.reshape(-1)[:, None])


def _transpose_index(rows, cols, n) -> np.ndarray:
    """Position of block (c, r) for every block (r, c) of a structurally symmetric
    row-major pattern."""
    key = rows * n + cols
    return np.searchsorted(key, cols * n + rows)


_PLANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def plan(structure, strength: float = 0.0, coarse_dofs: int = _COARSE_DOFS,
         max_coarsest: int = _MAX_COARSEST) -> Plan:
    """The host set-up of ``structure`` for these options, built once and kept with the
    structure (a weak reference: it goes with the structure; :func:`clear_cache` drops
    every plan)."""
    per = _PLANS.setdefault(structure, {})
    key = (float(strength), int(coarse_dofs), int(max_coarsest))
    if key not in per:
        while len(per) >= _PLANS_KEPT:
            per.pop(next(iter(per)))
        per[key] = _build_plan(structure, *key)
    return per[key]


def clear_cache() -> None:
    """Forget every structure's AMG set-up (benchmarks time cold set-ups this way)."""
    _PLANS.clear()


def check_supported(model) -> None:
    """Raise a ValueError unless the model carries its structure (the host set-up's key)."""
    if model.structure is None:
        raise ValueError("precondition AMG() needs a model built by jaxlattice.build_model "
                         "(its structure is the key of the host set-up); a model whose "
                         "structural arrays were replaced has none: use precondition = "
                         "'jacobi' or method = 'linear'")


# -- the hierarchy in JAX ----------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Level:
    """One level of the traced hierarchy: live-dof mask and inverse l1 diagonal (one
    ``(nb, b)`` array each, as 1-tuples: the geometric modules' V-cycle handles tuples of
    components), the matrix's block values and (but on the coarsest) the prolongator's, by
    row and by column. ``grid = (nb, b)``; ``index``: the level's place in the plan."""

    mask: tuple
    dinv: tuple
    vals: jax.Array
    p: jax.Array | None
    p_by_col: jax.Array | None
    grid: tuple = dataclasses.field(metadata=dict(static=True), default=())
    index: int = dataclasses.field(metadata=dict(static=True), default=0)


def _inverse(d1, mask):
    return jnp.where(d1 > 0, 1.0 / jnp.where(d1 > 0, d1, 1.0), 0.0) * mask


def fine_operator(p: Plan, model, theta: Params) -> BlockStiffness:
    """The scaled linear stiffness of ``model`` in node blocks on the plan's fine pattern
    (held dofs' rows and columns zero): the operator's view
    :meth:`~jaxlattice.energy.Stiffness.node_blocks`."""
    lv = p.levels[0]
    return Stiffness(model, theta).node_blocks(lv.rows, lv.cols, p.fine_pos, lv.mask,
                                               p.floor_dof)


def fine_values(p: Plan, model, theta: Params) -> jax.Array:
    """:func:`fine_operator`'s block values ``(blocks, D, D)``."""
    return fine_operator(p, model, theta).vals


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Hierarchy:
    """Levels (finest first), the Cholesky factor of the coarsest level's matrix, the
    smoother's degrees and interval, and the plan (static)."""

    levels: tuple
    chol: jax.Array
    degree: tuple = dataclasses.field(metadata=dict(static=True), default=_DEGREE)
    lower: float = dataclasses.field(metadata=dict(static=True), default=_LOWER)
    plan: Plan | None = dataclasses.field(metadata=dict(static=True), default=None)


def _smoothed_prolongator(lv: LevelPlan, A: BlockStiffness, dinv, dt) -> jax.Array:
    """``P = T - omega D_1^-1 A T`` in blocks on the pattern of ``A T`` (the solver's
    choice of prolongator, from the operator's values)."""
    t = jnp.asarray(lv.t, dt)
    P = -lv.omega * dinv[lv.at.rows][:, :, None] * A.product(t, lv.at)
    has = np.flatnonzero(lv.t_pos >= 0)
    return P.at[lv.t_pos[has]].add(t[has])


def hierarchy(model, theta: Params, degree: tuple = _DEGREE, lower: float = _LOWER,
              coarse_dofs: int = _COARSE_DOFS, max_coarsest: int = _MAX_COARSEST,
              strength: float = 0.0) -> Hierarchy:
    """The AMG hierarchy of the scaled linear stiffness of ``model`` with spring constants
    ``theta`` (traceable: built inside the jitted solve from the host plan of the model's
    structure). Options as for :class:`jaxlattice.solvers.AMG`. Every level's operator is
    a view of the stiffness operator: the fine one
    :meth:`~jaxlattice.energy.Stiffness.node_blocks`, each coarser one the Galerkin
    product :meth:`~jaxlattice.energy.BlockStiffness.galerkin` of the one above with its
    smoothed prolongator; the plan (patterns, aggregates, tentative prolongators, weights)
    is this module's."""
    check_supported(model)
    p = plan(model.structure, strength, coarse_dofs, max_coarsest)
    dt = model.fext_base.dtype
    A = fine_operator(p, model, theta)
    levels = []
    for i, lv in enumerate(p.levels):
        mask = jnp.asarray(lv.mask, dt)
        dinv = _inverse(A.l1_rows(lv.rows, lv.nb), mask)
        if lv.at is None:
            levels.append(Level(mask=(mask,), dinv=(dinv,), vals=A.vals, p=None,
                                p_by_col=None, grid=(lv.nb, lv.b), index=i))
            break
        P = _smoothed_prolongator(lv, A, dinv, dt)
        levels.append(Level(mask=(mask,), dinv=(dinv,), vals=A.vals, p=P,
                            p_by_col=P[lv.by_col], grid=(lv.nb, lv.b), index=i))
        # symmetric to rounding; made exactly symmetric
        tr = _transpose_index(lv.c.rows.astype(np.int64), lv.c.cols.astype(np.int64),
                              lv.n_coarse)
        A = A.galerkin(P, lv.y, lv.c, tr)
    last = p.levels[-1]
    m = levels[-1].mask[0].reshape(-1)
    Kc = A.matrix(last.rows, last.cols, last.nb) * m[:, None] * m[None, :] + jnp.diag(1.0 - m)
    degree = (degree, degree) if isinstance(degree, int) else tuple(degree)
    return Hierarchy(levels=tuple(levels), chol=jnp.linalg.cholesky(Kc),
                     degree=(int(degree[0]), int(degree[1])), lower=float(lower), plan=p)


def _ops(p: Plan):
    """The level operator and transfers of the plan, in the geometric modules' V-cycle
    signatures (vectors as 1-tuples of ``(nb, b)`` arrays)."""

    def apply(level: Level, U: tuple) -> tuple:
        lv = p.levels[level.index]
        (u,) = U
        y = jax.ops.segment_sum(jnp.einsum("kij,kj->ki", level.vals, u[lv.cols]), lv.rows,
                                lv.nb, indices_are_sorted=True)
        return (y * level.mask[0],)

    def prolong(coarse: tuple, fine: Level) -> tuple:
        lv = p.levels[fine.index]
        (e,) = coarse
        x = jax.ops.segment_sum(jnp.einsum("kij,kj->ki", fine.p, e[lv.at.cols]), lv.at.rows,
                                lv.nb, indices_are_sorted=True)
        return (x * fine.mask[0],)

    def restrict(fine_vec: tuple, fine: Level, coarse: Level) -> tuple:
        lv = p.levels[fine.index]
        (r,) = fine_vec
        r = r * fine.mask[0]
        rows = lv.at.rows[lv.by_col]
        cols = lv.at.cols[lv.by_col]
        y = jax.ops.segment_sum(jnp.einsum("kji,kj->ki", fine.p_by_col, r[rows]), cols,
                                lv.n_coarse, indices_are_sorted=True)
        return (y * coarse.mask[0],)

    return apply, restrict, prolong


def vcycle(h: Hierarchy, b: jax.Array) -> jax.Array:
    """One V-cycle for ``A_0 x = b`` from ``x = 0`` (``b``: ``(nodes, D)``, held dofs 0)."""
    return _mg.vcycle(h, (b,), 0, _ops(h.plan))[0]


def preconditioner(model, theta: Params, degree: tuple = _DEGREE, lower: float = _LOWER,
                   coarse_dofs: int = _COARSE_DOFS, max_coarsest: int = _MAX_COARSEST,
                   strength: float = 0.0):
    """``r -> M r`` on the free dofs ``(n,)``: one V-cycle of :func:`hierarchy` (built once,
    here; ``theta`` is not differentiated through). Options as for :func:`hierarchy`."""
    theta = jax.lax.stop_gradient(theta)
    h = hierarchy(model, theta, degree, lower, coarse_dofs, max_coarsest, strength)
    p = h.plan
    free = jnp.asarray(p.free_dof)
    N, D = p.n_nodes, p.dim

    def apply(r):
        full = jnp.zeros(N * D, r.dtype).at[free].set(r).reshape(N, D)
        return vcycle(h, full).reshape(-1)[free]

    return apply
