"""Bessel functions J0 and J1 in JAX, accurate to ~1e-15 absolute for every real x.

``jax.scipy.special.bessel_jn`` returns NaN for large arguments (it uses a recurrence), and
the 3D Hankel transforms need J0(k r / h) for arguments up to a few thousand. This module
builds its own:

- |x| < 20: a Chebyshev series in u = x^2 of degree 29 (Clenshaw) for J0(x) and J1(x)/x,
  whose coefficients are computed once, at first use, from the power series evaluated in
  60-digit decimal arithmetic (no coefficient tables are copied from anywhere);
- |x| >= 20: Hankel's asymptotic expansion
  J_nu(x) = sqrt(2/(pi x)) [P cos(chi) - Q sin(chi)], chi = x - nu pi/2 - pi/4,
  with 28 terms; the smallest term at x = 20 is below 1e-17.

Derivatives are defined analytically (``jax.custom_jvp``): J0' = -J1 and
J1' = J0 - J1/x (= 1/2 at x = 0), so grad, jvp and higher derivatives work.

Example
-------
>>> import jaxlattice, jax.numpy as jnp
>>> from jaxlattice.continuum.special import j0
>>> abs(float(j0(jnp.array(2.404825557695773)))) < 1e-15     # first zero of J0
True
"""

from __future__ import annotations

import decimal
import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["j0", "j1"]

_X_SPLIT = 20.0
_N_CHEB = 40
_N_KEEP = 30
_N_ASYMP = 28


def _power_series(x: decimal.Decimal, order: int) -> decimal.Decimal:
    """J_order(x) for order 0 or 1 from its power series, in the current decimal context."""
    half = x / 2
    term = half if order == 1 else decimal.Decimal(1)
    q = -(half * half)
    total = term
    m = 0
    while True:
        m += 1
        term = term * q / (m * (m + order))
        total += term
        if abs(term) < decimal.Decimal(10) ** -45 and m > 5:
            return total


def _dec_pi() -> decimal.Decimal:
    """pi in the current decimal precision (Machin's formula)."""

    def arctan_inv(n: int) -> decimal.Decimal:
        x = decimal.Decimal(1) / n
        x2 = x * x
        term, total, k = x, x, 1
        while abs(term) > decimal.Decimal(10) ** -(decimal.getcontext().prec + 2):
            term = -term * x2
            total += term / (2 * k + 1)
            k += 1
        return total

    return 4 * (4 * arctan_inv(5) - arctan_inv(239))


def _dec_cos(x: decimal.Decimal) -> decimal.Decimal:
    term, total, k = decimal.Decimal(1), decimal.Decimal(1), 0
    while abs(term) > decimal.Decimal(10) ** -(decimal.getcontext().prec + 2):
        k += 2
        term = -term * x * x / (k * (k - 1))
        total += term
    return total


@functools.cache
def _cheb_coefficients(order: int) -> np.ndarray:
    """Chebyshev coefficients in u = x^2 on [0, X_SPLIT^2] of J0(x) (order 0) or J1(x)/x (1).

    Both are entire functions of u, so _N_KEEP = 30 terms reach 1e-18 (the coefficients are
    computed from _N_CHEB = 40 first-kind nodes). Nodes, function values and the discrete
    cosine transform are all done in 60-digit decimals (cos(j theta_k) = cos(pi m / (2 n)),
    m = j (2k + 1) mod 4n, an exact reduction), so every coefficient is correct to float64
    rounding.
    """
    n = _N_CHEB
    with decimal.localcontext() as ctx:
        ctx.prec = 60
        pi = _dec_pi()
        cos_table = [_dec_cos(pi * m / (2 * n)) for m in range(4 * n)]
        vals = []
        for k in range(n):
            # node u_k = U/2 (1 + cos theta_k), theta_k = (k + 1/2) pi / n
            u = decimal.Decimal(_X_SPLIT**2 / 2) * (1 + cos_table[2 * k + 1])
            x = u.sqrt()
            v = _power_series(x, order)
            vals.append(v / x if order == 1 else v)
        coef = []
        for j in range(_N_KEEP):
            acc = sum(v * cos_table[(j * (2 * k + 1)) % (4 * n)] for k, v in enumerate(vals))
            coef.append(float(acc * 2 / n) * (0.5 if j == 0 else 1.0))
    return np.asarray(coef)


