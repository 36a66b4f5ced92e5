r"""Geometric multigrid preconditioner for the 2D triangular lattice.

The counterpart of :mod:`jaxlattice.solvers._multigrid` (simple cubic lattices) for
``kind = "triangular"`` scenes in stencil form (every site present): an approximate inverse
of the scaled linear (reference) stiffness ``K`` on the free dofs, applied as one symmetric
V-cycle, for preconditioned conjugate gradients and L-BFGS.

Levels. Level 0 is the scene's lattice on its ``(layers, width)`` site grid. Level l + 1 is
the triangular lattice of twice the spacing made of the even rows: coarse row ``m`` is fine
row ``2m`` and its site ``j`` the fine site ``i = 2j + (m mod 2)``. (Fine row ``2m`` has
``x = i``, so coarse row ``m`` has ``x = 2 (j + (m mod 2)/2)``: the same convention, odd rows
shifted by half a (coarse) spacing.) The coarse grid has ``(layers // 2 + 1, width // 2 + 1)``
sites, so it covers the fine one; with an even count it reaches beyond it. Every fine site is
then a coarse site or the midpoint of a coarse bond (each coarse triangle holds four fine
ones), except the first site of fine rows ``2m`` with ``m`` odd, to the left of coarse row
``m`` (which starts at ``x = 1``): it is the midpoint of the coarse sites ``x = 0`` of the
rows above and below (the top-left corner of ``layers = 3 mod 4`` rows, which has no row
above, takes the value of its right neighbour).

Transfer: linear interpolation on the coarse triangles, ``P`` (coarse -> fine): a coarse
site keeps its value, a midpoint gets the mean of its two coarse ends; restriction ``P^T``.

Coarse operator. For a field that is linear on each coarse triangle every fine bond is half
of a coarse bond or the midline of a coarse triangle parallel to one of its sides, so its
extension is half that of the parallel coarse bond: the Galerkin product ``P^T K P`` is
itself a spring network on the coarse lattice, the coarse bond ``e`` having the constant
``k_e = sum_b k_b / 4`` over the fine bonds ``b`` that map to it (its two halves and the
two parallel midlines of its triangles; fewer at the boundary). Each coarse level uses these
constants. They reproduce ``P^T K P`` to rounding everywhere but next to the left boundary,
where the horizontal fine bond of each notch has no parallel coarse bond and is carried to
the coarse bond along its row (the coarse matrix then differs from ``P^T K P`` by 7 - 15 %,
relative Frobenius norm, on 13 x 7 to 12 x 8 lattices). So the spring constants stay the
same at every spacing (in 2D a lattice with the same moduli has the same spring constants
at any spacing; the 3D module doubles them per level, which here would differ from
``P^T K P`` by 100 %); layer factors are averaged over the fine rows a coarse bond spans
(horizontal bonds of coarse row ``m``: weights 1/4, 1/2, 1/4 on fine rows ``2m - 1, 2m,
2m + 1``; oblique bonds 1/2, 1/2 on layers ``2m, 2m + 1``); per-bond constants
(``theta.k_bond``) are carried bond by bond. A compliant floor's springs are carried as
``P^T k_f`` on the floor row (the lumped Galerkin product: 2 ``k_f`` per coarse floor site,
the floor length it stands for). These operators are views of the stiffness operator,
:meth:`jaxlattice.energy.Stiffness.lumped_galerkin`, given this module's plan (the
fine-bond -> coarse-bond map :func:`_bond_map` and the interpolation's floor parents), as
are each level's l1 diagonal and the coarsest level's matrix
(:class:`~jaxlattice.energy.LatticeLevel`).

Boundary conditions. A coarse dof is held where the fine dof at the same site is held (the
floor, frictionless walls); a coarse site beyond the fine grid takes the condition of the
nearest fine site of its row (the floor and the walls extend), and the first site of a
coarse row that starts at ``x = 1`` that of the fine site ``x = 0`` to its left (so that
the coarse lattice has its own frictionless walls: this brings the condition number of
``M K`` on a 33 x 12 lattice with frictionless floor and walls from 8.0 to 3.6); a coarse
dof that no free fine dof interpolates from is held. A frictionless floor with free walls
is supported: the pin that removes the rigid horizontal motion is carried to each coarse
level (a pin between two coarse floor sites pins the one to its right).

Levels of at least ``stencil_sites`` sites (the finest always) apply ``K`` as a stencil: each
site pulls the forces of its bonds from shifted slices of the padded field, one pass over
the grid per component (no scattering of bond forces onto their ends); smaller levels by
gathers over their bond list, which compiles faster and is as fast on grids that small
(401 x 150: bond lists on the coarse levels make a CG solve 181 ms instead of 103 ms).

Coarsening stops when a level has at most ``coarse_dofs`` degrees of freedom or fewer than 3
rows or columns; the coarsest level is solved exactly (dense Cholesky of ``M K M + (I - M)``,
``M`` the free-dof mask).

Smoother: Chebyshev polynomial in ``D_1^{-1} K`` on ``[lower, 1]`` (degree 1 on the finest
level, 2 on the coarser ones), ``D_1`` the l1 diagonal (row sums of ``|K|``), as in the cubic
module: by Gershgorin ``lambda_max(D_1^{-1} K) <= 1``, no eigenvalue estimate is needed. The
same smoother before and after the coarse correction makes the V-cycle symmetric positive
definite.

Example:
  >>> import jaxlattice as jl
  >>> scene = jl.load_scene({"lattice": {"kind": "triangular", "width": 129, "layers": 48}})
  >>> supports(scene), coarsest_grid((48, 129))
  (True, (4, 9))
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..energy import LatticeLevel, Stiffness
from ..network import Params, pad_config, triangular_blocks
from . import _multigrid as _mg

__all__ = ["Hierarchy", "Level", "hierarchy", "vcycle", "preconditioner", "supports",
           "coarsest_grid", "check_supported"]

#: lower end of the smoother's Chebyshev interval [lower, 1] for D_1^-1 K
_LOWER = 1.0 / 30.0
#: most degrees of freedom of the coarsest level (solved by a dense Cholesky factorisation)
_MAX_COARSEST = 4000
#: degrees of the Chebyshev smoother (finest level, coarser levels)
_DEGREE = (1, 2)


# The hierarchy's pytrees are the cubic module's. On this lattice a stencil level's ``kb``
# holds every site's constant at each neighbour offset of :func:`_neighbours`
# (``grid``-shaped, 0 where there is no bond); a bond-list level's ``(constants (B,),)``
# in block order; ``kf`` the compliant floor's springs on the floor row ``(width,)``.
Level = _mg.Level
Hierarchy = _mg.Hierarchy


# -- static structure (numpy, per grid) ------------------------------------------------------


def _coarse_size(n: int) -> int:
    return n // 2 + 1


def _coarse(grid: tuple) -> tuple:
    return tuple(_coarse_size(n) for n in grid)


def _shape(ends: tuple) -> tuple:
    return tuple(len(range(*t)) for t in ends)


def _block_normals(grid: tuple) -> tuple:
    """Unit vectors (x, z) of ``r_i - r_j`` of every stencil block: per block, per component,
    a float (the same on every row) or a ``(rows, 1)`` array (the parity-dependent oblique
    block): the operator's geometry, :meth:`LatticeLevel.normals`."""
    return LatticeLevel.normals("triangular", grid)


