"""Gaussian kernel smoothing of continuum profiles (to compare like with like with the lattice).

The lattice floor profile smears each floor reaction with the normalised Gaussian of width w,
phi_1(x) = exp(-x^2/w^2) / (sqrt(pi) w) in 2D and phi(r) = exp(-r^2/w^2) / (pi w^2) on the
3D floor. Both multiply the Fourier / Hankel transform by

    exp(-q^2 w^2 / 4),

which is how ``floor_profile(..., w=w)`` smooths (exactly, inside the transform). For a profile
you only have as samples, :func:`smooth_profile` does the convolution in real space:

    2D:  P_w(x) = int P(x') phi_1(x - x') dx'
    3D (axisymmetric):  P_w(r) = int_0^inf P(r') (2/w^2) exp(-(r - r')^2/w^2) i0e(2 r r'/w^2) r' dr'

(the angular integral of the 2D Gaussian in closed form; i0e(z) = e^{-z} I0(z)), by the
trapezoidal rule on the sample grid (values outside the grid count as 0, so keep the grid
several w wider than the region you look at, and its spacing below w/4).

Example
-------
>>> import jax.numpy as jnp
>>> from jaxlattice.continuum import smooth_profile, flamant
>>> x = jnp.linspace(-40, 40, 8001)
>>> pw = smooth_profile(x, flamant(x, 1.0), 0.5)
>>> round(float(jnp.trapezoid(pw, x)), 3)          # the load is kept (up to the tails)
1.0
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.scipy.special import i0e

from ._util import asarray, check_choice, check_positive

__all__ = ["gaussian_transfer", "smooth_profile"]


def gaussian_transfer(q, w):
    """exp(-q^2 w^2 / 4): the transform of the normalised Gaussian kernel of width w."""
    q, w = asarray(q), asarray(w)
    return jnp.exp(-0.25 * (q * w) ** 2)


def _trap_weights(x):
    dx = jnp.diff(x)
    return 0.5 * (jnp.concatenate([dx, jnp.zeros(1)]) + jnp.concatenate([jnp.zeros(1), dx]))


def smooth_profile(x, values, w, dim: int = 2):
    """Convolve sampled profile values on grid ``x`` (1D, increasing) with the kernel of width w.

    dim=2: x are floor positions (any sign); dim=3: x are radii r >= 0 of an axisymmetric
    profile on a uniform grid starting at r = 0 (an end correction makes the radial rule
    O(dr^4)). Returns an array like ``values``. w > 0.
    """
    check_choice("dim", dim, (2, 3))
    check_positive("w", w, what="kernel width")
    return _smooth(asarray(x), asarray(values), asarray(w), dim)


@functools.partial(jax.jit, static_argnames=("dim",))
def _smooth(x, v, w, dim):
    wt = _trap_weights(x) * v
    d = x[:, None] - x[None, :]
    if dim == 2:
        ker = jnp.exp(-(d / w) ** 2) / (jnp.sqrt(jnp.pi) * w)
    else:
        rr = 2.0 * x[:, None] * x[None, :] / (w * w)
        ker = (2.0 / (w * w)) * jnp.exp(-(d / w) ** 2) * i0e(rr) * x[None, :]
        # the integrand is odd in r' (r' times an even function): Euler-Maclaurin end
        # correction at r' = 0 for a uniform grid starting there, + dr^2/12 * f'(0)
        dr = x[1] - x[0]
        f0 = (2.0 / (w * w)) * jnp.exp(-(x / w) ** 2) * v[0]
        corr = jnp.where(x[0] == 0.0, dr * dr / 12.0 * f0, 0.0)
        return ker @ wt + corr
    return ker @ wt