@functools.cache
def _asymptotic_coefficients(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of P and Q in powers of 1/x^2 (P) and 1/x (Q, times 1/x^(2j))."""
    mu = 4.0 * order * order
    a = [1.0]
    for k in range(1, _N_ASYMP + 1):
        a.append(a[-1] * (mu - (2 * k - 1) ** 2) / (k * 8.0))
    p = np.array([(-1) ** j * a[2 * j] for j in range(_N_ASYMP // 2)])
    q = np.array([(-1) ** j * a[2 * j + 1] for j in range(_N_ASYMP // 2)])
    return p, q


def _clenshaw_shifted(coef: np.ndarray, s):
    """sum_j c_j T_j(s - 1) by Reinsch's form of Clenshaw's recurrence in s = 1 + t.

    With D_k = b_k + b_{k+1}: D_k = c_k + 2 s b_{k+1} - D_{k+1}, b_k = D_k - b_{k+1}, and the
    sum is c_0 + s b_1 - D_1. The argument t = s - 1 is never formed, so a small s (x -> 0)
    keeps its full relative precision (the plain recurrence loses ~50 ulp there).
    """
    b = jnp.zeros_like(s)
    d = jnp.zeros_like(s)
    for c in coef[:0:-1]:
        d = c + 2.0 * s * b - d
        b = d - b
    return coef[0] + s * b - d


def _horner(coef: np.ndarray, y):
    acc = jnp.zeros_like(y) + coef[-1]
    for c in coef[-2::-1]:
        acc = acc * y + c
    return acc


def _bessel(order: int, x):
    x = jnp.asarray(x, dtype=jnp.result_type(float))
    ax = jnp.abs(x)
    small = ax < _X_SPLIT
    # Chebyshev branch (argument clipped into its interval so the unused branch stays finite)
    xs = jnp.where(small, ax, 0.0)
    v_small = _clenshaw_shifted(_cheb_coefficients(order), xs * xs * (2.0 / _X_SPLIT**2))
    if order == 1:
        v_small = v_small * xs
    # asymptotic branch
    xl = jnp.where(small, _X_SPLIT, ax)
    pc, qc = _asymptotic_coefficients(order)
    y = 1.0 / (xl * xl)
    p = _horner(pc, y)
    q = _horner(qc, y) / xl
    chi = xl - (0.5 * order + 0.25) * jnp.pi
    v_large = jnp.sqrt(2.0 / (jnp.pi * xl)) * (p * jnp.cos(chi) - q * jnp.sin(chi))
    v = jnp.where(small, v_small, v_large)
    if order == 1:
        v = jnp.where(x < 0, -v, v)
    return v


@jax.custom_jvp
def j0(x):
    """Bessel function of the first kind of order 0, elementwise; float64 arrays in and out."""
    return _bessel(0, x)


@jax.custom_jvp
def j1(x):
    """Bessel function of the first kind of order 1, elementwise; float64 arrays in and out."""
    return _bessel(1, x)


@j0.defjvp
def _j0_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return j0(x), -j1(x) * dx


@j1.defjvp
def _j1_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    x = jnp.asarray(x, dtype=jnp.result_type(float))
    small = jnp.abs(x) < _X_SPLIT
    xs = jnp.where(small, x, 0.0)
    # J1(x)/x, regular at 0 (= 1/2)
    series = _clenshaw_shifted(_cheb_coefficients(1), xs * xs * (2.0 / _X_SPLIT**2))
    xl = jnp.where(small, 2.0 * _X_SPLIT, x)
    j1_over_x = jnp.where(small, series, j1(xl) / xl)
    return j1(x), (j0(x) - j1_over_x) * dx