def _bond_ends(grid: tuple, fine_units: bool) -> tuple:
    """Ends of every bond of the ``(layers, width)`` lattice as (row, 2x), in block order:
    ``(ra, xa, rb, xb)``, each ``(B,)`` int32; ``fine_units``: coordinates of the lattice as a
    coarse level (row 2m, 2x = 4j + 2 (m mod 2)) of the grid twice as fine."""
    L, W = grid
    ends = [[], [], [], []]
    for _, ea, eb in triangular_blocks(W, L):
        for k, e in enumerate((ea, eb)):
            r = np.arange(*e[0], dtype=np.int32)[:, None]
            x2 = 2 * np.arange(*e[1], dtype=np.int32)[None, :] + (r & 1)
            r, x2 = np.broadcast_arrays(r, x2)
            if fine_units:
                r, x2 = 2 * r, 2 * x2
            ends[2 * k].append(r.ravel())
            ends[2 * k + 1].append(x2.ravel())
    return tuple(np.concatenate(e) for e in ends)


def _is_coarse(r: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Whether fine sites (row ``r``, ``2x``) are sites of the coarse lattice. (Integer
    arithmetic by bits throughout this section: ``& 1`` for ``% 2``, ``>> 1`` for ``// 2``,
    the same on negative values; these maps are built for lattices of millions of sites.)"""
    return ((r & 1) == 0) & ((x2 & 3) == ((r >> 1) & 1) * 2)


def _parent_edge(r: np.ndarray, x2: np.ndarray, Lc: int) -> tuple:
    """The two coarse ends (row, 2x) of which the (non-coarse) fine sites ``(r, x2)`` are the
    midpoint, ``(ar, ax, br, bx)``, and whether that exists (False: the top-left corner)."""
    even = (r & 1) == 0
    # even rows: the midpoint of a coarse horizontal bond, but the first site of a coarse
    # row that starts at x = 1 sits between the rows above and below
    notch = even & (x2 == 0) & ((r >> 1) & 1 == 1)
    # odd rows: the midpoint of the oblique coarse bond through it
    i = (x2 - 1) >> 1
    p = ((r - 1) >> 1) & 1
    xb = np.where((i & 1) == p, i, i + 1)
    xa = np.where(xb == i, i + 1, i)
    ar = np.where(even, np.where(notch, r - 2, r), r - 1)
    br = np.where(even, np.where(notch, r + 2, r), r + 1)
    ax = np.where(even, np.where(notch, 0, x2 - 2), 2 * xb)
    bx = np.where(even, np.where(notch, 0, x2 + 2), 2 * xa)
    ok = ~notch | (r + 2 <= 2 * (Lc - 1))
    return ar, ax, br, bx, ok


def _coarse_index(r: np.ndarray, x2: np.ndarray, Wc: int) -> np.ndarray:
    """Flat coarse-grid index of coarse sites given in fine (row, 2x)."""
    m = r >> 1
    return m * Wc + (((x2 >> 1) - (m & 1)) >> 1)


@functools.lru_cache(maxsize=64)
def _prolong_map(grid: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Interpolation from the coarse grid of ``grid``: fine site ``s`` (flat) gets
    ``(c[ia[s]] + c[ib[s]]) / 2``, coarse flat indices ``ia, ib`` (equal at coarse sites)."""
    L, W = grid
    Lc, Wc = _coarse(grid)
    r, i = np.divmod(np.arange(L * W, dtype=np.int32), W)
    x2 = 2 * i + (r & 1)
    on = _is_coarse(r, x2)
    ar, ax, br, bx, ok = _parent_edge(r, x2, Lc)
    # the corner: its right neighbour (x = 1), a coarse site
    ia = np.where(on, _coarse_index(r, x2, Wc),
                  np.where(ok, _coarse_index(ar, ax, Wc), _coarse_index(r, x2 + 2, Wc)))
    ib = np.where(on, ia, np.where(ok, _coarse_index(br, bx, Wc), ia))
    assert ia.max() < Lc * Wc and ib.max() < Lc * Wc and min(ia.min(), ib.min()) >= 0
    # int32: half the size of the constants the compiled V-cycle embeds
    return ia.astype(np.int32), ib.astype(np.int32)


@functools.lru_cache(maxsize=64)
def _site_map(grid: tuple) -> np.ndarray:
    """Flat fine index of the site of every coarse site, or of the nearest fine site of its
    row where it lies beyond the fine grid."""
    L, W = grid
    Lc, Wc = _coarse(grid)
    m, j = np.divmod(np.arange(Lc * Wc), Wc)
    r = np.minimum(2 * m, L - 1)
    i = np.minimum(2 * j + m % 2, W - 1)
    return (r * W + i).astype(np.int32)


class _EdgeTable:
    """The coarse bonds (in fine units) by their key (direction, lower end): a dense table
    over the coarse lattice's extent with a margin, so that a look-up is one gather."""

    def __init__(self, cgrid: tuple):
        self.n_rows, self.n_x = 2 * cgrid[0] + 12, 4 * cgrid[1] + 24
        key = self.keys(*_bond_ends(cgrid, fine_units=True))
        assert (key >= 0).all()
        self.table = np.full(3 * self.n_rows * self.n_x, -1, np.int32)
        self.table[key] = np.arange(len(key), dtype=np.int32)

    def keys(self, ar, ax, br, bx) -> np.ndarray:
        """One integer per bond from its ends (row, 2x): (direction, lower end); -1 where the
        lower end lies outside rows ``[-4, n_rows - 4)``, 2x ``[-8, n_x - 8)``."""
        swap = (ar > br) | ((ar == br) & (ax > bx))
        lr, lx = np.where(swap, br, ar), np.where(swap, bx, ax)
        dr, dx = np.where(swap, ar - br, br - ar), np.where(swap, ax - bx, bx - ax)
        cls = np.where(dr == 0, 0, np.where(dx > 0, 1, 2))
        r, x = lr + 4, lx + 8
        inside = (r >= 0) & (r < self.n_rows) & (x >= 0) & (x < self.n_x)
        return np.where(inside, (cls * self.n_rows + r) * self.n_x + x, -1)

    def lookup(self, ar, ax, br, bx) -> np.ndarray:
        """The coarse bond with these ends, or -1."""
        k = self.keys(ar, ax, br, bx)
        return np.where(k >= 0, self.table[np.maximum(k, 0)], -1)


@functools.lru_cache(maxsize=64)
def _bond_map(grid: tuple) -> tuple[np.ndarray, np.ndarray, int]:
    """The coarse bond of each fine bond (the Galerkin product of the linear interpolation:
    ``k_coarse = sum k_fine / 4`` over ``fine -> coarse``): ``(fine, coarse)`` indices of the
    pairs and the number of dropped fine bonds (top-left corner)."""
    cgrid = _coarse(grid)
    Lc = cgrid[0]
    table = _EdgeTable(cgrid)
    ar, ax, br, bx = _bond_ends(grid, fine_units=False)
    sr, sx = br - ar, bx - ax
    a_on, b_on = _is_coarse(ar, ax), _is_coarse(br, bx)
    # a half of a coarse bond: from its coarse end, twice as long
    target = np.where(a_on, table.lookup(ar, ax, ar + 2 * sr, ax + 2 * sx),
                      np.where(b_on, table.lookup(br - 2 * sr, bx - 2 * sx, br, bx), -1))
    # a midline of a coarse triangle: the side opposite the common corner of its ends' edges
    mid = np.flatnonzero(~a_on & ~b_on)
    if len(mid):
        a1r, a1x, a2r, a2x, ok1 = _parent_edge(ar[mid], ax[mid], Lc)
        b1r, b1x, b2r, b2x, ok2 = _parent_edge(br[mid], bx[mid], Lc)
        e11 = (a1r == b1r) & (a1x == b1x)
        e12 = (a1r == b2r) & (a1x == b2x)
        e21 = (a2r == b1r) & (a2x == b1x)
        e22 = (a2r == b2r) & (a2x == b2x)
        ua = e11 | e12  # a1 is the common corner: the midline's side is from a2
        ub = e11 | e21
        t = table.lookup(np.where(ua, a2r, a1r), np.where(ua, a2x, a1x),
                         np.where(ub, b2r, b1r), np.where(ub, b2x, b1x))
        target[mid] = np.where(ok1 & ok2 & (e11 | e12 | e21 | e22), t, -1)
    # the fine bond of a notch along the coarse row: the coarse bond from its coarse end
    miss = np.flatnonzero((target < 0) & (a_on | b_on))
    if len(miss):
        on = a_on[miss]
        er, ex = np.where(on, ar[miss], br[miss]), np.where(on, ax[miss], bx[miss])
        tr, tx = np.where(on, -sr[miss], sr[miss]), np.where(on, -sx[miss], sx[miss])
        target[miss] = table.lookup(er, ex, er + 2 * tr, ex + 2 * tx)
    keep = target >= 0
    return (np.flatnonzero(keep).astype(np.int32), target[keep].astype(np.int32),
            int(np.sum(~keep)))


def _bond_count(grid: tuple) -> int:
    """The number of bonds of the ``(layers, width)`` lattice."""
    L, W = grid
    return sum(int(np.prod(_shape(ea))) for _, ea, _ in triangular_blocks(W, L))


def _bond_list(grid: tuple) -> tuple:
    """Flat site indices of both ends and unit vectors (x, z) of every bond, block order
    (:meth:`LatticeLevel.bonds`)."""
    return LatticeLevel.bonds("triangular", grid)


# -- operators on one level ------------------------------------------------------------------


def _is_zero(c) -> bool:
    return isinstance(c, float) and c == 0.0


def _const(c, dtype):
    return c if isinstance(c, float) else jnp.asarray(c, dtype)


@functools.lru_cache(maxsize=64)
def _neighbours(grid: tuple) -> tuple:
    """The eight grid offsets ``(dr, di)`` at which a site of the triangular lattice can
    have a neighbour (row parity decides which: an even row's upper and lower neighbours
    are at ``di = -1, 0``, an odd row's at ``0, +1``), each with the stencil block its bonds
    come from, the end of that block the site is (0: ``ends_i``, 1: ``ends_j``) and the unit
    vector (x, z) of the bond (a float, or ``(rows, 1)`` over the grid's rows where it
    depends on the parity)."""
    L, W = grid
    out = []
    for b, ((_, ea, eb), n) in enumerate(zip(triangular_blocks(W, L), _block_normals(grid),
                                             strict=True)):
        d = (eb[0][0] - ea[0][0], eb[1][0] - ea[1][0])
        for end, (dr, di), rows in ((0, d, ea[0]), (1, (-d[0], -d[1]), eb[0])):
            comps = []
            for nc in n:
                if isinstance(nc, float):
                    comps.append(nc)
                else:  # per bond row -> per grid row (rows without this neighbour: 0)
                    full = np.zeros((L, 1))
                    full[slice(*rows)] = nc
                    comps.append(full)
            out.append((int(dr), int(di), b, end, tuple(comps)))
    return tuple(out)


def _pull_constants(grid: tuple, kb: list, dtype) -> tuple:
    """The spring constant of every site's bond at each offset of :func:`_neighbours`,
    ``(rows, width)`` per offset (0 where the site has no such bond)."""
    zero = jnp.zeros((), dtype)
    blocks = triangular_blocks(grid[1], grid[0])
    out = []
    for _, _, b, end, _ in _neighbours(grid):
        ends = blocks[b][1 + end]
        shape = _shape(ends)
        k = jnp.broadcast_to(jnp.asarray(kb[b], dtype), shape)
        out.append(jax.lax.pad(k, zero, pad_config(ends, grid)) if min(shape) > 0
                   else jnp.zeros(grid, dtype))
    return tuple(out)


def _apply(level: Level, U: tuple) -> tuple:
    """``M K M U`` on one level (``U``: the x and z grid arrays). On stencil levels each site
    pulls the forces of its (at most six) bonds from shifted slices of the padded field,
    ``(K u)_s = sum_o k_so n_o (n_o . (u_s - u_{s+o}))``: one pass over the grid per
    component, no scattering of bond forces onto their ends."""
    if not level.stencil:
        return _apply_bonds(level, U)
    L, W = level.grid
    dt = U[0].dtype
    U = [u * mk for u, mk in zip(U, level.mask, strict=True)]
    padded = [jnp.pad(u, 1) for u in U]
    acc = [jnp.zeros(level.grid, dt) for _ in U]
    for (dr, di, _, _, n), k in zip(_neighbours(level.grid), level.kb, strict=True):
        n = [_const(nc, dt) for nc in n]
        live = [c for c, nc in enumerate(n) if not _is_zero(nc)]
        e = sum(n[c] * (U[c] - padded[c][1 + dr:1 + dr + L, 1 + di:1 + di + W])
                for c in live)
        ke = k * e
        for c in live:
            acc[c] = acc[c] + ke * n[c]
    if level.kf is not None:  # compliant floor: springs on both components of row 0
        acc = [a.at[0].add(level.kf * u[0]) for a, u in zip(acc, U, strict=True)]
    return tuple(a * mk for a, mk in zip(acc, level.mask, strict=True))


def _apply_bonds(level: Level, U: tuple) -> tuple:
    """:func:`_apply` by gathers over the bond list."""
    grid = level.grid
    dt = U[0].dtype
    ia, ib, *n = _bond_list(grid)
    (kb,) = level.kb
    u = [(x * mk).reshape(-1) for x, mk in zip(U, level.mask, strict=True)]
    n = [jnp.asarray(nc, dt) for nc in n]
    ke = kb * sum(nc * (uc[ia] - uc[ib]) for nc, uc in zip(n, u, strict=True))
    out = []
    for c, nc in enumerate(n):
        F = ke * nc
        a = jnp.zeros(grid[0] * grid[1], dt).at[ia].add(F).at[ib].add(-F).reshape(grid)
        if level.kf is not None:
            a = a.at[0].add(level.kf * u[c][:grid[1]])
        out.append(a * level.mask[c])
    return tuple(out)


def _prolong_raw(c: jax.Array, fine_grid: tuple) -> jax.Array:
    """``P c`` for one component (no masks)."""
    ia, ib = _prolong_map(fine_grid)
    flat = c.reshape(-1)
    return (0.5 * (flat[ia] + flat[ib])).reshape(fine_grid)


def _restrict_raw(f: jax.Array, fine_grid: tuple) -> jax.Array:
    """``P^T f`` for one component (no masks)."""
    ia, ib = _prolong_map(fine_grid)
    cg = _coarse(fine_grid)
    h = 0.5 * f.reshape(-1)
    out = jnp.zeros(cg[0] * cg[1], f.dtype).at[ia].add(h).at[ib].add(h)
    return out.reshape(cg)


def _prolong(coarse: tuple, fine: Level) -> tuple:
    return tuple(_prolong_raw(c, fine.grid) * mk
                 for c, mk in zip(coarse, fine.mask, strict=True))


def _restrict(fine_vec: tuple, fine: Level, coarse: Level) -> tuple:
    return tuple(_restrict_raw(f * mf, fine.grid) * mc
                 for f, mf, mc in zip(fine_vec, fine.mask, coarse.mask, strict=True))


def _coarse_mask(mask: tuple, grid: tuple) -> tuple:
    """Free-dof masks of the coarse level of ``grid`` (see module docstring)."""
    L, W = grid
    cg = _coarse(grid)
    site = _site_map(grid)
    out = []
    for c, mk in enumerate(mask):
        m = mk.reshape(-1)[site].reshape(cg)
        if c == 0 and W >= 3:
            # a pin (a held x between two free x of the floor row, not at a coarse site,
            # as for a frictionless floor with free walls) holds the coarse site to its right
            row = mk[0]
            iso = (1.0 - row[1:W - 1:2]) * row[0:W - 2:2] * row[2:W:2]
            m = m.at[0, 1:1 + iso.shape[0]].multiply(1.0 - iso)
        # the first site of a coarse row that starts at x = 1 also stands for the fine site
        # x = 0 to its left: held where that one is (a frictionless wall)
        left = mk[2::4, 0]
        m = m.at[1:1 + 2 * left.shape[0]:2, 0].multiply(left)
        # held where no free fine dof interpolates from it
        reach = _restrict_raw(mk, grid)
        out.append(jnp.where(reach > 0, m, 0.0).astype(mk.dtype))
    return tuple(out)


def coarsest_grid(grid: tuple, coarse_dofs: int = _mg.COARSE_DOFS) -> tuple:
    """The ``(layers, width)`` site grid the coarsening of ``grid`` stops at."""
    grid = tuple(grid)
    while int(np.prod(grid)) * 2 > coarse_dofs and min(grid) >= 3:
        grid = _coarse(grid)
    return grid


def supports(scene, coarse_dofs: int = _mg.COARSE_DOFS, max_coarsest: int = _MAX_COARSEST) -> bool:
    """Whether this preconditioner applies to ``scene``: a triangular lattice that coarsens
    to at most ``max_coarsest`` dofs (every boundary option is supported)."""
    lat = scene.lattice
    if lat.kind != "triangular":
        return False
    grid = coarsest_grid((lat.layers, lat.width), coarse_dofs)
    return int(np.prod(grid)) * 2 <= max_coarsest


def check_supported(model) -> None:
    """Raise a ValueError unless the model is a triangular lattice in stencil form."""
    ok = bool(model.block_vec) and model.dim == 2 and len(model.grid) == 2
    if ok:
        L, W = model.grid
        ok = model.blocks == triangular_blocks(W, L)
    if not ok:
        raise ValueError("precondition = 'multigrid' on a 2D lattice needs a triangular "
                         "lattice with every site present ([lattice] kind = 'triangular'); "
                         "use precondition = 'factor' (lbfgs) or method = 'linear'")


def _maps(grid: tuple) -> tuple:
    """The coarsening's plan for the operator's lumped Galerkin view
    (:meth:`~jaxlattice.energy.Stiffness.lumped_galerkin`): the (fine, coarse) bond pairs
    and the two interpolation parents of each floor site."""
    src, dst, _ = _bond_map(grid)
    ia, ib = _prolong_map(grid)
    return src, dst, ia[:grid[1]], ib[:grid[1]]


def hierarchy(model, theta: Params, degree: tuple = _DEGREE, coarse_dofs: int = _mg.COARSE_DOFS,
              lower: float = _LOWER, max_coarsest: int = _MAX_COARSEST,
              stencil_sites: int = 2048) -> Hierarchy:
    """The multigrid hierarchy of the scaled linear stiffness of ``model`` (a triangular
    lattice) with spring constants ``theta`` (traceable: built inside the jitted solve);
    ``degree``: the smoother's (finest, coarser) Chebyshev degrees, or one for all;
    ``coarse_dofs``: coarsening stops at this many dofs; ``lower``: the lower end of the
    smoother's interval; ``max_coarsest``: the most dofs the exact coarse solve accepts;
    ``stencil_sites``: levels with at least this many sites are applied as stencils (see
    the module docstring; the results agree to rounding). Every level's operator is a view
    of the stiffness operator, :meth:`~jaxlattice.energy.Stiffness.lumped_galerkin`, on
    this module's plan (grids, bond and interpolation maps); this module chooses the
    boundary conditions of the coarse dofs and the smoother."""
    check_supported(model)
    dt = model.fext_base.dtype
    N, D = model.positions.shape
    grids = _mg._grids(model.grid, coarse_dofs, D)
    size = int(np.prod(grids[-1])) * D
    if size > max_coarsest:
        raise ValueError(f"precondition = 'multigrid': the lattice coarsens only to "
                         f"{grids[-1][1]} x {grids[-1][0]} sites ({size} dofs; fewer than 3 "
                         f"rows or columns), too many for the exact coarse solve; use "
                         f"precondition = 'factor' or method = 'linear'")
    free = jnp.zeros(N * D, dt).at[model.free_dof].set(1.0).reshape(grids[0] + (D,))
    mask = tuple(free[..., c] for c in range(D))
    ops = Stiffness(model, theta).lumped_galerkin(grids, tuple(map(_maps, grids[:-1])))
    levels = []
    for i, op in enumerate(ops):
        grid = op.grid
        if i:
            mask = _coarse_mask(mask, grids[i - 1])
        stencil = i == 0 or int(np.prod(grid)) >= stencil_sites
        op = op.as_blocks() if stencil else op.as_flat()
        levels.append(Level(mask=mask, dinv=_mg._inverse_l1(op.l1_rows(), mask),
                            kb=_pull_constants(grid, op.kb, dt) if stencil else op.kb,
                            kf=op.kf, grid=grid, stencil=stencil))
    degree = (degree, degree) if isinstance(degree, int) else tuple(degree)
    return Hierarchy(levels=tuple(levels), chol=_mg._coarsest_factor(op, mask),
                     degree=(int(degree[0]), int(degree[1])), lower=float(lower))


_OPS = (_apply, _restrict, _prolong)  # this lattice's level operator and transfers


def vcycle(h: Hierarchy, b: tuple, level: int = 0) -> tuple:
    """One V-cycle for ``K x = b`` from ``x = 0`` (``b``: the x and z grid arrays); the
    cycle itself is the cubic module's, with this lattice's operators."""
    return _mg.vcycle(h, b, level, _OPS)


def preconditioner(model, theta: Params, degree: tuple = _DEGREE,
                   coarse_dofs: int = _mg.COARSE_DOFS, lower: float = _LOWER,
                   max_coarsest: int = _MAX_COARSEST):
    """``r -> M r`` on the free dofs ``(n,)``: one V-cycle of :func:`hierarchy` (built once,
    here; ``theta`` is not differentiated through). Options as for :func:`hierarchy`."""
    theta = jax.lax.stop_gradient(theta)
    h = hierarchy(model, theta, degree, coarse_dofs, lower, max_coarsest)
    return _mg.apply_vcycle(model, h, _OPS)
