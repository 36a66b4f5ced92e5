r"""Coarse-grained (Glasser--Goldhirsch) stress from bond forces: the array-level engine.

Pure JAX functions on arrays; no lattice objects.  Units: lengths in lattice spacings d,
forces in units of the applied load, so stress (2D) is force / length and (3D) force / area.

Definition (docs/conventions.md, **positive in compression**)::

    sigma_ab(r) = sum_bonds f_{i/j,a} r_{ij,b} int_0^1 phi(r - r_i + s r_ij) ds

with r_ij = r_i - r_j, f_{i/j} the force on i exerted by j and the Gaussian kernel
phi(R) = exp(-(R/w)^2) / (pi^(D/2) w^D).  Each bond appears once: that is the paper's
1/2 sum over ordered pairs, since (i, j) and (j, i) give the same term.  A compressed bond pushes
i away from j, f_{i/j} parallel to r_ij, and so gives positive sigma; a bond force given as a
scalar f (positive in compression, docs/conventions.md) means f_{i/j} = f r_ij / |r_ij|.
For central forces sigma is symmetric.  The kinetic term of the full formula is absent
(statics).

Sum rule: int sigma_ab(r) d^D r = sum_bonds f_{i/j,a} r_{ij,b} = :func:`virial`.

Boundaries: every bond in the arrays enters like any other, bonds to fixed (floor)
particles included; external forces (floor reactions, the applied load, gravity) are not
bonds and do not enter.  The field is therefore the bond stress of the material present:
within ~2 w of a free or supported surface the kernel reaches into empty space and the
coarse-grained stress is biased low (use the smeared floor reactions for floor profiles).

Kernel cut-off (``cutoff`` = c, in units of w): the Gaussian is replaced by the truncated
kernel phi(R) [|R| < c w] / P(D/2, c^2) (renormalised to unit mass when ``renormalise``,
the default; see :func:`jaxlattice.fields.truncated_mass`).  Each bond is clipped to the
ball of radius c w around the point, so only bonds whose segment comes within c w
contribute and the field is continuous in all positions.  The evaluation then visits, per
point, only the candidate bonds of its cell (:func:`bond_cells`, a uniform grid over bond
midpoints built once in NumPy): the cost is O(points x local bonds), not
O(points x bonds).  ``cutoff=None`` is the exact full sum over all bonds.
The error of the default ``DEFAULT_CUTOFF`` is measured in
``experiments/bench_stress_cutoff.py`` (results in ``experiments/results/``).

Example (2D, one compressed horizontal bond of length 1 carrying force 1):

>>> import jax.numpy as jnp
>>> from jaxlattice.fields import stress_from_bonds, virial, grid_points
>>> r_i, r_j = jnp.array([[0.5, 0.0]]), jnp.array([[-0.5, 0.0]])
>>> f = jnp.array([1.0])                      # scalar bond force, compression > 0
>>> grid = grid_points(-8.0, 8.0, -8.0, 8.0, 81, 81)       # (nz, nx, 2), spacing 0.2
>>> s = stress_from_bonds(grid, r_i, r_j, f, w=1.0)       # (81, 81, 2, 2)
>>> s.shape, grid[40, 40].tolist()
((81, 81, 2, 2), [0.0, 0.0])
>>> round(float(s[40, 40, 0, 0]), 6), float(s[40, 40, 1, 1])   # erf(1/2)/sqrt(pi), 0
(0.293661, 0.0)
>>> round(float(s[..., 0, 0].sum() * 0.2**2), 7), virial(r_i, r_j, f)[0, 0].item()
(1.0, 1.0)
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check
from ._kernel import (
    check_positive,
    kernel,
    line_integral,
    segment_components,
    truncated_mass,
)

__all__ = [
    "DEFAULT_CUTOFF",
    "BondCells",
    "bond_cells",
    "bond_force_vectors",
    "grid_points",
    "grid_points_3d",
    "kernel",
    "line_integral",
    "line_points",
    "plane_points",
    "stress_from_bonds",
    "truncated_mass",
    "virial",
]

DEFAULT_CUTOFF = 4.5
"""Default kernel cut-off in units of w.

