r"""Stress fields, floor-stress profiles and force distributions of an equilibrium.

The lattice-level layer on top of the array engine :mod:`jaxlattice.fields._coarse_grain`.
Conventions (docs/conventions.md): lengths in lattice spacings d, forces in units of the
load, stress **positive in compression**, the last axis points up, profiles against
``x - x_load``, depth counted down from the top layer in layers.

Stress
------
:func:`stress` is the Glasser--Goldhirsch stress of the bonds of an equilibrium (reference
positions and linearised forces for a linear scene, deformed positions otherwise, as
:meth:`Equilibrium.bond_geometry` gives them).  Only bond forces enter: the floor, walls,
load and gravity are external forces, so within ~2 w of the floor or a free surface the
kernel reaches into empty space and the field is biased low (see *Floor profiles*).

The cut-off path needs the bond cell lists (:func:`bond_cells_for`), built once per
geometry and cached: for a linear scene they depend on the scene only, so they are built
from the scene's reference positions even when the equilibrium itself is traced (inside
``jit`` / ``vmap`` / ``grad``).  For a nonlinear scene under a transformation pass
``cells=bond_cells_for(eq_concrete, w, skin=...)`` or the full sum (a warning) is used.

Floor profiles (the two routes of docs/conventions.md)
------------------------------------------------------
1. :func:`jaxlattice.floor_profile`: the floor reactions smeared with the 1D (2D:
   2D) Gaussian; integrates *exactly* to the total vertical reaction.
2. :func:`bulk_floor_profile`: the bulk sigma_zz at the floor row (``height`` above it).
   Exact sum rule (force balance of the part of the network above a horizontal cut)::

       int sigma_zz(x, z) dx = int phi_1(z - z') F(z') dz' = m(z) sum R_z   (dx dy in 3D)

   with F(z') the vertical force through the cut at z' (:func:`vertical_force_through_cut`:
   load plus the weight of the free particles above z'; zero below the floor row).  Without
   gravity m(z) = [erf((z - z_0)/w) - erf((z - z_0 - h)/w)] / 2 (:func:`kernel_mass_inside`):
   at the floor row the floor cuts off half the kernel (m = 1/2), at z_0 + 2 w m = 0.998.
   This is the bias zone.  By default the bulk route is normalised by m, so it integrates to
   the same total as the reactions; what is left between the routes is the vertical
   variation of sigma_zz over the kernel (~0.45 w / h) and the lattice discreteness (~1 % at
   w = d); the measured table is in :func:`bulk_floor_profile`, the bound in
   :func:`bulk_floor_bound`.

With gravity the response to the load is the loaded minus the unloaded equilibrium:
:func:`response` builds it as an Equilibrium that every function here accepts.

Force distributions
-------------------
:func:`force_distribution`: |f| against the x of the bond midpoint (minus x_load) for the
bonds of a layer at a given depth (docs/conventions.md: a bond's layer is its lower row,
depth = top row - layer), the paper's Figs. 3 and 4.  :func:`force_statistics`: the distribution of
|f| / <|f|>, histogram and moments.  :func:`chain_lengths`: lengths of force chains (defined
there).

Example
-------
>>> import numpy as np, jaxlattice as jl
>>> from jaxlattice import fields
>>> eq = jl.solve("paper-fig1", method="linear")
>>> s = fields.stress(eq, np.array([[20.0, 6.0]]), w=1.0)
>>> s.shape
(1, 2, 2)
>>> bool(s[0, 1, 1] > 0)                                   # compressive under the load
True
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erf

from .. import _check
from ._coarse_grain import DEFAULT_CUTOFF, BondCells, bond_cells, stress_from_bonds
from ._profiles import floor_profile

__all__ = [
    "ChainStatistics",
    "FloorProfile",
    "ForceProfile",
    "ForceStatistics",
    "bond_cells_for",
    "bond_rows",
    "bulk_floor_bound",
    "bulk_floor_profile",
    "chain_lengths",
    "floor_height",
    "floor_map",
    "floor_profiles",
    "force_distribution",
    "force_statistics",
    "host_model",
    "load_xy",
    "kernel_mass_inside",
    "response",
    "scaled",
    "stress",
    "vertical_force_through_cut",
]


# ----------------------------------------------------------------------------- helpers


def _is_concrete(*arrays) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(arrays))


def _lattice(eq):
    """The (post-drop) lattice of an equilibrium's scene (cached by build_model)."""
    from ..network import build_model

    return build_model(eq.scene)[1]


