r"""Smooth (C1) interpolation of lattice point values, for shifts that move smoothly.

The lattice gives one reaction per floor site. Compared with point values (or bin means)
at positions ``x - x0``, a piecewise-linear interpolant makes the loss a kinked function of
the shift x0 (its derivative jumps whenever a data point crosses a site, and the data sit
*on* the sites at x0 = 0); summing reactions per bin makes it a step function. Here both go
through a cubic Hermite interpolant with Catmull-Rom slopes (C1, exact at the knots):

* :func:`hermite` -- ``y(x)`` through ``(xk, yk)``, slopes
  ``m_i = (y_{i+1} - y_{i-1}) / (x_{i+1} - x_{i-1})`` (one-sided at the ends), ``left`` /
  ``right`` outside the knots.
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

__all__ = ["hermite", "bin_means"]


def _slopes(xk, yk):
    dx = jnp.diff(xk)
    d = jnp.diff(yk) / dx
    inner = (yk[2:] - yk[:-2]) / (xk[2:] - xk[:-2])
    return jnp.concatenate([d[:1], inner, d[-1:]])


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
    edges = np.concatenate([sites[:1] - a / 2, sites + a / 2])
    C = jnp.concatenate([jnp.zeros(1, jnp.asarray(R).dtype), jnp.cumsum(jnp.asarray(R))])
    total = C[-1]
    x = jnp.asarray(x)
    hi = hermite(x + b / 2, edges, C, left=0.0, right=total)
    lo = hermite(x - b / 2, edges, C, left=0.0, right=total)
    return (hi - lo) / b
