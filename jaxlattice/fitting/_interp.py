r"""Smooth (C1) interpolation of lattice point values, for shifts that move smoothly.

The lattice gives one reaction per floor site. Compared with point values (or bin means)
at positions ``x - x0``, a piecewise-linear interpolant makes the loss a kinked function of
the shift x0 (its derivative jumps whenever a data point crosses a site, and the data sit
*on* the sites at x0 = 0); summing reactions per bin makes it a step function. Here both go
through a cubic Hermite interpolant with Catmull-Rom slopes (C1, exact at the knots):

* :func:`hermite` -- ``y(x)`` through ``(xk, yk)``, slopes
  ``m_i = (y_{i+1} - y_{i-1}) / (x_{i+1} - x_{i-1})`` (0 at the end knots), ``left`` /
  ``right`` outside the knots: C1 everywhere when they equal the end values.
* :func:`site_values` -- the point values of reactions at sites: knots at the sites plus one
  zero knot a spacing beyond each end (the lattice ends there), so the values fall
  smoothly to 0 past the last site instead of jumping.
* :func:`bin_means` -- mean over ``[x - b/2, x + b/2]`` of the density whose cumulative is
  interpolated through the exact cell sums: ``C(x_i + a/2) = sum_{j <= i} R_j`` (cell
  boundaries half-way between sites of spacing a). Exact for bins whose edges are cell
  boundaries (the sums of the reactions of the sites inside, divided by b), C1 in x.

Example
-------
>>> import numpy as np
>>> xk = np.arange(5.0); yk = xk ** 2
>>> [round(float(v), 6) for v in hermite(np.array([0.0, 2.0, 4.0]), xk, yk)]
[0.0, 4.0, 16.0]
>>> R = np.array([1.0, 2.0, 3.0])   # reactions of sites at -1, 0, 1 (spacing 1)
>>> round(float(bin_means(np.array([0.0]), np.array([-1.0, 0.0, 1.0]), R, 3.0)[0]), 6)
2.0
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..fields import radial_profile

__all__ = ["hermite", "bin_means", "site_values"]


def _slopes(xk, yk):
    inner = (yk[2:] - yk[:-2]) / (xk[2:] - xk[:-2])
    zero = jnp.zeros(1, inner.dtype)
    return jnp.concatenate([zero, inner, zero])


def hermite(x, xk, yk, left=0.0, right=0.0):
    """C1 cubic Hermite interpolant ``(n,)`` at ``x`` through knots ``xk`` (increasing, at
    least 2; a numpy array) and values ``yk`` (may be traced); ``left`` / ``right`` below /
    above the knots. Differentiable in ``x`` and ``yk``."""
    xk = np.asarray(xk, float)
    xkj = jnp.asarray(xk)
    yk = jnp.asarray(yk)
    m = _slopes(xkj, yk)
    x = jnp.asarray(x)
    i = jnp.clip(jnp.searchsorted(xkj, x, side="right") - 1, 0, xk.size - 2)
    h = xkj[i + 1] - xkj[i]
    t = (x - xkj[i]) / h
    t2, t3 = t * t, t * t * t
    y = ((2 * t3 - 3 * t2 + 1) * yk[i] + (t3 - 2 * t2 + t) * h * m[i]
         + (-2 * t3 + 3 * t2) * yk[i + 1] + (t3 - t2) * h * m[i + 1])
    y = jnp.where(x < xkj[0], left, y)
    return jnp.where(x > xkj[-1], right, y)


def bin_means(x, sites, R, b):
    """Mean density over ``[x - b/2, x + b/2]`` ``(n,)`` of reactions ``R`` ``(Ns,)`` at
    equally spaced ``sites`` (increasing numpy array, spacing a): the difference of the C1
    interpolated cumulative (module docstring) divided by ``b``."""
    sites = np.asarray(sites, float)
    a = float(np.median(np.diff(sites)))
    edges = np.concatenate([sites[:1] - 3 * a / 2, sites[:1] - a / 2, sites + a / 2,
                            sites[-1:] + 3 * a / 2])
    z = jnp.zeros(1, jnp.asarray(R).dtype)
    C = jnp.cumsum(jnp.asarray(R))
    C = jnp.concatenate([z, z, C, C[-1:]])
    total = C[-1]
    x = jnp.asarray(x)
    hi = hermite(x + b / 2, edges, C, left=0.0, right=total)
    lo = hermite(x - b / 2, edges, C, left=0.0, right=total)
    return (hi - lo) / b


def annulus_means(r, floor_xy, R, b, cell=None):
    """Force per unit area in the annular bins of width ``b`` centred on the radii ``r``
    ``(n,)`` (3D): the reactions ``R`` ``(Ns,)`` of the floor sites at ``floor_xy``
    ``(Ns, 2)`` (relative to the load), each at its site (``cell`` None) or spread over its
    floor cell ``(ax, ay)``: :func:`jaxlattice.fields.radial_profile`."""
    return radial_profile(floor_xy, R, r, b, cell=cell)


def site_values(x, sites, values):
    """C1 interpolant ``(n,)`` at ``x`` of ``values`` ``(Ns,)`` given at increasing
    ``sites`` (numpy), 0 from one spacing beyond the end sites on."""
    sites = np.asarray(sites, float)
    a = float(np.median(np.diff(sites)))
    xk = np.concatenate([sites[:1] - a, sites, sites[-1:] + a])
    z = jnp.zeros(1, jnp.asarray(values).dtype)
    return hermite(x, xk, jnp.concatenate([z, jnp.asarray(values), z]))