def host_model(eq):
    """The equilibrium's model with concrete (host) arrays: its own when concrete, else the
    scene's (the structure arrays depend on the scene only; under ``jit`` they are traced)."""
    if _is_concrete(eq.model.positions, eq.model.bond_i, eq.model.load_position):
        return eq.model
    from ..network import build_model

    return build_model(eq.scene)[0]


def floor_height(eq) -> float:
    """Mean height of the floor particles (reference positions), in d."""
    m = host_model(eq)
    return float(np.asarray(m.positions)[np.asarray(m.floor_index), -1].mean())


def load_xy(eq) -> np.ndarray:
    """Horizontal coordinates of the load, (D - 1,)."""
    return np.asarray(host_model(eq).load_position, float)[:-1]


def bond_rows(eq) -> tuple[np.ndarray, np.ndarray]:
    """``(row_i, row_j)`` row (layer) index of the two ends of every bond, (B,) each."""
    row = np.asarray(_lattice(eq).row)
    if row.shape[0] != eq.model.positions.shape[0]:  # pragma: no cover - defensive
        raise ValueError("the scene's lattice does not match the equilibrium's particles")
    return row[np.asarray(eq.model.bond_i)], row[np.asarray(eq.model.bond_j)]


def scaled(eq, x, sigma):
    """Dimensionless profile: ``(x / h, h^(D-1) sigma)`` (``x`` relative to the load)."""
    h = eq.height
    return np.asarray(x) / h, h ** (eq.model.dim - 1) * np.asarray(sigma)


def response(loaded, unloaded):
    """The response to the load: an :class:`Equilibrium` like ``loaded`` whose bond forces,
    floor reactions, displacements and energy are loaded minus unloaded.

    With gravity (docs/conventions.md) the response is the loaded solution minus the
    unloaded one (the same scene with ``force = 0``).  Bond extensions stay those of
    ``loaded``, so :attr:`bond_open` marks the bonds open under load.  Every function of
    this module (and :func:`jaxlattice.plot.force_chains`) accepts the result.  For a linear
    scene the geometry is the same in both states and ``stress(response(a, b)) = stress(a)
    - stress(b)`` exactly; for a nonlinear one the loaded geometry is used (an approximation
    of second order in the response).
    """
    if np.asarray(loaded.bond_force).shape != np.asarray(unloaded.bond_force).shape or (
        np.asarray(loaded.floor_x).shape != np.asarray(unloaded.floor_x).shape
    ):
        raise ValueError("loaded and unloaded equilibria must share the lattice")
    tangential = loaded.tangential_force
    if tangential is not None:  # a frictional network's tangential contact forces
        tangential = tangential - unloaded.tangential_force
    return dataclasses.replace(
        loaded,
        tangential_force=tangential,
        bond_force=loaded.bond_force - unloaded.bond_force,
        floor_reaction=loaded.floor_reaction - unloaded.floor_reaction,
        displacement=loaded.displacement - unloaded.displacement,
        energy=loaded.energy - unloaded.energy,
    )


# ------------------------------------------------------------------------------ stress

_CELLS: collections.OrderedDict = collections.OrderedDict()
_CELLS_MAX = 32


