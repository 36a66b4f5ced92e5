"""Closed forms for an isotropic layer: transfer functions and half-space profiles.

A point force F (downward) on top of a layer of thickness h gives, at the floor, a
compressive vertical stress P whose Fourier (2D) or Hankel (3D) transform is P(q) = g(qh),
g(0) = 1 (the profile integrates to the load). With k = q h, kappa = 3 - 4 nu and
e2 = exp(-2k) (docs/continuum.md; written here without growing exponentials, so they neither
overflow nor lose digits at large k, and are regular at k = 0):

rough (no-slip) floor
    g_r = (kappa+1) e^{-k} [2k(1-e2) + (kappa+1)(1+e2)] / (2 [kappa(1+e2^2) + (4k^2+1+kappa^2) e2])
frictionless floor (independent of nu)
    g_f = 2 (k cosh k + sinh k)/(sinh 2k + 2k)
        = e^{-k} [(1+e2) + 2 f(2k)] / (2 [f(4k) + e2]),   f(u) = (1 - e^{-u})/u
half space, stress at depth h
    g_inf = (1 + k) e^{-k}

Real-space half-space solutions (compression positive, per unit force):
    Flamant (2D)     P(x) = 2 h^3 / (pi (x^2 + h^2)^2)
    Boussinesq (3D)  P(r) = 3 h^3 / (2 pi (r^2 + h^2)^(5/2))

All functions are elementwise in k (any shape), float64, differentiable in k, kappa, h.

Example
-------
>>> import jaxlattice.continuum as jc
>>> float(jc.g_rough(0.0, 2.0)), float(jc.g_frictionless(0.0))
(1.0, 1.0)
>>> round(float(jc.flamant(0.0, 1.0)), 4)
0.6366
"""

from __future__ import annotations

import jax.numpy as jnp

from ._util import asarray, one_minus_exp_over

__all__ = ["g_rough", "g_frictionless", "g_halfspace", "flamant", "boussinesq", "kappa_of"]


def kappa_of(moduli):
    """kappa = 3 - 4 nu = (lam + 3 mu)/(lam + mu) from isotropic moduli (C13 = lam, C55 = mu)."""
    return moduli.kappa


def g_rough(k, kappa):
    """Transfer function of an isotropic layer on a rough (no-slip) rigid floor.

    k = q h >= 0 (array), kappa = 3 - 4 nu (> 1 for positive-definite moduli).
    """
    k = asarray(k)
    kappa = asarray(kappa)
    e1 = jnp.exp(-k)
    e2 = e1 * e1
    num = (kappa + 1.0) * e1 * (2.0 * k * (1.0 - e2) + (kappa + 1.0) * (1.0 + e2))
    den = 2.0 * (kappa * (1.0 + e2 * e2) + (4.0 * k * k + 1.0 + kappa * kappa) * e2)
    return num / den


def g_frictionless(k):
    """Transfer function of a layer on a frictionless rigid floor (independent of nu)."""
    k = asarray(k)
    e1 = jnp.exp(-k)
    e2 = e1 * e1
    num = e1 * ((1.0 + e2) + 2.0 * one_minus_exp_over(2.0 * k))
    den = 2.0 * (one_minus_exp_over(4.0 * k) + e2)
    return num / den


def g_halfspace(k):
    """Half space: transform of the stress at depth h, (1 + k) e^{-k}."""
    k = asarray(k)
    return (1.0 + k) * jnp.exp(-k)


def flamant(x, h):
    """Flamant half plane: compressive sigma_zz at depth h, per unit line force (2D), at x."""
    x, h = asarray(x), asarray(h)
    return 2.0 * h**3 / (jnp.pi * (x * x + h * h) ** 2)


def boussinesq(r, h):
    """Boussinesq half space: compressive sigma_zz at depth h, per unit force (3D), at r."""
    r, h = asarray(r), asarray(h)
    return 3.0 * h**3 / (2.0 * jnp.pi * (r * r + h * h) ** 2.5)
