r"""Geometric multigrid preconditioner for the simple cubic lattice.

An approximate inverse of the scaled linear (reference) stiffness ``K`` on the free dofs,
applied as one symmetric V-cycle, for preconditioned conjugate gradients and L-BFGS on large
3D scenes, where a sparse direct factorisation costs seconds (3D fill-in) and unpreconditioned
iterations take hundreds of steps.

Levels. Level 0 is the scene's lattice, on its ``(layers, ny, nx)`` site grid. Level l + 1
keeps every other site along every axis (``n -> n // 2 + 1`` sites, so the coarse grid covers
the fine one; with an even ``n`` it reaches one fine spacing beyond), and is again a simple
cubic lattice with the same stencil, spacing ``2^{l+1} d``, spring constants ``2^{l+1} k``
(in 3D the stiffness of a lattice with the same moduli grows linearly with its spacing, which
is also the scaling of the Galerkin product ``P^T K P``), layer factors averaged over the two
fine rows of each coarse row, and a compliant floor's springs ``4^{l+1} k_f`` (the floor area
each coarse site stands for). A coarse degree of freedom is held where the fine one at the
same site is held (the floor, frictionless walls). Coarsening stops when a level has at most
``coarse_dofs`` degrees of freedom or an axis has fewer than 3 sites; the coarsest level is
solved exactly (dense Cholesky of ``M K M + (I - M)``, ``M`` the free-dof mask).

Transfer: trilinear interpolation ``P`` (coarse -> fine) and restriction ``P^T``.
Smoother: Chebyshev polynomial in ``D_1^{-1} K`` on ``[1/30, 1]`` (degree 1 on the finest
level, 2 on the coarser ones: the default of :class:`jaxlattice.solvers.Multigrid`), with
``D_1`` the l1 diagonal, the row sums of ``|K|`` (l1-Jacobi: Baker, Falgout, Kolev & Yang,
SIAM J. Sci. Comput. 33, 2864 (2011)). By Gershgorin ``lambda_max(D_1^{-1} K) <= 1``, so no
eigenvalue estimate is needed and the smoother can never amplify an error component (a
power-iteration estimate of ``lambda_max(D^{-1} K)`` converges slowly here -- 8 steps gave
1.76 where the largest eigenvalue, of surface modes, is 2.10 -- and an underestimate makes
the V-cycle indefinite).
Degree 1 is damped l1-Jacobi with weight ``2 / (1 + 1/30) < 2``: convergent, since
``lambda_max(D_1^{-1} K) <= 1``. The same smoother before and after
the coarse correction makes the V-cycle a symmetric positive-definite operator, as CG and
L-BFGS require.

Spring constants per bond (``theta.k_bond``) enter level 0 exactly; coarser levels use
their per-row means. Every level's operator -- its constants, the smoother's l1 diagonal,
the coarsest level's matrix -- is a view of the stiffness operator
(:meth:`jaxlattice.energy.Stiffness.rediscretised`, one
:class:`~jaxlattice.energy.LatticeLevel` per grid); this module chooses the grids, the
coarse dofs' boundary conditions, the transfers and the smoother, and applies each level.

Example:
  >>> import jaxlattice as jl
  >>> scene = jl.load_scene({"lattice": {"kind": "cubic", "width": 9, "layers": 6},
  ...                        "solver": {"method": "cg", "precondition": "multigrid"}})
  >>> jl.solve(scene).status
  'converged'
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..energy import LatticeLevel, Stiffness, displacement_field
from ..network import Params, cubic_blocks, free_part, pad_config
from ..scene import multigrid_floor_ok

__all__ = ["Hierarchy", "Level", "hierarchy", "vcycle", "preconditioner", "supports",
           "coarsest_grid", "check_supported"]

# The defaults of the options below are those of :class:`jaxlattice.solvers.Multigrid`, whose
# fields are what the solvers pass (so they are part of every compile-cache key):
#: lower end of the smoother's Chebyshev interval [lower, 1] for D_1^-1 K (PyAMG's default)
_LOWER = 1.0 / 30.0
#: most degrees of freedom of the coarsest level (solved by a dense Cholesky factorisation)
_MAX_COARSEST = 4000
#: default of ``coarse_dofs``: coarsening stops at a level of at most this many dofs. Small:
#: the coarsest dense solve is then cheap, and the levels above it are cheaper than a
#: dense factorisation of more dofs (measured against 600, 15 interleaved solves in one
#: process, XLA's default options, load 1.1 - 1.7: a 401 x 150 triangular CG solve 164 ->
#: 112 ms median, 3D 41 x 41 x 20 149 -> 111 ms; compiling takes 1.7 - 3 s longer)
COARSE_DOFS = 100
#: degrees of the Chebyshev smoother (finest level, coarser levels)
_DEGREE = (1, 2)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Level:
    """One grid of the hierarchy: free-dof masks and inverse l1 diagonal (per component,
    each ``grid``-shaped), the spring constants and the compliant floor's spring (None
    without one). ``stencil``: the operator is applied as a stencil (shifted slices; the
    finest level), ``kb`` holding the constant of every stencil block (broadcastable to the
    block); otherwise by gathers over the bond list (the coarse levels: a fraction of the
    compile time, as fast on grids this small), ``kb`` holding ``(constants (B,),)`` in
    block order. (The triangular module's levels use this class with their own ``kb``,
    see :mod:`jaxlattice.solvers._multigrid_tri`.)"""

    mask: tuple
    dinv: tuple
    kb: tuple
    kf: jax.Array | None
    grid: tuple = dataclasses.field(metadata=dict(static=True), default=())
    stencil: bool = dataclasses.field(metadata=dict(static=True), default=True)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Hierarchy:
    """Levels (finest first) and the Cholesky factor of the coarsest level's matrix."""

    levels: tuple
    chol: jax.Array
    degree: tuple = dataclasses.field(metadata=dict(static=True), default=_DEGREE)
    lower: float = dataclasses.field(metadata=dict(static=True), default=_LOWER)


