"""Inverse transforms from the wavenumber q back to the floor: fixed grids, jit-friendly.

Every floor profile is an inverse transform of a transfer function G(q) (G(0) = 1):

    2D, infinite floor:  P(x) = (1/pi) int_0^inf G(q) cos(q x) dq
    3D, axisymmetric:    P(r) = (1/(2 pi)) int_0^inf G(q) J0(q r) q dq
    2D, side walls at spacing L (frictionless walls = mirror images = period L):
                         P(x) = (1/L) [G(0) + 2 sum_{n>=1} G(2 pi n / L) cos(2 pi n x / L)]
    3D, square floor L x L with frictionless walls:
                         P(x, y) = (1/L^2) sum_{m,n in Z} G(2 pi sqrt(m^2+n^2)/L) e^{i q.x}

Quadrature: composite Gauss-Legendre on t in [0, t_max] (default 100 panels of width 0.5,
16 nodes each), q = t / s where the length s is chosen by the caller so that G(t/s) decays
like e^{-t} (s = h for an isotropic slab, s = sum_j beta_j h_j for layered or anisotropic
stacks, beta_j the smallest decay rate of layer j). The integrands are analytic in a strip
around the real axis, so the panel rule converges geometrically; with the defaults the
truncation error is ~e^{-50} and the rule integrates cos(q x) to ~1e-15 for |x| / s <= 15
(the phase across one panel stays below 8 rad); beyond that use more panels (``QuadRule``).

Nodes and weights are built once in numpy (cached) and scaled in JAX; the scale is passed
through ``stop_gradient`` because the integral does not depend on it. The sums are jitted
(fused: the (points x nodes) matrix of cosines or Bessel values is never stored), so they are
fast and light on memory even when called eagerly.

Example
-------
>>> import jax.numpy as jnp
>>> from jaxlattice.continuum import transforms as tr
>>> rule = tr.QuadRule()
>>> q, wq = tr.scaled_nodes(rule, 1.0)
>>> p = tr.inverse_fourier_cos(jnp.exp(-q), q, wq, jnp.array([0.0]))   # 1/(pi (1 + x^2))
>>> round(float(p[0] * jnp.pi), 12)
1.0
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._util import asarray
from .special import j0, j1

__all__ = [
    "QuadRule",
    "gauss_legendre_panels",
    "scaled_nodes",
    "scale_nodes",
    "rule_nodes",
    "inverse_fourier_cos",
    "inverse_hankel0",
    "inverse_hankel0_annulus",
    "annulus_edges",
    "bin_transfer",
    "cosine_series",
    "fourier_series_2d",
    "fft_floor_map",
]


class QuadRule(NamedTuple):
    """Composite Gauss-Legendre rule on [0, t_max]: ``n_panels`` panels of ``order`` nodes.

    ``n_graded`` > 0 splits the first panel geometrically towards t = 0 (edges
    dt 2^-j, j = 0 .. n_graded) for transfer functions with structure at very small q (a
    stiff layer on soft ones: a plate whose bending length is far larger than the slab).
    """

    t_max: float = 50.0
    n_panels: int = 100
    order: int = 16
    n_graded: int = 0


@functools.lru_cache(maxsize=64)
def gauss_legendre_panels(t_max: float, n_panels: int, order: int, n_graded: int = 0):
    """Nodes and weights (numpy float64) of the composite rule on [0, t_max]."""
    if t_max <= 0 or n_panels < 1 or order < 1 or n_graded < 0:
        raise ValueError(
            "quadrature rule needs t_max > 0, n_panels >= 1, order >= 1, n_graded >= 0; got "
            f"t_max={t_max}, n_panels={n_panels}, order={order}, n_graded={n_graded}"
        )
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, t_max, n_panels + 1)
    if n_graded:
        first = edges[1] * 2.0 ** -np.arange(n_graded, 0, -1)
        edges = np.concatenate([[0.0], first, edges[1:]])
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    t = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    wt = (half[:, None] * w[None, :]).ravel()
    return t, wt


def rule_nodes(rule: QuadRule | None):
    """(t, wt) of a rule (default ``QuadRule()``) as JAX arrays. Pass them to jitted code as
    arguments rather than closing over them: large constants make XLA compile slowly."""
    rule = QuadRule() if rule is None else QuadRule(*rule)
    t, wt = gauss_legendre_panels(float(rule.t_max), int(rule.n_panels), int(rule.order),
                                  int(rule.n_graded))
    return asarray(t), asarray(wt)


def scale_nodes(t, wt, length):
    """q = t / length and the matching weights (the scale's gradient is stopped)."""
    s = jax.lax.stop_gradient(asarray(length))
    return t / s, wt / s


def scaled_nodes(rule: QuadRule, length):
    """q = t / length and the matching weights, as JAX arrays (gradient stopped)."""
    return scale_nodes(*rule_nodes(rule), length)


@jax.jit
def inverse_fourier_cos(G, q, wq, x):
    """(1/pi) sum_j wq_j G_j cos(q_j x) for every x (any shape); G, q, wq of shape (n,)."""
    x = asarray(x)
    phase = x[..., None] * q
    return jnp.sum(jnp.cos(phase) * (wq * G), axis=-1) / jnp.pi


@jax.jit
def inverse_hankel0(G, q, wq, r):
    """(1/(2 pi)) sum_j wq_j G_j q_j J0(q_j r) for every r (any shape)."""
    r = asarray(r)
    arg = r[..., None] * q
    return jnp.sum(j0(arg) * (wq * G * q), axis=-1) / (2.0 * jnp.pi)


def annulus_edges(r, b):
    """Inner and outer radii ``(r1, r2)`` of the annular bins of width ``b`` centred on the
    radii ``r``, the inner one clipped at 0 (a bin at ``r < b/2`` is the disk of radius
    ``r + b/2``): the library's one rule for annuli (``jaxlattice.fields.annuli``)."""
    r = jnp.asarray(r)
    return jnp.maximum(r - 0.5 * b, 0.0), r + 0.5 * b


@jax.jit
def inverse_hankel0_annulus(G, q, wq, r1, r2):
    """The area-weighted mean over the annuli ``r1 <= rho <= r2`` (any shape, ``r2 > r1 >=
    0``) of :func:`inverse_hankel0`, exactly: the mean of ``J0(q rho)`` over an annulus is
    ``2 (r2 J1(q r2) - r1 J1(q r1)) / (q (r2^2 - r1^2))`` (``int J0(q rho) rho d rho = rho
    J1(q rho) / q``), so (1/(2 pi)) sum_j wq_j G_j q_j times it; q > 0 (the rule's nodes)."""
    r1, r2 = asarray(r1)[..., None], asarray(r2)[..., None]
    mean = 2.0 * (r2 * j1(q * r2) - r1 * j1(q * r1)) / (q * (r2 * r2 - r1 * r1))
    return jnp.sum(mean * (wq * G * q), axis=-1) / (2.0 * jnp.pi)


def bin_transfer(q, b):
    """The mean over a bin of width ``b`` as a factor of the 2D transform: the mean of
    ``cos(q x')`` over ``|x' - x| <= b/2`` is ``cos(q x) sinc(q b / 2)``, ``sinc(u) = sin(u) /
    u`` (1 at u = 0)."""
    u = 0.5 * asarray(q) * b
    small = jnp.abs(u) < 1e-4
    us = jnp.where(small, 1.0, u)
    return jnp.where(small, 1.0 - u * u / 6.0, jnp.sin(us) / us)


@jax.jit
def cosine_series(Gn, L, x):
    """(1/L) [G_0 + 2 sum_{n>=1} G_n cos(2 pi n x / L)]; Gn of shape (N,), n = 0..N-1."""
    x, L = asarray(x), asarray(L)
    n = jnp.arange(Gn.shape[-1])
    coef = jnp.where(n == 0, 1.0, 2.0) * Gn
    return jnp.sum(jnp.cos(2.0 * jnp.pi * x[..., None] * n / L) * coef, axis=-1) / L


@jax.jit
def fourier_series_2d(Gmn, L, xy):
    """(1/L^2) sum_{m,n>=0} eps_m eps_n G_mn cos(2 pi m x/L) cos(2 pi n y/L), eps = 1, 2, 2, ...

    Gmn: (N, N) values G(2 pi sqrt(m^2 + n^2) / L); xy: (..., 2) points on the floor.
    Separable, so it costs O(points x N^2) without forming a (points, N, N) array.
    """
    xy, L = asarray(xy), asarray(L)
    n = jnp.arange(Gmn.shape[-1])
    eps = jnp.where(n == 0, 1.0, 2.0)
    cx = jnp.cos(2.0 * jnp.pi * xy[..., 0, None] * n / L) * eps
    cy = jnp.cos(2.0 * jnp.pi * xy[..., 1, None] * n / L) * eps
    return jnp.einsum("...m,mn,...n->...", cx, Gmn, cy) / (L * L)


def fft_floor_map(G_of_q, L, n: int):
    """Floor map on the n x n grid x_i = (i - n/2) L / n (centre at the load) by an inverse FFT.

    G_of_q: callable returning G at an array of |q|. The series is truncated to the FFT
    frequencies |m|, |n| <= n/2, so G(pi n / L) must be negligible. Returns (x, P) with P of
    shape (n, n), P[i, j] at (x_i, x_j).
    """
    if n % 2 or n < 2:
        raise ValueError(f"n must be even and >= 2 for fft_floor_map; got {n}")
    L = asarray(L)
    return _fft_map(G_of_q(_fft_q(L, n)), L)


@functools.partial(jax.jit, static_argnames=("n",))
def _fft_q(L, n):
    f = jnp.fft.fftfreq(n) * n  # integer frequencies
    qx = 2.0 * jnp.pi * f / L
    return jnp.sqrt(qx[:, None] ** 2 + qx[None, :] ** 2)


@jax.jit
def _fft_map(spec, L):
    n = spec.shape[0]
    # shift so that index n/2 is x = 0: multiply by exp(i pi m) = (-1)^m
    sign = jnp.where(jnp.mod(jnp.arange(n), 2) == 0, 1.0, -1.0)
    spec = spec * sign[:, None] * sign[None, :]
    P = jnp.real(jnp.fft.ifft2(spec)) * (n * n) / (L * L)
    x = (jnp.arange(n) - n // 2) * L / n
    return x, P