def _geometry_key(r_i, r_j) -> str:
    h = hashlib.blake2b(digest_size=16)
    for a in (r_i, r_j):
        a = np.ascontiguousarray(np.asarray(a, np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _reference_ends(eq):
    """Bond ends at the reference positions (host arrays; from the scene when traced)."""
    m = host_model(eq)
    pos = np.asarray(m.positions, float)
    return pos[np.asarray(m.bond_i)], pos[np.asarray(m.bond_j)]


def bond_cells_for(eq, w=1.0, cutoff=DEFAULT_CUTOFF, *, skin=0.0) -> BondCells:
    """Cell lists of an equilibrium's bonds for :func:`stress` (cached per geometry).

    For a linear scene they are built from the reference positions (available from the
    scene even under ``jit``); otherwise from the deformed positions, which must then be
    concrete.  ``skin`` > 0 keeps the lists valid while bond ends move less than skin / 2
    (reuse for nearby nonlinear configurations).
    """
    if eq.model.linear:
        r_i, r_j = _reference_ends(eq)
    else:
        r_i, r_j, _ = eq.bond_geometry()
        if not _is_concrete(r_i, r_j):
            raise ValueError(
                "bond_cells_for: a nonlinear scene's deformed positions are traced here; "
                "build the cells outside the transformation (with a skin) and pass them"
            )
        r_i, r_j = np.asarray(r_i, float), np.asarray(r_j, float)
    key = (_geometry_key(r_i, r_j), float(w), float(cutoff), float(skin))
    if key in _CELLS:
        _CELLS.move_to_end(key)
        return _CELLS[key]
    cells = bond_cells(r_i, r_j, w=w, cutoff=cutoff, skin=skin)
    _CELLS[key] = cells
    while len(_CELLS) > _CELLS_MAX:
        _CELLS.popitem(last=False)
    return cells


def stress(eq, points, w=1.0, cutoff=DEFAULT_CUTOFF, *, cells: BondCells | None = None,
           renormalise: bool = True, frame: str = "absolute"):
    r"""Coarse-grained (Glasser--Goldhirsch) stress of an equilibrium, compression positive.

    sigma_ab(r) = sum_bonds f_{i/j,a} r_{ij,b} int_0^1 phi(r - r_i + s r_ij) ds with the
    bond geometry of :meth:`Equilibrium.bond_geometry` (see the module docstring).

    Args:
      eq: an :class:`~jaxlattice.Equilibrium` (or :func:`response`).
      points: ``(..., D)`` positions (x, z) or (x, y, z), in d: absolute by default (the
        load is at ``eq.load_position``, the floor row at height 0).
      w: kernel width in d (the paper: w = d).
      cutoff: kernel cut-off in units of w (default: error < 1e-8 of the peak; see
        :data:`jaxlattice.fields.DEFAULT_CUTOFF`), or None for the exact full sum.
      cells: cell lists (:func:`bond_cells_for`); built and cached when omitted.  Under a
        transformation of a nonlinear scene, or with a traced ``w``, pass them (or the
        full sum over all bonds is used, with a warning).
      renormalise: see :func:`jaxlattice.fields.stress_from_bonds`.
      frame: ``"absolute"`` (default) or ``"load"``: ``points`` relative to the load
        position, the frame of ``eq.floor_x`` and :func:`jaxlattice.floor_profile` (so
        ``(0, -h)`` is on the floor under the load).

    Returns:
      ``(..., D, D)`` stress (force / length in 2D, force / area in 3D); for a batched
      result (:func:`jaxlattice.sweep`) ``(batch..., ..., D, D)``, one entry at a time.
      Works under ``jit`` and ``vmap`` (over points or over batched equilibria) and is
      differentiable with respect to the bond forces (so, through
      :func:`jaxlattice.equilibrium`, the spring parameters) and the positions (full sum
      when positions are traced).

    Example:
      >>> import jaxlattice as jl
      >>> eq = jl.solve("paper-fig1")
      >>> s = jl.stress(eq, [[0.0, -7.0]], frame="load")  # mid-depth under the load
      >>> s.shape, bool(s[0, 1, 1] > 0)                    # sigma_zz compressive
      ((1, 2, 2), True)
    """
    _check.choice("stress(frame=...)", frame, ("absolute", "load"))
    batch = np.shape(eq.status_code)
    if batch and not _check.is_traced(eq.status_code):
        # a sweep's result: one lattice, many parameter sets; each entry on its own (its
        # own cell lists for a nonlinear scene), stacked
        return jnp.stack([stress(eq[i], points, w, cutoff, cells=cells,
                                 renormalise=renormalise, frame=frame)
                          for i in np.ndindex(*batch)]
                         ).reshape(batch + jnp.shape(points)[:-1] + jnp.shape(points)[-1:] * 2)
    if frame == "load":
        points = jnp.asarray(points) + jnp.asarray(eq.load_position)
    if _is_concrete(w):
        w = float(_check.array("w (kernel width)", w, shape=(), positive=True))
    r_i, r_j, f_ij = eq.bond_geometry()
    if cutoff is not None and cells is None:
        traced_w = not _is_concrete(w)
        if not traced_w and (eq.model.linear or _is_concrete(r_i, r_j)):
            cells = bond_cells_for(eq, w, cutoff)
    return stress_from_bonds(points, r_i, r_j, f_ij, w=w, cutoff=cutoff, cells=cells,
                             renormalise=renormalise)


# ------------------------------------------------------------------------ floor profiles


def _bond_vertical(eq):
    """Per bond: lower and upper end height and the upward force on the upper end
    (f |dz| / L, compression positive), from :meth:`Equilibrium.bond_geometry`."""
    r_i, r_j, f_ij = eq.bond_geometry()
    zi, zj = r_i[:, -1], r_j[:, -1]
    up = jnp.where(zi >= zj, f_ij[:, -1], -f_ij[:, -1])  # force on the upper end, z part
    return jnp.minimum(zi, zj), jnp.maximum(zi, zj), up


def vertical_force_through_cut(eq, z):
    """F(z): the vertical force the bonds carry through the horizontal plane at height z
    (absolute, d): the sum over the bonds that cross it of the upward force on their upper
    end.  Force balance of the part above the plane makes it the load plus the weight of
    the free particles above z (tested); it is zero below the floor row.  ``z`` any shape.
    """
    lo, hi, up = _bond_vertical(eq)
    z = jnp.asarray(z, lo.dtype)[..., None]
    return jnp.sum(jnp.where((lo < z) & (z < hi), up, 0.0), axis=-1)


def kernel_mass_inside(eq, z, w=1.0):
    """m(z) = int phi_1(z - z') F(z') dz' / sum R_z: the share of the total floor reaction
    that the bulk sigma_zz at height z (absolute) integrates to over x (over x, y in 3D).

    Exact sum rule: ``int sigma_zz(x, z) dx = m(z) sum R_z`` (each bond contributes
    f_z r_z int_0^1 phi_1(z - z_i + s z_ij) ds = f_up int_{z_lo}^{z_hi} phi_1(z - z') dz').
    Without gravity F = load through the slab and
    m(z) = [erf((z - z_0)/w) - erf((z - z_load)/w)] / 2; m(z_0) = 1/2 (the floor cuts half
    of the kernel), m(z_0 + 2 w) = 0.998.  ``z`` any shape; differentiable.
    """
    lo, hi, up = _bond_vertical(eq)
    z = jnp.asarray(z, lo.dtype)[..., None]
    # int_lo^hi phi_1(z - z') dz' = [erf((z - lo)/w) - erf((z - hi)/w)] / 2
    seg = 0.5 * (erf((z - lo) / w) - erf((z - hi) / w))
    return jnp.sum(seg * up, axis=-1) / jnp.sum(eq.floor_reaction_z)


def bulk_floor_profile(eq, x, w=1.0, height=None, *, normalise=True,
                       cutoff=DEFAULT_CUTOFF):
    r"""Floor-stress profile from the bulk: coarse-grained sigma_zz at ``z_0 + height``.

    Args:
      eq: equilibrium (or :func:`response`).
      x: ``(n,)`` positions x - x_load (2D) or ``(n, 2)`` (x - x_load, y - y_load) (3D), d.
      w: kernel width (d).
      height: height above the floor row z_0, in d (default 0: the kernel centred on the
        floor row, so it averages sigma_zz over the first ~w above the floor).
      normalise: divide by the kernel mass inside the material, :func:`kernel_mass_inside`
        (1/2 at the floor row; 0.998 at 2 w): the floor cuts the kernel, and the raw bulk
        profile integrates to m(z) sum R_z only.  With it the profile integrates to the
        total floor reaction, like the smeared reactions.  ``False``: the raw bulk stress.
      cutoff: kernel cut-off (units of w).

    Returns:
      ``(n,)`` compressive sigma_zz (NumPy-compatible JAX array).

    Agreement with the smeared reactions (:func:`jaxlattice.floor_profile`), measured on
    harmonic triangular lattices width ~3 x layers (rough floor, unit load; max difference
    over x relative to the reaction peak; see :func:`bulk_floor_bound`):

    ==========  ======  =================  =====================  ==================
    layers      h / d   default, w = d     default, w = 2 d       raw at z_0 + 2 w
    ==========  ======  =================  =====================  ==================
    8           6.1     0.072              0.133                  0.30 (w = d)
    15          12.1    0.037              0.071                  0.13
    29          24.2    0.019              0.037                  0.064
    57          48.5    0.014              0.019                  0.038
    ==========  ======  =================  =====================  ==================

    The default (normalised, at the floor row) differs by ~0.45 w / h, the vertical
    variation of sigma_zz over the ~0.56 w the cut kernel averages, plus ~1 % lattice
    discreteness at w = d (~10 % at w = d/2, where the kernel resolves single bonds).  Out
    of the bias zone (height >= 2 w) the kernel is whole but sigma_zz has changed with
    height: the raw difference is ~0.8 height / h.  Both vanish for w, height << h.  A
    frictionless floor agrees better (paper-fig1 geometry: 0.010 at w = d, 0.024 at 2 d).
    The random network (paper-fig5, h = 12.3) adds disorder: 0.17 at w = d, 0.10 at 2 d;
    the one-sided response of paper-fig2: 0.062 at w = d, 0.11 at 2 d.  In 3D (simple
    cubic) the difference is ~0.9 w / h (11 x 11 x 5: 0.23 at w = d; 31 x 31 x 11: 0.088).
    """
    dim = eq.model.dim
    height = 0.0 if height is None else float(height)
    x = np.asarray(x, float)
    if dim == 2:
        if x.ndim != 1:
            raise ValueError(f"x must have shape (n,) in 2D, got {x.shape}")
        xy = x[:, None] + load_xy(eq)
    else:
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"x must have shape (n, 2) in 3D, got {x.shape}")
        xy = x + load_xy(eq)
    z = floor_height(eq) + height
    pts = np.concatenate([xy, np.full((xy.shape[0], 1), z)], axis=1)
    szz = stress(eq, pts, w=w, cutoff=cutoff)[:, -1, -1]
    if normalise:
        szz = szz / kernel_mass_inside(eq, z, w)
    return szz


def bulk_floor_bound(w, h, dim: int = 2) -> float:
    """Documented bound on max |bulk - reactions| / max(reactions) for the default
    :func:`bulk_floor_profile` of a regular harmonic lattice with w >= d:
    0.5 w/h + 0.015 in 2D (measured 0.45 w/h + ~0.01 lattice discreteness at w = d) and
    1.0 w/h + 0.015 in 3D (simple cubic, measured 0.77-0.93 w/h: 0.232 on 11x11x5 and
    0.088 on 31x31x11 at w = d; the 3D profile is sharper, so its vertical variation
    over the kernel is larger)."""
    slope = 0.5 if dim == 2 else 1.0
    return slope * float(w) / float(h) + 0.015


class FloorProfile(NamedTuple):
    """A floor-stress profile as arrays (NumPy), ready for the continuum module.

    x: positions relative to the load, d ((n,) in 2D, (n, 2) in 3D); x_over_h: x / h;
    sigma: compressive sigma_zz (per unit load); scaled: h^(D-1) sigma; h: slab height;
    route: "reactions" or "bulk"; w: kernel width; height: bulk height above the floor
    row (None for the reactions).
    """

    x: np.ndarray
    x_over_h: np.ndarray
    sigma: np.ndarray
    scaled: np.ndarray
    h: float
    route: str
    w: float
    height: float | None


def floor_profiles(eq, x, w=1.0, *, height=None, normalise=True, unloaded=None):
    """Both floor-profile routes as :class:`FloorProfile` arrays: ``{"reactions": ...,
    "bulk": ...}``.  ``unloaded``: the unloaded equilibrium (with gravity) -> response."""
    if unloaded is not None:
        eq = response(eq, unloaded)
    height = 0.0 if height is None else float(height)
    x = np.asarray(x, float)
    react = np.asarray(floor_profile(eq, x, w))
    bulk = np.asarray(bulk_floor_profile(eq, x, w, height, normalise=normalise))
    out = {}
    for route, sig, hh in (("reactions", react, None), ("bulk", bulk, float(height))):
        xh, s = scaled(eq, x, sig)
        out[route] = FloorProfile(x, xh, sig, s, eq.height, route, float(w), hh)
    return out


def floor_map(eq, xs, ys, w=1.0, *, scaled=False):
    """3D floor map sigma_zz(x, y) from the smeared floor reactions, ``(len(ys), len(xs))``.

    ``xs``, ``ys``: 1D grids of x - x_load and y - y_load (d).  The reactions are smeared
    with the 2D Gaussian exp(-r^2/w^2)/(pi w^2), so the map integrates over the floor plane
    to the total vertical reaction (load + weight).  ``scaled=True`` returns h^2 sigma_zz
    (dimensionless; plot against xs / h, ys / h).  Use :func:`bulk_floor_profile` with (n, 2)
    points for the bulk route.
    """
    if eq.model.dim != 3:
        raise ValueError("floor_map is for 3D (cubic) scenes; use floor_profile in 2D")
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    X, Y = np.meshgrid(xs, ys)
    p = floor_profile(eq, np.stack([X.ravel(), Y.ravel()], axis=1), w)
    m = np.asarray(p).reshape(len(ys), len(xs))
    return eq.height**2 * m if scaled else m


# --------------------------------------------------------------------- force distributions


class ForceProfile(NamedTuple):
    """Bond forces of one layer (the paper's Figs. 3, 4), sorted by x.

    depth: layers below the top (0 = the top row's own bonds); layer: the bond layer
    (lower row index); x: bond midpoint x - x_load (d); force: signed bond force
    (compression positive); magnitude: |f|; up: vertical force on the upper end (its sum
    over a layer's bonds is the force through the cut between the rows); family: 0
    horizontal / nearest, 1 oblique / diagonal; bond: bond indices.
    """

    depth: int
    layer: int
    x: np.ndarray
    force: np.ndarray
    magnitude: np.ndarray
    up: np.ndarray
    family: np.ndarray
    bond: np.ndarray


def _layers(eq) -> int:
    return int(eq.model.n_layers)


def force_distribution(eq, depths, *, y=None) -> dict:
    """|f| against horizontal position at chosen depths.

    Args:
      eq: equilibrium (or :func:`response` for the response to the load with gravity).
      depths: iterable of depths in layers below the top (0 .. layers - 1).  The bonds at
        depth n are those of layer ``layers - 1 - n`` (docs/conventions.md: a bond's layer is its
        lower row): the horizontal bonds of row ``layers - 1 - n`` and the bonds from it up
        to the next row.
      y: 3D only: keep the bonds in the vertical plane y - y_load = ``y`` (None: all).

    Returns:
      ``{depth: ForceProfile}`` (NumPy arrays).
    """
    L = _layers(eq)
    pos = np.asarray(eq.model.positions, float)
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    layer = np.asarray(eq.model.bond_layer)
    f = np.asarray(eq.bond_force, float)
    fam = np.asarray(eq.model.family)
    mid = 0.5 * (pos[bi] + pos[bj])
    x0 = load_xy(eq)
    lo, hi, up = (np.asarray(a, float) for a in _bond_vertical(eq))
    keep = np.ones(len(f), bool)
    if y is not None:
        if eq.model.dim != 3:
            raise ValueError("y selects a vertical plane of a 3D scene")
        yy = pos[:, 1] - x0[1]
        keep = (np.abs(yy[bi] - y) < 1e-9) & (np.abs(yy[bj] - y) < 1e-9)
    out = {}
    for n in depths:
        n = int(n)
        if not 0 <= n < L:
            raise ValueError(f"depth must be in 0 .. {L - 1} (layers below the top), got {n}")
        sel = np.flatnonzero(keep & (layer == L - 1 - n))
        sel = sel[np.argsort(mid[sel, 0], kind="stable")]
        out[n] = ForceProfile(n, L - 1 - n, mid[sel, 0] - x0[0], f[sel], np.abs(f[sel]),
                              up[sel], fam[sel], sel)
    return out


def _moving_bonds(eq) -> np.ndarray:
    """Bonds with at least one end not fully held (bonds between two fixed floor particles
    of a rough floor carry no force by construction)."""
    N, D = eq.model.positions.shape
    held = np.zeros(N * D, bool)
    held[np.asarray(eq.model.fixed_dof)] = True
    still = held.reshape(N, D).all(1)
    return ~(still[np.asarray(eq.model.bond_i)] & still[np.asarray(eq.model.bond_j)])


def _force_bonds(eq, where=None, include_open=False) -> np.ndarray:
    sel = _moving_bonds(eq)
    if not include_open:
        sel &= ~np.asarray(eq.bond_open, bool)
    if where is not None:
        sel &= np.asarray(where, bool)
    return sel


class ForceStatistics(NamedTuple):
    """Distribution of the normalised force magnitudes x = |f| / <|f|>.

    n: bonds counted; mean: <|f|> (load units); edges, density: histogram of x
    (``density`` integrates to 1); moments: ``{k: <x^k>}`` for k = 2, 3, 4; std,
    skewness, excess_kurtosis of x; fraction_strong: share with x > 1 (the strong
    network); fraction_tail: share with x > 2; max: largest x; values: the x themselves.
    """

    n: int
    mean: float
    edges: np.ndarray
    density: np.ndarray
    moments: dict
    std: float
    skewness: float
    excess_kurtosis: float
    fraction_strong: float
    fraction_tail: float
    max: float
    values: np.ndarray


def force_statistics(eq, *, bins=40, x_max=None, where=None, include_open=False):
    """Force-chain statistics: the distribution of |f| / <|f|> over the bonds.

    Counted: every bond with a free end (bonds between two held floor particles carry no
    force), without the open one-sided bonds unless ``include_open``; ``where`` (B,) bool
    narrows the set further (e.g. a window around the load).  ``bins`` histogram bins on
    [0, ``x_max``] (default: the largest x).
    """
    sel = _force_bonds(eq, where, include_open)
    f = np.abs(np.asarray(eq.bond_force, float))[sel]
    if f.size == 0 or not np.any(f > 0):
        raise ValueError("no force-carrying bonds selected")
    mean = float(f.mean())
    x = f / mean
    top = float(x.max()) if x_max is None else float(x_max)
    density, edges = np.histogram(x, bins=bins, range=(0.0, top), density=True)
    c = x - 1.0
    var = float(np.mean(c**2))
    std = math.sqrt(var)
    return ForceStatistics(
        n=int(f.size), mean=mean, edges=edges, density=density,
        moments={k: float(np.mean(x**k)) for k in (2, 3, 4)}, std=std,
        skewness=float(np.mean(c**3)) / std**3, excess_kurtosis=float(np.mean(c**4)) / var**2 - 3,
        fraction_strong=float(np.mean(x > 1.0)), fraction_tail=float(np.mean(x > 2.0)),
        max=float(x.max()), values=x,
    )


class ChainStatistics(NamedTuple):
    """Force chains of an equilibrium (see :func:`chain_lengths`).

    threshold: |f| above which a bond is strong; n_strong: strong bonds; chains: list of
    bond-index arrays, one per chain, in order along it; lengths: (n_chains,) chain length
    (sum of bond lengths, d); n_bonds: (n_chains,) bonds per chain; mean_length: mean over
    strong bonds of the length of the chain the bond belongs to (d; "the chain a strong
    bond sits in"); mean_chain_length: mean over chains (d); max_length: longest (d).
    """

    threshold: float
    n_strong: int
    chains: list
    lengths: np.ndarray
    n_bonds: np.ndarray
    mean_length: float
    mean_chain_length: float
    max_length: float


def chain_lengths(eq, *, threshold=None, max_angle=45.0, where=None, include_open=False):
    """Force chains as straight-ish paths of strong bonds, and their lengths.

    Definition.  Strong bonds: |f| > ``threshold`` (default <|f|> over the bonds that
    :func:`force_statistics` counts), compressive or tensile.  At each end p of a strong
    bond b its continuation is the strong bond b' at p, b' != b, most aligned with b
    (largest cos between the direction of b towards p and of b' away from p), provided the
    turn is at most ``max_angle`` degrees.  b and b' are linked when each is the other's
    continuation at p (mutual), so every bond has at most two links and the links cut the
    strong network into disjoint chains (paths; a closed loop is one chain).  A chain's
    length is the sum of its bond lengths (d, reference geometry of
    :meth:`Equilibrium.bond_geometry`).  ``mean_length`` is the bond-weighted mean: the
    length of the chain a strong bond sits in, averaged over strong bonds.

    On the triangular lattice the links follow lattice lines (0 deg turns; 60 deg turns are
    excluded by the default 45 deg); in the random network the straightest continuation
    turns by 10-40 deg and chains break where no neighbour is strong and aligned.
    """
    r_i, r_j, _ = eq.bond_geometry()
    r_i, r_j = np.asarray(r_i, float), np.asarray(r_j, float)
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    f = np.abs(np.asarray(eq.bond_force, float))
    sel = _force_bonds(eq, where, include_open)
    thr = float(f[sel].mean()) if threshold is None else float(threshold)
    strong = np.flatnonzero(sel & (f > thr))
    cos_min = math.cos(math.radians(max_angle))
    length = np.linalg.norm(r_i - r_j, axis=1)
    at: dict = collections.defaultdict(list)  # particle -> strong bonds
    for b in strong:
        at[int(bi[b])].append(int(b))
        at[int(bj[b])].append(int(b))

    def away(b, p):  # unit vector along bond b pointing away from its end p
        v = (r_j[b] - r_i[b]) if bi[b] == p else (r_i[b] - r_j[b])
        return v / max(np.linalg.norm(v), 1e-300)

    best = {}  # (bond, particle) -> continuation bond at that particle
    for b in strong:
        for p in (int(bi[b]), int(bj[b])):
            t = -away(b, p)  # direction of b arriving at p
            cands = [c for c in at[p] if c != b]
            if not cands:
                continue
            cos = [float(t @ away(c, p)) for c in cands]
            k = int(np.argmax(cos))
            if cos[k] >= cos_min:
                best[(int(b), p)] = cands[k]
    links: dict = collections.defaultdict(list)
    for (b, p), c in best.items():
        if best.get((c, p)) == b and b < c:
            links[b].append(c)
            links[c].append(b)
    seen: set = set()
    chains = []
    for b in strong:  # walk each component from an end (or anywhere, for a loop)
        b = int(b)
        if b in seen:
            continue
        comp, stack = [], [b]
        while stack:
            c = stack.pop()
            if c in seen:
                continue
            seen.add(c)
            comp.append(c)
            stack.extend(links[c])
        ends = [c for c in comp if len(links[c]) < 2]
        order, prev, cur = [], None, (ends[0] if ends else comp[0])
        while cur is not None:
            order.append(cur)
            nxt = [c for c in links[cur] if c != prev and c not in order]
            prev, cur = cur, (nxt[0] if nxt else None)
        chains.append(np.asarray(order, int))
    lengths = np.array([length[c].sum() for c in chains])
    n_b = np.array([len(c) for c in chains])
    weighted = float(np.sum(lengths * n_b) / max(n_b.sum(), 1)) if chains else 0.0
    return ChainStatistics(
        threshold=thr, n_strong=int(strong.size), chains=chains, lengths=lengths,
        n_bonds=n_b, mean_length=weighted,
        mean_chain_length=float(lengths.mean()) if chains else 0.0,
        max_length=float(lengths.max()) if chains else 0.0,
    )
