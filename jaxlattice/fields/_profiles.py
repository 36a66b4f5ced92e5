r"""Floor-stress profiles from the floor reactions.

The measured quantity of the experiments is the vertical stress on the floor. From an
equilibrium it is the floor reactions smeared with the coarse-graining kernel,

.. math::  \sigma_{zz}(x) = \sum_i R_{i,z}\, \phi_1(x - x_i),
           \qquad \phi_1(x) = \frac{e^{-x^2/w^2}}{\sqrt\pi\, w}\quad (2D),

(the 2D Gaussian ``exp(-r^2/w^2)/(pi w^2)`` on the floor plane in 3D), positive in
compression; it integrates exactly to the total vertical reaction (load + weight). Positions
``x`` are relative to the load (``x - x_load``). With gravity the response to the load is the
loaded profile minus the unloaded one (:func:`response_profile`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check

__all__ = ["smear_reactions", "floor_profile", "response_profile", "annuli", "radial_profile",
           "disk_rectangle_area"]


def smear_reactions(floor_pos, reaction_z, x, w: float = 1.0) -> jax.Array:
    """Smeared floor reactions at points ``x``.

    Args:
      floor_pos: ``(Nf,)`` floor x positions (2D) or ``(Nf, 2)`` floor (x, y) positions (3D),
        relative to the load, in d.
      reaction_z: ``(..., Nf)`` vertical reactions (positive up); leading batch axes allowed.
      x: ``(n,)`` (2D) or ``(n, 2)`` (3D) evaluation points, same frame.
      w: kernel width in d, ``> 0``.
    Returns:
      ``(..., n)`` compressive floor stress (force per length in 2D, per area in 3D).
    """
    floor_pos = jnp.asarray(floor_pos)
    x = jnp.asarray(x if _check.is_traced(x) else _check.array("x", x))
    bad_w = 1.0
    if _check.is_traced(w):  # a traced width cannot be refused: NaN unless it is positive
        bad_w = jnp.where(_check.valid(w, positive=True), 1.0, jnp.nan)
    else:
        w = float(_check.array("w (kernel width)", w, shape=(), positive=True))
    if floor_pos.ndim == 1:
        if x.ndim != 1:
            raise ValueError(f"x must have shape (n,) for a 2D floor, got {x.shape}")
        d2 = (x[:, None] - floor_pos[None, :]) ** 2
        phi = jnp.exp(-d2 / w**2) / (jnp.sqrt(jnp.pi) * w)
    else:
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"x must have shape (n, 2) for a 3D floor, got {x.shape}")
        d2 = jnp.sum((x[:, None, :] - floor_pos[None, :, :]) ** 2, axis=-1)
        phi = jnp.exp(-d2 / w**2) / (jnp.pi * w**2)
    return jnp.einsum("...f,nf->...n", jnp.asarray(reaction_z), phi) * bad_w


def annuli(r, b):
    """Inner and outer radii ``(r1, r2)`` of the annular bins of width ``b`` centred on the
    radii ``r`` (numpy or JAX, ``(n,)``), the inner one clipped at 0 (a bin at ``r < b/2``
    is the disk of radius ``r + b/2``); their areas are ``pi (r2^2 - r1^2)``
    (:func:`jaxlattice.continuum.transforms.annulus_edges`)."""
    from ..continuum.transforms import annulus_edges

    return annulus_edges(r, b)


def _quadrant_disk_area(x, y, r):
    """Area of ``{0 <= u <= x, 0 <= v <= y, u^2 + v^2 <= r^2}`` for ``x, y, r >= 0``
    (broadcast): ``y u0 + F(u1) - F(u0)``, ``F(u) = (u sqrt(r^2 - u^2) + r^2 asin(u / r)) / 2``
    the area under the circle, ``u1 = min(x, r)``, ``u0 = min(sqrt(max(r^2 - y^2, 0)), u1)``
    where the circle leaves the line v = y."""
    pos = r > 0
    rs = jnp.where(pos, r, 1.0)
    u1 = jnp.minimum(x, rs)
    u0 = jnp.minimum(jnp.sqrt(jnp.maximum(rs * rs - y * y, 0.0)), u1)

    def F(u):
        return 0.5 * (u * jnp.sqrt(jnp.maximum(rs * rs - u * u, 0.0))
                      + rs * rs * jnp.arcsin(jnp.clip(u / rs, -1.0, 1.0)))

    return jnp.where(pos, y * u0 + F(u1) - F(u0), 0.0)


def disk_rectangle_area(x0, x1, y0, y1, r):
    """Exact area of the disk of radius ``r`` about the origin inside the rectangle
    ``[x0, x1] x [y0, y1]`` (``x0 <= x1``, ``y0 <= y1``; broadcast; d^2): the signed quadrant
    areas of the four corners, by inclusion-exclusion."""
    def S(x, y):
        return jnp.sign(x) * jnp.sign(y) * _quadrant_disk_area(jnp.abs(x), jnp.abs(y), r)

    return S(x1, y1) - S(x0, y1) - S(x1, y0) + S(x0, y0)


def _annulus_weights(rel, r1, r2, cell):
    """``(L, n, Ns)`` share of each site in each annulus: 0 or 1 for point sites (``cell``
    None; ``[r1, r2)``), else the fraction of its cell ``cell = (ax, ay)`` centred on it
    inside the annulus (exact areas)."""
    if cell is None:
        rho = jnp.asarray(np.hypot(rel[..., 0], rel[..., 1]))
        return (rho[:, None, :] >= r1[None, :, None]) & (rho[:, None, :] < r2[None, :, None])
    ax, ay = (float(c) for c in cell)
    x0, x1 = (jnp.asarray(rel[..., 0] + s * ax / 2)[:, None, :] for s in (-1, 1))
    y0, y1 = (jnp.asarray(rel[..., 1] + s * ay / 2)[:, None, :] for s in (-1, 1))
    inner = disk_rectangle_area(x0, x1, y0, y1, r1[None, :, None])
    outer = disk_rectangle_area(x0, x1, y0, y1, r2[None, :, None])
    return (outer - inner) / (ax * ay)


def radial_profile(floor_xy, reaction_z, r, b: float = 1.0, *, center=(0.0, 0.0),
                   period=(), cell=None) -> jax.Array:
    r"""The floor stress of a 3D network as the experiments report it: the vertical floor
    reactions binned in annuli around the load, per unit area.

    .. math::  \sigma_{zz}(r_k) = \frac{\sum_{i:\ r_{k1} \le \rho_i < r_{k2}} R_{i,z}}
                                      {\pi (r_{k2}^2 - r_{k1}^2)},

    ``rho_i`` the horizontal distance of floor site i from ``center`` (the minimum image
    along each axis of positive ``period``), ``[r_k1, r_k2)`` the annulus of width ``b``
    centred on ``r_k`` (:func:`annuli`). A uniform force density integrates to the total
    force over annuli that tile the floor.

    Args:
      floor_xy: ``(Ns, 2)`` floor site positions (d).
      reaction_z: ``(Ns,)`` their vertical reactions (force), or ``(L, Ns)`` for L loads.
      r: ``(n,)`` the annuli's centre radii (d).
      b: the annuli's width (d).
      center: ``(2,)`` the load's horizontal position, or ``(L, 2)`` one per load.
      period: the periods along x and y (d; 0 or ``()``: not periodic).
      cell: None (default: each reaction at its site, in the annulus or not), or ``(ax,
        ay)`` the sides (d) of the floor cell of a site on a square or rectangular grid:
        each reaction spread uniformly over its cell centred on the site, so that a site
        counts in an annulus by the exact share of its cell's area inside it. This is the
        profile averaged over load positions uniform in one floor cell (for a response
        that moves with the load), which is what loads at random positions relative to
        the floor grid -- grains of a packing, an experiment's sensor -- measure; without
        it a load above a site puts a handful of sites wholly in or out of the small
        annuli.

    Returns ``(n,)`` (or ``(L, n)``): force per unit area (force / d^2).

    >>> import numpy as np
    >>> xy = np.stack(np.meshgrid(np.arange(-5.0, 6.0), np.arange(-5.0, 6.0)), -1).reshape(-1, 2)
    >>> s = radial_profile(xy, np.ones(len(xy)), np.array([0.0, 1.0, 2.0]), 1.0)
    >>> [round(float(v), 3) for v in s]             # unit force per unit cell: ~1 / d^2
    [1.273, 1.273, 0.955]
    """
    xy = np.asarray(floor_xy, np.float64)
    c = np.asarray(center, np.float64)
    rel = xy[None] - c.reshape(-1, 1, 2)
    for ax, L in enumerate(tuple(period)[:2]):
        if L:
            rel[..., ax] -= L * np.round(rel[..., ax] / L)
    if cell is not None and not (np.shape(cell) == (2,) and np.all(np.isfinite(cell))
                                 and np.all(np.asarray(cell, float) > 0)):
        raise ValueError(f"radial_profile: cell must be None or (ax, ay), the floor cell's "
                         f"two sides > 0 (d); got {cell!r}")
    r1, r2 = annuli(r, b)
    inside = _annulus_weights(rel, r1, r2, cell)  # (L or 1, n, Ns)
    R = jnp.asarray(reaction_z)
    out = (inside * jnp.atleast_2d(R)[:, None, :]).sum(-1) / (jnp.pi * (r2 ** 2 - r1 ** 2))
    return out if (R.ndim == 2 or c.ndim == 2) else out[0]


def _floor_pos(eq):
    """Floor positions relative to the load, ``(Nf,)`` or ``(Nf, 2)``; for a batched result
    (:func:`jaxlattice.sweep`: one lattice, many parameters) those of its first entry."""
    batch = np.ndim(eq.status_code)
    if batch:  # every entry has the same lattice: the first one's model
        first = jax.tree.map(lambda a: a[(0,) * batch], eq.model)
        eq = dataclasses.replace(eq, model=first)
    return jnp.stack([eq.floor_x, eq.floor_y], axis=-1) if eq.model.dim == 3 else eq.floor_x


def floor_profile(eq, x, w: float = 1.0, frame: str = "load") -> jax.Array:
    """Compressive floor stress of an equilibrium at floor positions ``x`` (``(n,)`` in 2D,
    ``(n, 2)`` in 3D), from the smeared floor reactions; see module docstring.
    Differentiable with respect to the reactions (and so the spring parameters). A batched
    result (:func:`jaxlattice.sweep`) gives ``(batch..., n)``.

    ``frame``: ``"load"`` (default: ``x`` relative to the load, the frame of ``eq.floor_x``
    and of the continuum references) or ``"absolute"`` (the frame of
    :func:`jaxlattice.stress` and ``eq.positions``).

    Example:
      >>> import numpy as np, jaxlattice as jl
      >>> eq = jl.solve("paper-fig1", method="linear")
      >>> x = np.linspace(-40, 40, 4001)
      >>> p = jl.floor_profile(eq, x, w=1.0)
      >>> round(float(np.trapezoid(p, x)), 8)   # integrates to the load
      1.0
    """
    _check.choice("floor_profile(frame=...)", frame, ("load", "absolute"))
    if frame == "absolute":
        # every entry of a batched result has the same lattice (and load position)
        load = np.asarray(eq.load_position)
        load = load.reshape(-1, load.shape[-1])[0]
        x = jnp.asarray(x) - (load[0] if load.shape[0] == 2 else load[:2])
    return smear_reactions(_floor_pos(eq), eq.floor_reaction_z, x, w)


def response_profile(loaded, unloaded, x, w: float = 1.0) -> jax.Array:
    """Floor-stress response to the load with gravity: loaded minus unloaded profile."""
    if np.asarray(loaded.floor_x).shape != np.asarray(unloaded.floor_x).shape:
        raise ValueError("loaded and unloaded equilibria must share the lattice")
    return floor_profile(loaded, x, w) - floor_profile(unloaded, x, w)
