"""Lattice geometry: particle positions and the bonds (springs) that join them.

Conventions (``docs/conventions.md``): lengths in lattice spacings ``d`` (default 1), the last
coordinate points up, row / layer 0 is the floor.

* Triangular ``width x layers``: particle ``p = r * width + i`` sits at
  ``x = (i + (r mod 2)/2) d``, ``z = r sqrt(3)/2 d``. Horizontal bonds (family 0, constant
  ``K1``) join neighbours in a row, oblique bonds (family 1, ``K2``) join neighbouring rows.
* Random network: a triangular lattice whose non-floor particles are moved by independent
  uniform numbers in ``[-a, a]`` (x and z); every pair closer than ``c_max`` is bonded; rest
  lengths are the perturbed distances, so the network starts stress-free. Family 0 for bonds
  within a row, 1 otherwise.
* Simple cubic ``nx x ny x layers``: ``p = (l * ny + j) * nx + i`` at ``(i, j, l) d``;
  nearest-neighbour bonds (family 0, ``k1``, length d) and face diagonals (family 1, ``k2``,
  length sqrt(2) d).

The layer of a bond is the lower row (layer) index of its two ends.

Lattices are immutable pytrees whose leaves are host (numpy) arrays: they describe the
structure, built once; the numbers that are differentiated (spring constants, displacements)
live elsewhere.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["Lattice", "triangular", "random_network", "cubic", "periodic", "minimum_image",
           "HORIZONTAL", "OBLIQUE", "NEAREST", "DIAGONAL", "block_layers", "cubic_blocks",
           "triangular_blocks", "pad_config"]

HORIZONTAL = 0  #: triangular family of in-row bonds (K1)
OBLIQUE = 1  #: triangular family of between-row bonds (K2)
NEAREST = 0  #: cubic family of nearest-neighbour bonds (k1)
DIAGONAL = 1  #: cubic family of face-diagonal bonds (k2)

SQRT3_2 = np.sqrt(3.0) / 2.0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Lattice:
    """Particles and bonds of a network.

    Attributes:
      positions: ``(N, D)`` reference positions in units of ``d``.
      row: ``(N,)`` row (2D) or layer (3D) index of each particle, 0 = floor.
      bonds: ``(B, 2)`` particle indices ``(i, j)`` of each bond.
      family: ``(B,)`` bond family (0 horizontal / nearest, 1 oblique / diagonal).
      bond_layer: ``(B,)`` layer of each bond (the lower row of its ends).
      rest_length: ``(B,)`` rest length of each spring, in ``d``.
      site: ``(N,)`` index of each particle's lattice site (``r * width + i``, or
        ``(l * ny + j) * nx + i``); equals ``arange(N)`` unless particles were dropped.
      kind: ``"triangular"``, ``"random"`` or ``"cubic"``.
      shape: ``(width, layers)`` or ``(nx, ny, layers)``.
      spacing: the lattice spacing ``d``.
      blocks: stencil blocks (regular lattices with every site present; see
        :func:`triangular_blocks`), ``()`` otherwise.
      load_site, bond_factor: networks only (see :mod:`jaxlattice.network._import`).
      mass: ``(N,)`` particle masses (networks from files with masses), or None: every
        particle has mass 1. Gravity pulls on particle i with ``gravity * mass[i]``.
    """

    positions: np.ndarray
    row: np.ndarray
    bonds: np.ndarray
    family: np.ndarray
    bond_layer: np.ndarray
    rest_length: np.ndarray
    site: np.ndarray
    kind: str = dataclasses.field(metadata=dict(static=True), default="triangular")
    shape: tuple = dataclasses.field(metadata=dict(static=True), default=())
    spacing: float = dataclasses.field(metadata=dict(static=True), default=1.0)
    blocks: tuple = dataclasses.field(metadata=dict(static=True), default=())
    #: networks (kind "network"): the site of the loaded particle, and relative spring
    #: constants per bond (mean 1; None: all equal)
    load_site: int = dataclasses.field(metadata=dict(static=True), default=-1)
    bond_factor: np.ndarray | None = None
    mass: np.ndarray | None = None
    #: networks: bonds that stand for contacts with a plane wall (no stress stiffness), or
    #: None
    plane: np.ndarray | None = None
    #: networks from files: the file's particle ids (for messages), or None
    ids: np.ndarray | None = None
    #: periodic lattices: the period along each axis (0.0: not periodic), in d; bond
    #: vectors are minimum images. ``()``: no periodic axis
    period: tuple = dataclasses.field(metadata=dict(static=True), default=())
    #: frictional networks: tangential / normal constant of each bond ``(B,)``, the
    #: reference tangential force on each bond's first particle ``(B, D)`` (or None: zero)
    #: and the particles' radii ``(N,)`` (the lever arms); None: frictionless
    tangential_ratio: np.ndarray | None = None
    tangential_force: np.ndarray | None = None
    radii: np.ndarray | None = None
    #: frictional networks: the Coulomb coefficient of each contact at the Coulomb limit
    #: ``(B,)`` (0: not at the limit), or None
    slide: np.ndarray | None = None
    #: frictional networks: ``d ln|T| / d delta`` of each contact's tangential force
    #: ``(B,)`` (``NetworkData.tangential_growth``), or None (0)
    growth: np.ndarray | None = None

    @property
    def dim(self) -> int:
        """Spatial dimension D (2 or 3)."""
        return int(self.positions.shape[1])

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_bonds(self) -> int:
        return int(self.bonds.shape[0])

    @property
    def layers(self) -> int:
        return int(self.shape[-1])

    @property
    def height(self) -> float:
        """Slab height h: vertical distance from the floor row to the top row, in ``d`` (a
        network: from the floor particles' mean height to the loaded particle)."""
        if self.kind == "network":
            z = self.positions[:, -1]
            return float(z[self.load_index] - z[self.row == 0].mean())
        if self.kind == "cubic":
            return (self.layers - 1) * self.spacing
        return (self.layers - 1) * SQRT3_2 * self.spacing

    @property
    def floor_index(self) -> np.ndarray:
        """Indices of the floor (row 0) particles, in increasing x (then y)."""
        return np.flatnonzero(self.row == 0)

    @property
    def top_index(self) -> np.ndarray:
        return np.flatnonzero(self.row == self.layers - 1)

    @property
    def load_index(self) -> int:
        """The loaded particle: the middle of the top layer (``docs/conventions.md``); for a
        network, the particle chosen when it was made."""
        if self.kind == "network":
            site = self.load_site
        elif self.kind == "cubic":
            nx, ny, nl = self.shape
            site = ((nl - 1) * ny + ny // 2) * nx + nx // 2
        else:
            width, layers = self.shape
            site = (layers - 1) * width + width // 2
        hit = np.flatnonzero(self.site == site)
        if len(hit) != 1:
            raise ValueError("the loaded particle (middle of the top layer) was dropped")
        return int(hit[0])

    @property
    def column(self) -> np.ndarray:
        """``(N,)`` index i of each particle within its row (x index for cubic)."""
        return self.site % self.shape[0]

    def bond_vectors(self) -> np.ndarray:
        """Reference bond vectors ``r_ij = r_i - r_j``, shape ``(B, D)`` (the minimum image
        across a periodic side)."""
        v = self.positions[self.bonds[:, 0]] - self.positions[self.bonds[:, 1]]
        return minimum_image(v, self.period)


def minimum_image(v: np.ndarray, period: tuple) -> np.ndarray:
    """Vectors ``v (..., D)`` wrapped into ``[-L/2, L/2)`` along each periodic axis (period
    ``L > 0``; ``()`` or 0: not periodic)."""
    if not period:
        return v
    v = np.array(v, np.float64)
    for ax, L in enumerate(period):
        if L > 0:
            v[..., ax] -= L * np.round(v[..., ax] / L)
    return v


def periodic_tree(pos: np.ndarray, period: tuple, reach: float):
    """A ``scipy.spatial.cKDTree`` of ``pos (N, D)`` that measures distances by minimum image
    along each axis of positive ``period``: a box periodic in every axis, the free ones far
    larger than the positions' span plus ``reach`` (the largest distance to be queried)."""
    from scipy.spatial import cKDTree

    per = np.asarray(period, np.float64) > 0
    span = pos.max(axis=0) - pos.min(axis=0) + 4 * reach + 1.0
    box = np.where(per, np.asarray(period, np.float64), span)
    return cKDTree(np.mod(pos - np.where(per, 0.0, pos.min(axis=0) - reach), box), boxsize=box)


def periodic(lattice: Lattice, cutoff: float | None = None) -> Lattice:
    """The lattice made periodic along x (and y in 3D), the period its width (depth) in
    lattice spacings: its bonds found again by minimum image, so that the bonds across the
    side join the first and last columns. Regular lattices keep their families (triangular:
    horizontal = same row; cubic: nearest = distance d, diagonal = sqrt 2 d); the random
    network joins every pair closer than ``cutoff`` d (its own), rest lengths the minimum-image
    distances (stress-free). A periodic lattice has no stencil form (bond-list evaluation;
    the geometric multigrid gives way to the algebraic one).

    Example:
      >>> lat = periodic(triangular(8, 3))
      >>> lat.n_bonds, lat.period            # 3 rows x 8 horizontal + 2 x 16 oblique
      (56, (8.0, 0.0))
    """

    if lattice.kind not in ("triangular", "random", "cubic"):
        raise ValueError(f"periodic: a built-in lattice (triangular, random, cubic), got "
                         f"{lattice.kind!r}")
    d = lattice.spacing
    D = lattice.dim
    nper = 2 if D == 3 else 1
    period = tuple(float(n) * d for n in lattice.shape[:nper]) + (0.0,) * (D - nper)
    if min(lattice.shape[:nper]) < 3:
        raise ValueError(f"a periodic lattice needs at least 3 particles per row along each "
                         f"periodic axis (no bond may meet its own image), got shape "
                         f"{lattice.shape}")
    pos = lattice.positions
    reach = {"triangular": 1.0, "cubic": np.sqrt(2.0)}.get(lattice.kind, cutoff) * d
    if reach is None:
        raise ValueError("periodic(random network): give its cutoff (c_max, in d)")
    tol = 1e-9 * d
    pairs = np.array(sorted(periodic_tree(pos, period, reach + tol).query_pairs(reach + tol)),
                     np.int64).reshape(-1, 2)
    vec = minimum_image(pos[pairs[:, 0]] - pos[pairs[:, 1]], period)
    length = np.linalg.norm(vec, axis=1)
    row = lattice.row
    if lattice.kind == "triangular":
        family = np.where(np.abs(vec[:, -1]) < tol, HORIZONTAL, OBLIQUE)
    elif lattice.kind == "cubic":
        family = np.where(length < d * (1 + 1e-6), NEAREST, DIAGONAL)
    else:
        family = np.where(row[pairs[:, 0]] == row[pairs[:, 1]], HORIZONTAL, OBLIQUE)
    return dataclasses.replace(
        lattice, bonds=pairs.astype(np.int32), family=np.asarray(family, np.int8),
        bond_layer=np.minimum(row[pairs[:, 0]], row[pairs[:, 1]]).astype(np.int32),
        rest_length=length, blocks=(), period=period)


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_spacing(spacing) -> float:
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing <= 0:
        raise ValueError(f"spacing must be a finite positive length, got {spacing}")
    return spacing


def _sl(a):
    return slice(*a)


def triangular_blocks(width: int, layers: int) -> tuple:
    """Stencil blocks of the triangular lattice: each block is ``(family, ends_i, ends_j)``
    with ``ends`` = ((start, stop, step) for rows, (start, stop, step) for columns) into the
    ``(layers, width)`` site grid; the bond list is the concatenation of the blocks, so bond
    vectors can be formed by shifted array slices instead of gathers."""
    L, W = layers, width
    return (
        (HORIZONTAL, ((0, L, 1), (0, W - 1, 1)), ((0, L, 1), (1, W, 1))),
        (OBLIQUE, ((0, L - 1, 1), (0, W, 1)), ((1, L, 1), (0, W, 1))),
        (OBLIQUE, ((0, L - 1, 2), (1, W, 1)), ((1, L, 2), (0, W - 1, 1))),  # even r: i+1 - i
        (OBLIQUE, ((1, L - 1, 2), (0, W - 1, 1)), ((2, L, 2), (1, W, 1))),  # odd r: i - i+1
    )


def cubic_blocks(nx: int, ny: int, layers: int) -> tuple:
    """Stencil blocks of the simple cubic lattice on the ``(layers, ny, nx)`` site grid."""
    def sl(d, n):
        return ((0, n - d, 1), (d, n, 1)) if d >= 0 else ((-d, n, 1), (0, n + d, 1))

    out = []
    nearest = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    diagonal = [(1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1)]
    for fam, steps in ((NEAREST, nearest), (DIAGONAL, diagonal)):
        for dx, dy, dz in steps:
            (ax, bx), (ay, by), (az, bz) = sl(dx, nx), sl(dy, ny), sl(dz, layers)
            out.append((fam, (az, ay, ax), (bz, by, bx)))
    return tuple(out)


def block_layers(ends_i: tuple, ends_j: tuple) -> np.ndarray:
    """Layer (lower row) of each row of bonds of a stencil block, from its ends."""
    return np.minimum(np.arange(*ends_i[0]), np.arange(*ends_j[0]))


def _bonds_from_blocks(grid_shape, blocks) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(int(np.prod(grid_shape))).reshape(grid_shape)
    bonds, family = [], []
    for fam, ea, eb in blocks:
        a = idx[tuple(_sl(t) for t in ea)].ravel()
        b = idx[tuple(_sl(t) for t in eb)].ravel()
        bonds.append(np.stack([a, b], axis=1))
        family.append(np.full(len(a), fam))
    return np.concatenate(bonds).astype(np.int32), np.concatenate(family).astype(np.int8)


def _triangular_sites(width: int, layers: int, spacing: float):
    r, i = np.divmod(np.arange(width * layers), width)
    pos = np.stack([(i + (r % 2) / 2.0) * spacing, r * SQRT3_2 * spacing], axis=1)
    return pos.astype(np.float64), r.astype(np.int32)


def _finish(pos, row, bonds, family, kind, shape, spacing, rest=None, blocks=()) -> Lattice:
    bonds = np.asarray(bonds, np.int32)
    bond_layer = np.minimum(row[bonds[:, 0]], row[bonds[:, 1]]).astype(np.int32)
    if rest is None:
        rest = np.linalg.norm(pos[bonds[:, 0]] - pos[bonds[:, 1]], axis=1)
    return Lattice(positions=pos, row=row, bonds=bonds, family=np.asarray(family, np.int8),
                   bond_layer=bond_layer, rest_length=np.asarray(rest, np.float64),
                   site=np.arange(len(pos), dtype=np.int64),
                   kind=kind, shape=tuple(shape), spacing=spacing, blocks=blocks)


def triangular(width: int, layers: int, spacing: float = 1.0) -> Lattice:
    """The 2D triangular lattice (``docs/conventions.md``): ``width`` particles per row,
    ``layers`` rows.

    Example:
      >>> lat = triangular(41, 15)
      >>> lat.n_particles, lat.n_bonds
      (615, 1734)
    """
    width = _check_int("width", width, 1)
    layers = _check_int("layers", layers, 2)
    spacing = _check_spacing(spacing)
    pos, row = _triangular_sites(width, layers, spacing)
    blocks = triangular_blocks(width, layers)
    bonds, family = _bonds_from_blocks((layers, width), blocks)
    return _finish(pos, row, bonds, family, "triangular", (width, layers), spacing,
                   blocks=blocks)


def random_network(width: int, layers: int, amplitude: float = 0.25, cutoff: float = 1.2,
                   seed: int = 0, spacing: float = 1.0) -> Lattice:
    """A randomly perturbed triangular network (the paper's Fig. 5 system).

    Every non-floor particle is displaced by independent uniform numbers in
    ``[-amplitude, amplitude] d`` in x and z; every pair closer than ``cutoff d`` is joined by
    a spring whose rest length is its (perturbed) length, so the network is stress-free.

    Args:
      amplitude: perturbation amplitude ``a`` in ``d``, ``0 <= a < 0.5`` (larger lets
        particles overlap or swap).
      cutoff: ``c_max`` in ``d``, ``> 0``.
      seed: seed of ``numpy.random.default_rng``; the same seed gives the same network.
    """
    from scipy.spatial import cKDTree

    width = _check_int("width", width, 1)
    layers = _check_int("layers", layers, 2)
    spacing = _check_spacing(spacing)
    amplitude = float(amplitude)
    if not np.isfinite(amplitude) or not 0.0 <= amplitude < 0.5:
        raise ValueError(f"amplitude must be in [0, 0.5) lattice spacings (larger lets "
                         f"particles overlap), got {amplitude}")
    cutoff = float(cutoff)
    if not np.isfinite(cutoff) or cutoff <= 0:
        raise ValueError(f"cutoff (c_max) must be a positive length in d, got {cutoff}")
    pos, row = _triangular_sites(width, layers, spacing)
    rng = np.random.default_rng(seed)
    delta = rng.uniform(-amplitude, amplitude, size=pos.shape) * spacing
    delta[row == 0] = 0.0
    pos = pos + delta
    pairs = np.array(sorted(cKDTree(pos).query_pairs(cutoff * spacing)), dtype=np.int64)
    pairs = pairs.reshape(-1, 2)
    lengths = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    if len(lengths) and lengths.min() < 0.05 * spacing:
        raise ValueError(f"amplitude {amplitude} makes particles overlap (closest pair "
                         f"{lengths.min():.3g} d apart); use a smaller amplitude or another seed")
    family = np.where(row[pairs[:, 0]] == row[pairs[:, 1]], HORIZONTAL, OBLIQUE)
    return _finish(pos, row, pairs, family, "random", (width, layers), spacing, rest=lengths)


def cubic(nx: int, ny: int, layers: int, spacing: float = 1.0) -> Lattice:
    """The 3D simple cubic lattice with nearest (k1) and face-diagonal (k2) springs.

    ``k1 = k2`` is macroscopically isotropic (Kittel): lambda = mu = k / d.
    """
    nx = _check_int("width (nx)", nx, 1)
    ny = _check_int("depth (ny)", ny, 1)
    layers = _check_int("layers", layers, 2)
    spacing = _check_spacing(spacing)
    l, j, i = np.meshgrid(np.arange(layers), np.arange(ny), np.arange(nx), indexing="ij")
    pos = (np.stack([i.ravel(), j.ravel(), l.ravel()], axis=1) * spacing).astype(np.float64)
    row = l.ravel().astype(np.int32)
    blocks = cubic_blocks(nx, ny, layers)
    bonds, family = _bonds_from_blocks((layers, ny, nx), blocks)
    return _finish(pos, row, bonds, family, "cubic", (nx, ny, layers), spacing, blocks=blocks)


def pad_config(ends: tuple, grid: tuple) -> list:
    """``lax.pad`` widths that put a stencil block's values on its end sites of the grid."""
    cfg = []
    for (a, b, step), n in zip(ends, grid, strict=True):
        last = a + (len(range(a, b, step)) - 1) * step
        cfg.append((a, n - 1 - last, step - 1))
    return cfg
