"""Orthotropic 2D medium: characteristic roots, closed-form half plane, double-peak criterion.

With compliances S11 = C33/D, S33 = C11/D, S13 = -C13/D, S55 = 1/C55, D = C11 C33 - C13^2,
s1^2 and s2^2 are the roots of S11 s^4 - (2 S13 + S55) s^2 + S33 = 0, i.e. of
s^4 - Sigma s^2 + Pi = 0 with Sigma = (2 S13 + S55)/S11, Pi = S33/S11 (Re s > 0). They are
real and distinct, equal (isotropic, s = 1), or a complex-conjugate pair (strong K2/K1).

Point force F (down) on the surface of the half plane, compressive stress at depth z:

    P(x; z) = (1/pi) s1 s2 (s1 + s2) z^3 / [(x^2 + s1^2 z^2)(x^2 + s2^2 z^2)]
            = (1/pi) sqrt(Pi) sqrt(Sigma + 2 sqrt(Pi)) z^3 / (x^4 + Sigma x^2 z^2 + Pi z^4),

written in the second (symmetric, always real) form, so real, repeated and complex roots are
handled by one expression with no branch. It has two peaks iff Sigma < 0, i.e.
C11 C33 - C13^2 < 2 C13 C55 (triangular lattice: K2/K1 > 4), at x = +-z sqrt(-Sigma/2).

Example
-------
>>> import jaxlattice.continuum as jc
>>> m = jc.triangular_moduli(1.0, 10.0)
>>> bool(jc.half_plane_double_peaked(m))
True
>>> round(float(jc.half_plane_peak_positions(m, 1.0)[1]), 4)
0.4472
"""

from __future__ import annotations

import jax.numpy as jnp

from ._util import asarray
from .moduli import as_moduli
from .propagator import _roots

__all__ = [
    "characteristic_roots",
    "half_plane_profile",
    "half_plane_double_peaked",
    "half_plane_peak_positions",
]


def _sigma_pi(m):
    pbar, x, sq, p_hi, p_lo, c, e, r = _roots(m.C11, m.C33, m.C13, m.C55)
    return r - 2.0 * c, sq, pbar


def characteristic_roots(moduli):
    """(s1, s2) as complex128, Re s > 0, |s1| >= |s2| for real roots; s1 = conj(s2) if complex.

    Uses p = pbar +- delta with delta = sqrt(delta^2) (complex sqrt for delta^2 < 0).
    """
    m = as_moduli(moduli)
    pbar, x, sq, p_hi, p_lo, *_ = _roots(m.C11, m.C33, m.C13, m.C55)
    delta = jnp.sqrt(x.astype(jnp.complex128))
    s1 = jnp.where(x > 0, p_hi + 0j, pbar + delta)
    s2 = jnp.where(x > 0, p_lo + 0j, pbar - delta)
    return s1, s2


def half_plane_profile(x, z, moduli):
    """Compressive sigma_zz at depth z > 0 below a unit line force on an orthotropic half plane.

    x: positions (any shape, length units); z: depth; moduli: anything ``as_moduli`` accepts.
    Returns an array like x (per unit length of floor; integrates to 1 over x).
    """
    m = as_moduli(moduli)
    x, z = asarray(x), asarray(z)
    sigma, sq, pbar = _sigma_pi(m)
    z2 = z * z
    x2 = x * x
    num = sq * 2.0 * pbar * z**3
    return num / (jnp.pi * (x2 * x2 + sigma * x2 * z2 + sq * sq * z2 * z2))


def half_plane_double_peaked(moduli):
    """True where the half-plane profile has two peaks: Sigma < 0 <=> D < 2 C13 C55."""
    m = as_moduli(moduli)
    return m.C11 * m.C33 - m.C13**2 < 2.0 * m.C13 * m.C55


def half_plane_peak_positions(moduli, z):
    """(-x*, +x*) with x* = z sqrt(max(-Sigma/2, 0)) (0 when single-peaked)."""
    m = as_moduli(moduli)
    sigma, _, _ = _sigma_pi(m)
    xs = asarray(z) * jnp.sqrt(jnp.maximum(-0.5 * sigma, 0.0))
    return jnp.stack([-xs, xs])