def _bond_list(grid: tuple) -> tuple:
    """Flat site indices of both ends and unit vectors (x, y, z) of every bond of the
    ``(layers, ny, nx)`` grid, in block order (:meth:`LatticeLevel.bonds`)."""
    return LatticeLevel.bonds("cubic", grid)


def _apply_bonds(level: Level, U: tuple) -> tuple:
    """:func:`_apply` by gathers over the bond list."""
    grid = level.grid
    ia, ib, *n = _bond_list(grid)
    (kb,) = level.kb
    dt = U[0].dtype
    u = [(x * mk).reshape(-1) for x, mk in zip(U, level.mask, strict=True)]
    live = [c for c in range(3) if np.any(n[c] != 0)]
    nc = {c: jnp.asarray(n[c], dt) for c in live}
    ke = kb * sum(nc[c] * (u[c][ia] - u[c][ib]) for c in live)
    out = []
    size = int(np.prod(grid))
    floor = grid[1] * grid[2]
    for c in range(3):
        a = jnp.zeros(size, dt)
        if c in nc:
            F = ke * nc[c]
            a = a.at[ia].add(F).at[ib].add(-F)
        if level.kf is not None:
            a = a.at[:floor].add(level.kf * u[c][:floor])
        out.append(a.reshape(grid) * level.mask[c])
    return tuple(out)


def _apply(level: Level, U: tuple) -> tuple:
    """``M K M U`` on one level (``U``: one grid array per component)."""
    if not level.stencil:
        return _apply_bonds(level, U)
    grid = level.grid
    blocks = cubic_blocks(grid[2], grid[1], grid[0])
    U = [u * mk for u, mk in zip(U, level.mask, strict=True)]
    acc = [jnp.zeros(grid, U[0].dtype) for _ in U]
    zero = jnp.zeros((), U[0].dtype)
    for (_, ea, eb), n, kb in zip(blocks, LatticeLevel.normals("cubic", grid), level.kb,
                                  strict=True):
        sa, sb = tuple(slice(*t) for t in ea), tuple(slice(*t) for t in eb)
        e = sum(nc * (U[c][sa] - U[c][sb]) for c, nc in enumerate(n) if nc != 0.0)
        ke = kb * e
        pa, pb = pad_config(ea, grid), pad_config(eb, grid)
        for c, nc in enumerate(n):
            if nc != 0.0:
                F = ke * nc
                acc[c] = acc[c] + jax.lax.pad(F, zero, pa) - jax.lax.pad(F, zero, pb)
    if level.kf is not None:  # compliant floor: springs on every component of layer 0
        acc = [a.at[0].add(level.kf * u[0]) for a, u in zip(acc, U, strict=True)]
    return tuple(a * mk for a, mk in zip(acc, level.mask, strict=True))