Measured error (``experiments/bench_stress_cutoff.py``, renormalised kernel, relative to the
peak |sigma|): <= 2.1e-9 in 2D (triangular 41 x 15 and 401 x 150, w = 0.5, 1, 2, point load
and random forces) and <= 9.5e-9 in 3D (simple cubic 13^3 and 41 x 41 x 20, w = 1).
The error follows the kernel mass outside the ball, 1 - P(D/2, c^2) (1.6e-9 in 2D, 8.3e-9
in 3D at c = 4.5), and is bounded by about twice it.  c = 4 would meet 1e-6 in 2D
(1.5e-7 measured) but has too little margin in 3D (6.9e-7 measured, bound ~1e-6), so one
value, 4.5, serves both.  ``renormalise=False`` halves the error at the peak but leaves a
relative bias 1 - P(D/2, c^2) in smooth regions and breaks the sum rule.
"""

DEFAULT_BLOCK_PAIRS = 2**18
"""Point-bond pairs evaluated per block (bounds memory at ~ tens of MB)."""

_MIN_BLOCK_POINTS = 8  # blocks of 1-2 points run 2-5x slower per pair on the CPU


# --------------------------------------------------------------------------- validation


def _bond_arrays(r_i, r_j, f_ij):
    """Validate bond arrays; return (r_i, r_j, f_ij, dim) as JAX arrays."""
    r_i, r_j, f_ij = jnp.asarray(r_i), jnp.asarray(r_j), jnp.asarray(f_ij)
    if r_i.ndim != 2 or r_i.shape[1] not in (2, 3):
        raise ValueError(f"r_i must have shape (m, 2) or (m, 3), got {r_i.shape}")
    if r_j.shape != r_i.shape:
        raise ValueError(f"r_j must have the shape of r_i {r_i.shape}, got {r_j.shape}")
    m, dim = r_i.shape
    if f_ij.shape not in ((m,), (m, dim)):
        raise ValueError(f"f_ij must have shape ({m},) or ({m}, {dim}), got {f_ij.shape}")
    return r_i, r_j, f_ij, dim


def _points_array(points, dim):
    points = jnp.asarray(_check.array("points", points) if _is_concrete(points) else points)
    if points.ndim < 1 or points.shape[-1] != dim:
        raise ValueError(f"points must have shape (..., {dim}), got {points.shape}")
    return points


def _is_concrete(*arrays) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in arrays)


# ------------------------------------------------------------------------------- bonds


def bond_force_vectors(r_i, r_j, f_ij):
    """Force on i exerted by j, (m, D), from a scalar or vector bond force.

    ``f_ij`` (m, D) is returned unchanged; ``f_ij`` (m,) is the scalar bond force, positive
    in compression, and becomes f r_ij / |r_ij| (zero for a zero-length bond).
    """
    r_i, r_j, f_ij, _ = _bond_arrays(r_i, r_j, f_ij)
    if f_ij.ndim == 2:
        return f_ij
    r_ij = r_i - r_j
    bb = jnp.sum(r_ij * r_ij, axis=-1)
    safe = bb > 0.0
    length = jnp.sqrt(jnp.where(safe, bb, 1.0))
    return jnp.where(safe, f_ij / length, 0.0)[:, None] * r_ij


def _bond_moments(r_i, r_j, f_ij):
    """(r_ij, M) with M_ab = f_{i/j,a} r_{ij,b}, shape (m, D, D)."""
    f_vec = bond_force_vectors(r_i, r_j, f_ij)
    r_ij = jnp.asarray(r_i) - jnp.asarray(r_j)
    return r_ij, f_vec[:, :, None] * r_ij[:, None, :]


def virial(r_i, r_j, f_ij):
    """Bond virial sum_bonds f_{i/j,a} r_{ij,b}, (D, D): the integral of sigma over space.

    Same arguments as :func:`stress_from_bonds`; positive (trace) for compressed bonds.

    >>> import jax.numpy as jnp
    >>> virial(jnp.array([[0.0, 1.0]]), jnp.array([[0.0, 0.0]]), jnp.array([2.0])).tolist()
    [[0.0, 0.0], [0.0, 2.0]]
    """
    r_i, r_j, f_ij, _ = _bond_arrays(r_i, r_j, f_ij)
    return jnp.sum(_bond_moments(r_i, r_j, f_ij)[1], axis=0)


# ------------------------------------------------------------------------------- cells


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["table"],
    meta_fields=["origin", "cell_size", "shape", "radius", "n_bonds"],
)
@dataclasses.dataclass(frozen=True)
class BondCells:
    """Static cell lists of bonds for the cut-off evaluation (built by :func:`bond_cells`).

    Attributes:
      table: (n_cells, K) int32; row c lists the bonds that can come within ``radius``
        of a point in cell c, padded with ``n_bonds`` (a zero dummy bond).
      origin: lower corner of the cell grid (tuple of D floats).
      cell_size: edge of a cubic cell.
      shape: cells per axis (tuple of D ints), C order.
      radius: distance the lists cover around any point (cutoff * w + skin).
      n_bonds: number of bonds m the lists index.
    """

    table: jax.Array
    origin: tuple
    cell_size: float
    shape: tuple
    radius: float
    n_bonds: int

    @property
    def candidates(self) -> int:
        """K, the padded number of candidate bonds visited per point."""
        return int(self.table.shape[1])


def bond_cells(
    r_i, r_j, w=1.0, cutoff=DEFAULT_CUTOFF, skin=0.0, subdivide=2, max_cells=None
) -> BondCells:
    """Uniform cell grid over bond midpoints, with padded neighbourhood bond lists.

    Built once in NumPy from concrete positions (not traceable).  A bond of length L whose
    segment comes within R = ``cutoff * w`` of a point p has its midpoint within R + L/2
    of p.  With cell edge (R + max L / 2 + skin) / n, n = ``subdivide``, such midpoints lie
    in the (2n + 1)^D cells around p's cell; each cell keeps, of those, the bonds whose
    midpoint is within R + skin + L/2 of the cell's box.  This is exact, also for points
    outside the grid (they use the nearest cell).  With ``skin`` > 0 the lists stay valid
    while every bond end moves by less than skin / 2 (reuse across nearby configurations).

    Args:
      r_i, r_j: bond ends, (m, D), D = 2 or 3.
      w: kernel width (> 0).  cutoff: kernel cut-off in units of w (> 0).
      skin: extra reach (>= 0), in lattice spacings.
      subdivide: cells per reach n (int >= 1); 2 visits ~40 % fewer candidates than 1.
      max_cells: cap on the number of cells (default max(4096, 8 m)); sparse, spread-out
        bond sets get larger cells (still exact, just more candidates per point).

    Returns:
      :class:`BondCells`.  Memory n_cells x K int32.
    """
    check_positive("w", w)
    check_positive("cutoff", cutoff)
    if not (np.isfinite(skin) and skin >= 0.0):
        raise ValueError(f"skin must be >= 0, got {skin!r}")
    if not (isinstance(subdivide, int | np.integer) and subdivide >= 1):
        raise ValueError(f"subdivide must be an int >= 1, got {subdivide!r}")
    if not _is_concrete(r_i, r_j):
        raise ValueError("bond_cells needs concrete r_i, r_j (build it outside jit/grad)")
    r_i = np.asarray(r_i, dtype=float)
    r_j = np.asarray(r_j, dtype=float)
    if r_i.ndim != 2 or r_i.shape[1] not in (2, 3) or r_j.shape != r_i.shape:
        raise ValueError(f"r_i, r_j must both have shape (m, 2|3), got {r_i.shape}, {r_j.shape}")
    m, dim = r_i.shape
    radius = float(cutoff) * float(w) + float(skin)
    if m == 0:
        table = jnp.zeros((1, 0), dtype=jnp.int32)
        return BondCells(table, (0.0,) * dim, radius, (1,) * dim, radius, 0)
    mid = 0.5 * (r_i + r_j)
    half = 0.5 * np.linalg.norm(r_i - r_j, axis=1)
    reach = radius + float(half.max())
    size = reach / subdivide
    origin = mid.min(axis=0)
    extent = mid.max(axis=0) - origin
    max_cells = max(4096, 8 * m) if max_cells is None else int(max_cells)
    shape = np.floor(extent / size).astype(int) + 1
    while np.prod(shape) > max_cells:
        size *= 1.5
        shape = np.floor(extent / size).astype(int) + 1
    stencil = int(np.ceil(reach / size - 1e-12))
    table = _neighbour_table(mid, radius + half, origin, size, shape, stencil)
    return BondCells(
        table=jnp.asarray(table),
        origin=tuple(float(x) for x in origin),
        cell_size=float(size),
        shape=tuple(int(x) for x in shape),
        radius=radius,
        n_bonds=m,
    )


def _neighbour_table(mid, reach, origin, size, shape, stencil):
    """(n_cells, K) int32 table of candidate bonds per cell (NumPy), padded with m.

    Candidates of a cell: bonds with midpoint in the (2 stencil + 1)^D cells around it and
    within ``reach`` (per bond) of its box.
    """
    m, dim = mid.shape
    n_cells = int(np.prod(shape))
    coords = np.clip(np.floor((mid - origin) / size).astype(int), 0, shape - 1)
    cell_of_bond = np.ravel_multi_index(coords.T, shape)
    order = np.argsort(cell_of_bond, kind="stable")
    counts = np.bincount(cell_of_bond, minlength=n_cells)
    starts = np.cumsum(counts) - counts
    grid = np.stack(np.unravel_index(np.arange(n_cells), shape), axis=-1)
    box_lo = origin + grid * size  # (n_cells, D)
    fill = np.zeros(n_cells, dtype=np.int64)  # entries so far per cell
    rows, cols, vals = [], [], []
    for offset in itertools.product(range(-stencil, stencil + 1), repeat=dim):
        nb = grid + np.asarray(offset)
        ok = np.all((nb >= 0) & (nb < shape), axis=-1)
        cells = np.nonzero(ok)[0]
        nb_flat = np.ravel_multi_index(nb[ok].T, shape)
        cnt = counts[nb_flat]
        group = np.repeat(np.arange(cells.size), cnt)  # non-decreasing
        local = np.arange(group.size) - (np.cumsum(cnt) - cnt)[group]
        row = cells[group]
        bond = order[starts[nb_flat][group] + local]
        lo = box_lo[row]
        gap = np.maximum(np.maximum(lo - mid[bond], mid[bond] - (lo + size)), 0.0)
        keep = np.nonzero(np.einsum("ij,ij->i", gap, gap) <= reach[bond] ** 2)[0]
        row, group, bond = row[keep], group[keep], bond[keep]
        rank = np.arange(group.size) - np.searchsorted(group, group, side="left")
        rows.append(row)
        cols.append(fill[row] + rank)
        vals.append(bond)
        fill += np.bincount(row, minlength=n_cells)
    table = np.full((n_cells, max(int(fill.max(initial=0)), 1)), m, dtype=np.int32)
    table[np.concatenate(rows), np.concatenate(cols)] = np.concatenate(vals)
    return table


def _cell_index(points, origin, size, shape):
    """Flat (C-order) cell of each point, clipped to the grid; points (B, D) -> (B,)."""
    c = jnp.floor((points - jnp.asarray(origin, points.dtype)) / size).astype(jnp.int32)
    c = jnp.clip(c, 0, jnp.asarray(shape, jnp.int32) - 1)
    strides = np.cumprod((1,) + tuple(shape[:0:-1]))[::-1].astype(np.int32)
    return jnp.sum(c * jnp.asarray(strides), axis=-1)


# ----------------------------------------------------------------------------- engines


def _blocks(points, block):
    """Pad (n, D) points to a multiple of ``block`` and reshape to (n_blocks, block, D)."""
    n, dim = points.shape
    n_blocks = -(-n // block)
    pad = n_blocks * block - n
    padded = jnp.concatenate([points, jnp.broadcast_to(points[:1], (pad, dim))], axis=0)
    return padded.reshape(n_blocks, block, dim)


# The engines work on components ("structure of arrays"): bond data as (D, m) arrays and
# pair quantities as lists of D arrays of shape (B, m) or (B, K).  Reductions over a minor
# axis of size 2 or 3 are several times slower on the CPU.


def _full_block(bonds, pts, w, cutoff):
    """(B, D, D) stress at a block of points from every bond."""
    r_i_t, r_ij_t, mom_t = bonds  # (D, m), (D, m), (D*D, m)
    dim = pts.shape[-1]
    a = [pts[:, k : k + 1] - r_i_t[k][None, :] for k in range(dim)]
    b = [r_ij_t[k][None, :] for k in range(dim)]
    weight = segment_components(a, b, w, dim, cutoff)  # (B, m)
    return (weight @ mom_t.T).reshape(-1, dim, dim)


def _cells_block(bonds, pts, w, cutoff, table, origin, size, shape):
    """(B, D, D) stress at a block of points from the candidate bonds of their cells."""
    r_i_t, r_ij_t, f_t = bonds  # (D, m + 1) each, last column the zero dummy bond
    dim = pts.shape[-1]
    cand = table[_cell_index(pts, origin, size, shape)]  # (B, K)
    b = [r_ij_t[k][cand] for k in range(dim)]
    a = [pts[:, k : k + 1] - r_i_t[k][cand] for k in range(dim)]
    weight = segment_components(a, b, w, dim, cutoff)  # (B, K)
    wf = [weight * f_t[k][cand] for k in range(dim)]
    out = [jnp.sum(wf[i] * b[j], axis=1) for i in range(dim) for j in range(dim)]
    return jnp.stack(out, axis=-1).reshape(-1, dim, dim)


@functools.partial(jax.jit, static_argnames=("cutoff", "block"))
def _full_sum(points, r_i, r_ij, f_vec, w, cutoff, block):
    """Stress (n, D, D) at points (n, D) from every bond, ``block`` points at a time."""
    n, dim = points.shape
    moments = (f_vec[:, :, None] * r_ij[:, None, :]).reshape(-1, dim * dim)

    def step(bonds, pts):
        return bonds, _full_block(bonds, pts, w, cutoff)

    _, out = jax.lax.scan(step, (r_i.T, r_ij.T, moments.T), _blocks(points, block))
    return out.reshape(-1, dim, dim)[:n]


@functools.partial(jax.jit, static_argnames=("cutoff", "block", "origin", "size", "shape"))
def _cells_sum(points, r_i, r_ij, f_vec, w, table, cutoff, block, origin, size, shape):
    """Stress (n, D, D) at points (n, D) from the cell lists ``table`` (see BondCells)."""
    n, dim = points.shape
    zero = jnp.zeros((dim, 1), r_i.dtype)
    bonds = tuple(jnp.concatenate([x.T, zero], axis=1) for x in (r_i, r_ij, f_vec))

    def step(carry, pts):
        bonds, table = carry
        return carry, _cells_block(bonds, pts, w, cutoff, table, origin, size, shape)

    _, out = jax.lax.scan(step, (bonds, table), _blocks(points, block))
    return out.reshape(-1, dim, dim)[:n]


def stress_from_bonds(
    points,
    r_i,
    r_j,
    f_ij,
    w=1.0,
    cutoff=DEFAULT_CUTOFF,
    *,
    cells: BondCells | None = None,
    renormalise: bool = True,
    block_pairs: int = DEFAULT_BLOCK_PAIRS,
):
    r"""Coarse-grained stress at arbitrary points, positive in compression.

    sigma_ab(r) = sum_bonds f_{i/j,a} r_{ij,b} int_0^1 phi(r - r_i + s r_ij) ds.

    Args:
      points: evaluation points, (..., D), D = 2 (x, z) or 3 (x, y, z), lattice spacings.
      r_i, r_j: bond ends, (m, D); r_ij = r_i - r_j.
      f_ij: (m, D) force on i exerted by j, or (m,) scalar bond force positive in
        compression (f_{i/j} = f r_ij / |r_ij|).
      w: kernel width (> 0), lattice spacings (the paper uses w = d = 1).
      cutoff: kernel cut-off in units of w (> 0), or None for the exact full Gaussian.
        The default keeps the error below 1e-6 of the peak |sigma| (benchmark).
      cells: :func:`bond_cells` lists for the cut-off path.  Built here when omitted and
        r_i, r_j are concrete.  When they are traced (jit, or grad with respect to
        positions or w) and no cells are given, every bond is visited instead (same values,
        O(points x bonds), with a warning): build the cells outside and pass them.
      renormalise: divide the truncated kernel by its mass P(D/2, cutoff^2).
      block_pairs: point-bond pairs evaluated at once (memory bound; at least 8 points
        per block, so the full sum holds ~8 m pairs).

    Returns:
      sigma, shape (..., D, D), force / length^(D-1).  Differentiable (jax.grad, jacrev)
      with respect to points, positions, forces and w; NaN-free for coincident points and
      zero-length bonds.
    """
    r_i, r_j, f_ij, dim = _bond_arrays(r_i, r_j, f_ij)
    points = _points_array(points, dim)
    check_positive("w", w)
    if cutoff is not None:
        check_positive("cutoff", cutoff)
        cutoff = float(cutoff)
    if not (isinstance(block_pairs, int) and block_pairs > 0):
        raise ValueError(f"block_pairs must be a positive int, got {block_pairs!r}")
    lead = points.shape[:-1]
    flat = points.reshape(-1, dim)
    m, n = r_i.shape[0], flat.shape[0]
    dtype = jnp.result_type(flat.dtype, r_i.dtype, f_ij.dtype, jnp.float32)
    if m == 0 or n == 0:
        return jnp.zeros((*lead, dim, dim), dtype)
    flat, r_i, r_j = flat.astype(dtype), r_i.astype(dtype), r_j.astype(dtype)
    r_ij = r_i - r_j
    f_vec = bond_force_vectors(r_i, r_j, f_ij).astype(dtype)
    if cutoff is not None and cells is None:
        if _is_concrete(r_i, r_j, w):
            cells = bond_cells(r_i, r_j, w=w, cutoff=cutoff)
        else:
            warnings.warn(
                "stress_from_bonds: r_i/r_j or w are traced and no cells were given, so every "
                "bond is visited (O(points x bonds)); build cells = bond_cells(r_i, r_j, w, "
                "cutoff) outside the transformation and pass cells=cells.",
                stacklevel=2,
            )
    if cutoff is None or cells is None:
        block = min(n, max(_MIN_BLOCK_POINTS, block_pairs // m))
        sigma = _full_sum(flat, r_i, r_ij, f_vec, w, cutoff, block)
    else:
        _check_cells(cells, m, dim, cutoff, w)
        block = min(n, max(_MIN_BLOCK_POINTS, block_pairs // cells.candidates))
        sigma = _cells_sum(
            flat, r_i, r_ij, f_vec, w, cells.table, cutoff, block,
            cells.origin, cells.cell_size, cells.shape,
        )  # fmt: skip
    if cutoff is not None and renormalise:
        sigma = sigma / truncated_mass(cutoff, dim)
    if not _is_concrete(w):  # a traced width cannot be refused: NaN unless it is valid
        sigma = sigma * jnp.where(_check.valid(w, positive=True), 1.0, jnp.nan)
    return sigma.reshape(*lead, dim, dim)


def _check_cells(cells, m, dim, cutoff, w):
    if not isinstance(cells, BondCells):
        raise ValueError(f"cells must be a BondCells from bond_cells(), got {type(cells)}")
    if cells.n_bonds != m or len(cells.shape) != dim:
        raise ValueError(
            f"cells were built for {cells.n_bonds} bonds in {len(cells.shape)}D, "
            f"not {m} bonds in {dim}D"
        )
    if not isinstance(w, jax.core.Tracer) and cutoff * float(w) > cells.radius * (1 + 1e-12):
        raise ValueError(
            f"cells cover radius {cells.radius}, less than cutoff * w = {cutoff * float(w)}"
        )


# ------------------------------------------------------------------------------ points


def _count(name, n):
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise ValueError(f"{name} must be a positive int, got {n!r}")
    return int(n)


def line_points(start, stop, n):
    """n points evenly spaced from ``start`` to ``stop`` (both included), (n, D).

    >>> line_points([0.0, 1.0], [2.0, 1.0], 3).tolist()
    [[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]]
    """
    n = _count("n", n)
    start, stop = jnp.asarray(start, float), jnp.asarray(stop, float)
    if start.ndim != 1 or start.shape != stop.shape or start.shape[0] not in (2, 3):
        raise ValueError(f"start and stop must both have shape (2,) or (3,), got "
                         f"{start.shape}, {stop.shape}")  # fmt: skip
    t = np.linspace(0.0, 1.0, n)[:, None]
    return start + t * (stop - start)


def grid_points(xmin, xmax, zmin, zmax, nx, nz):
    """2D grid, (nz, nx, 2) with [..., 0] = x and [..., 1] = z (ready for contourf(x, z, s)).

    Bounds are concrete numbers (NumPy ``linspace``, so symmetric grids hit 0 exactly).

    >>> grid_points(0.0, 1.0, 0.0, 2.0, 2, 3)[:, :, 1].tolist()
    [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]
    """
    x = np.linspace(xmin, xmax, _count("nx", nx))
    z = np.linspace(zmin, zmax, _count("nz", nz))
    zz, xx = jnp.meshgrid(z, x, indexing="ij")
    return jnp.stack([xx, zz], axis=-1)


def grid_points_3d(xmin, xmax, ymin, ymax, zmin, zmax, nx, ny, nz):
    """3D grid, (nz, ny, nx, 3) with [..., 0] = x, [..., 1] = y, [..., 2] = z."""
    x = np.linspace(xmin, xmax, _count("nx", nx))
    y = np.linspace(ymin, ymax, _count("ny", ny))
    z = np.linspace(zmin, zmax, _count("nz", nz))
    zz, yy, xx = jnp.meshgrid(z, y, x, indexing="ij")
    return jnp.stack([xx, yy, zz], axis=-1)


def plane_points(xmin, xmax, ymin, ymax, z, nx, ny):
    """Horizontal plane at height z (3D floor maps), (ny, nx, 3)."""
    return grid_points_3d(xmin, xmax, ymin, ymax, z, z, nx, ny, 1)[0]