def _inverse_l1(rows: tuple, mask: tuple) -> tuple:
    """The smoother's inverse l1 diagonal from the operator's absolute row sums
    (:meth:`~jaxlattice.energy.LatticeLevel.l1_rows`), 0 on held dofs."""
    return tuple(jnp.where(mk > 0, 1.0 / jnp.where(a > 0, a, 1.0), 0.0) * mk
                 for a, mk in zip(rows, mask, strict=True))


def _coarse_size(n: int) -> int:
    return n // 2 + 1


def _prolong_axis(c: jax.Array, axis: int, nf: int) -> jax.Array:
    """Linear interpolation along ``axis`` from coarse sites (fine index 2i) to ``nf``."""
    nc = c.shape[axis]
    even = jax.lax.slice_in_dim(c, 0, (nf + 1) // 2, axis=axis)
    mid = 0.5 * (jax.lax.slice_in_dim(c, 0, nc - 1, axis=axis)
                 + jax.lax.slice_in_dim(c, 1, nc, axis=axis))
    odd = jax.lax.slice_in_dim(mid, 0, nf // 2, axis=axis)
    if odd.shape[axis] < even.shape[axis]:
        widths = [(0, 0)] * c.ndim
        widths[axis] = (0, 1)
        odd = jnp.pad(odd, widths)
    shape = list(even.shape)
    shape[axis] = 2 * even.shape[axis]
    f = jnp.stack([even, odd], axis=axis + 1).reshape(shape)
    return jax.lax.slice_in_dim(f, 0, nf, axis=axis)


def _prolong(coarse: tuple, fine: Level) -> tuple:
    out = []
    for c, mk in zip(coarse, fine.mask, strict=True):
        for ax in range(3):
            c = _prolong_axis(c, ax, fine.grid[ax])
        out.append(c * mk)
    return tuple(out)


def _restrict(fine_vec: tuple, fine: Level, coarse: Level) -> tuple:
    zeros = tuple(jnp.zeros(coarse.grid, fine_vec[0].dtype) for _ in fine_vec)
    (r,) = jax.linear_transpose(lambda c: _prolong(c, fine), zeros)(fine_vec)
    return tuple(a * mk for a, mk in zip(r, coarse.mask, strict=True))


def coarsest_grid(grid: tuple, coarse_dofs: int = COARSE_DOFS, dim: int = 3) -> tuple:
    """The site grid the coarsening of ``grid`` stops at (see module docstring)."""
    grid = tuple(grid)
    while int(np.prod(grid)) * dim > coarse_dofs and min(grid) >= 3:
        grid = tuple(_coarse_size(n) for n in grid)
    return grid


def supports(scene, coarse_dofs: int = COARSE_DOFS, max_coarsest: int = _MAX_COARSEST) -> bool:
    """Whether the multigrid preconditioner applies to ``scene`` (a simple cubic lattice
    that coarsens to at most ``max_coarsest`` dofs, not a frictionless floor with free
    walls)."""
    lat, bnd = scene.lattice, scene.boundary
    if lat.kind != "cubic" or not multigrid_floor_ok(lat.kind, bnd.floor, bnd.walls):
        return False
    grid = coarsest_grid((lat.layers, lat.depth or lat.width, lat.width), coarse_dofs)
    return int(np.prod(grid)) * 3 <= max_coarsest


def check_supported(model) -> None:
    """Raise a ValueError unless the model is a simple cubic lattice in stencil form."""
    if not model.block_vec or model.dim != 3:
        raise ValueError("precondition = 'multigrid' needs a simple cubic lattice ([lattice] "
                         "kind = 'cubic'); 2D lattices factorise fast: use precondition = "
                         "'factor' (lbfgs) or method = 'linear'")


def _grids(grid: tuple, coarse_dofs: int, dim: int) -> tuple:
    """The site grids of the levels, finest first (see module docstring)."""
    grids = [tuple(grid)]
    while int(np.prod(grids[-1])) * dim > coarse_dofs and min(grids[-1]) >= 3:
        grids.append(tuple(_coarse_size(n) for n in grids[-1]))
    return tuple(grids)


def _coarse_mask(mask: tuple, grid: tuple, cgrid: tuple) -> tuple:
    """Free-dof masks of the coarse grid: a coarse dof is held where the fine one at the
    same site is; a coarse site beyond the fine grid (even n) is free."""
    idx = np.ix_(*[np.minimum(2 * np.arange(c), n - 1) for c, n in zip(cgrid, grid,
                                                                      strict=True)])
    inside = np.ones(cgrid, bool)
    for ax, (c, n) in enumerate(zip(cgrid, grid, strict=True)):
        sl = [slice(None)] * 3
        sl[ax] = 2 * np.arange(c) > n - 1
        inside[tuple(sl)] = False
    return tuple(jnp.where(inside, mk[idx], 1.0).astype(mk.dtype) for mk in mask)


def _coarsest_factor(op: LatticeLevel, mask: tuple) -> jax.Array:
    """Cholesky factor of the coarsest level's ``M K M + (I - M)`` (``K``: the level
    operator's assembled matrix)."""
    m = jnp.stack(mask, axis=-1).reshape(-1)
    Kc = op.matrix() * m[:, None] * m[None, :] + jnp.diag(1.0 - m)
    return jnp.linalg.cholesky(Kc)


def hierarchy(model, theta: Params, degree: tuple = _DEGREE, coarse_dofs: int = COARSE_DOFS,
              lower: float = _LOWER, max_coarsest: int = _MAX_COARSEST) -> Hierarchy:
    """The multigrid hierarchy of the scaled linear stiffness of ``model`` (a simple cubic
    lattice) with spring constants ``theta`` (traceable: built inside the jitted solve);
    ``degree``: the smoother's (finest, coarser) Chebyshev degrees, or one for all;
    ``coarse_dofs``: coarsening stops at this many dofs; ``lower``: the lower end of the
    smoother's interval; ``max_coarsest``: the most dofs the exact coarse solve accepts.
    Every level's operator is a view of the stiffness operator,
    :meth:`~jaxlattice.energy.Stiffness.rediscretised`; this module chooses the grids,
    the boundary conditions of the coarse dofs and the smoother."""
    check_supported(model)
    dt = model.fext_base.dtype
    N, D = model.positions.shape
    grids = _grids(model.grid, coarse_dofs, D)
    size = int(np.prod(grids[-1])) * D
    if size > max_coarsest:
        raise ValueError(f"precondition = 'multigrid': the lattice coarsens only to "
                         f"{grids[-1][::-1]} sites ({size} dofs; an axis has fewer than 3 "
                         f"sites), too many for the exact coarse solve; use precondition = "
                         f"'factor' or method = 'linear'")
    free = jnp.zeros(N * D, dt).at[model.free_dof].set(1.0).reshape(grids[0] + (D,))
    mask = tuple(free[..., c] for c in range(D))
    levels = []
    # level 0 as a stencil, the coarse levels by gathers over their bond lists
    for i, op in enumerate(Stiffness(model, theta).rediscretised(grids)):
        if i:
            mask = _coarse_mask(mask, grids[i - 1], grids[i])
            op = op.as_flat()
        levels.append(Level(mask=mask, dinv=_inverse_l1(op.l1_rows(), mask), kb=op.kb,
                            kf=op.kf, grid=op.grid, stencil=i == 0))
    degree = (degree, degree) if isinstance(degree, int) else tuple(degree)
    return Hierarchy(levels=tuple(levels), chol=_coarsest_factor(op, mask),
                     degree=(int(degree[0]), int(degree[1])), lower=float(lower))


def _chebyshev(level, b: tuple, x: tuple | None, degree: int, lower: float,
               apply=None) -> tuple:
    """``degree`` steps of Chebyshev iteration for ``K x = b`` preconditioned by ``D_1^-1``
    on ``[lower, 1]`` (Saad, Iterative Methods, Alg. 12.1); ``apply(level, U)`` is the
    level's operator (this module's, or another lattice's)."""
    apply = _apply if apply is None else apply
    lo, hi = lower, 1.0
    theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
    sigma = theta / delta
    r = b if x is None else tuple(bi - ai for bi, ai in zip(b, apply(level, x), strict=True))
    d = tuple(di * ri / theta for di, ri in zip(level.dinv, r, strict=True))
    x = d if x is None else tuple(xi + di for xi, di in zip(x, d, strict=True))
    rho = 1.0 / sigma
    for _ in range(1, degree):
        d = _materialise(d)  # read at every neighbour by the operator (see vcycle)
        r = tuple(ri - ai for ri, ai in zip(r, apply(level, d), strict=True))
        rho_new = 1.0 / (2.0 * sigma - rho)
        d = tuple(rho_new * rho * di + 2.0 * rho_new / delta * dv * ri
                  for di, dv, ri in zip(d, level.dinv, r, strict=True))
        rho = rho_new
        x = tuple(xi + di for xi, di in zip(x, d, strict=True))
    return x


def _materialise(tree):
    """``tree``, computed into buffers of its own: the output of a one-trip while loop (XLA
    fuses nothing across a loop; ``lax.optimization_barrier`` does not stop fusion on the
    CPU). The trip count is 1 unless the first value is not finite (then 0): either way
    the result is ``tree``, and the compiler cannot remove the loop."""
    first = jax.tree.leaves(tree)[0].reshape(-1)[0]
    trips = jnp.isfinite(first).astype(jnp.int32)

    def body(c):  # scales by 1 on its one trip (an identity body would be simplified away)
        one = jnp.where(c[0] == 0, 1.0, 2.0)
        return c[0] + 1, jax.tree.map(lambda a: a * one.astype(a.dtype), c[1])

    return jax.lax.while_loop(lambda c: c[0] < trips, body, (jnp.int32(0), tree))[1]


def vcycle(h, b: tuple, level: int = 0, ops: tuple | None = None) -> tuple:
    """One V-cycle for ``K x = b`` from ``x = 0`` (``b``: one grid array per component).
    ``ops = (apply, restrict, prolong)``: the level operator and transfers (default this
    module's, for the simple cubic lattice; the triangular module passes its own)."""
    apply, restrict, prolong = (_apply, _restrict, _prolong) if ops is None else ops
    lev = h.levels[level]
    if level == len(h.levels) - 1:
        D = len(b)
        v = jnp.stack(b, axis=-1).reshape(-1)
        # through the upper factor L^T: LAPACK's column-major operand is then the stored
        # (row-major) L itself, not a transposed copy of it made in every cycle (572 dofs:
        # 0.26 ms instead of 1.1 ms)
        y = jax.scipy.linalg.cho_solve((h.chol.T, False), v).reshape(lev.grid + (D,))
        return tuple(y[..., c] * mk for c, mk in enumerate(lev.mask))
    deg = h.degree[0 if level == 0 else 1]
    # Each field that an operator reads at several places (the stencil's neighbours, the
    # interpolation's two parents) is materialised first: fused into its readers, its
    # arithmetic -- the whole coarser cycle -- would be redone for every read (measured on
    # a 401 x 150 triangular lattice: a CG solve 154 -> 113 ms).
    x = _materialise(_chebyshev(lev, b, None, deg, h.lower, apply))
    r = tuple(bi - ai for bi, ai in zip(b, apply(lev, x), strict=True))
    coarse = h.levels[level + 1]
    e = _materialise(vcycle(h, restrict(r, lev, coarse), level + 1, ops))
    x = _materialise(tuple(xi + ei for xi, ei in zip(x, prolong(e, lev), strict=True)))
    return _chebyshev(lev, b, x, deg, h.lower, apply)


def apply_vcycle(model, h, ops: tuple | None = None):
    """``r -> M r`` on the free dofs ``(n,)`` of ``model``: one V-cycle of the hierarchy
    ``h`` on the site grid (``ops`` as for :func:`vcycle`)."""
    N, D = model.positions.shape

    def apply(r):
        G = displacement_field(r, model).reshape(model.grid + (D,))
        y = vcycle(h, tuple(G[..., c] for c in range(D)), 0, ops)
        return free_part(jnp.stack(y, axis=-1).reshape(N, D), model)

    return apply


def preconditioner(model, theta: Params, degree: tuple = _DEGREE, coarse_dofs: int = COARSE_DOFS,
                   lower: float = _LOWER, max_coarsest: int = _MAX_COARSEST):
    """``r -> M r`` on the free dofs ``(n,)``: one V-cycle of :func:`hierarchy` (built once,
    here; ``theta`` is not differentiated through). Options as for :func:`hierarchy`."""
    theta = jax.lax.stop_gradient(theta)
    return apply_vcycle(model, hierarchy(model, theta, degree, coarse_dofs, lower,
                                         max_coarsest))
