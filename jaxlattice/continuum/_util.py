"""Small numerical helpers shared by the continuum modules (not public API).

All functions are elementwise, float64, finite for every finite input in their stated domain,
and have finite gradients there (branches use the "double where" pattern so the unused branch
never produces NaN in the backward pass).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

FLOAT = jnp.float64


def asarray(x):
    """float64 JAX array (keeps tracers)."""
    return jnp.asarray(x, dtype=FLOAT)


def is_concrete(*values) -> bool:
    """True when no value is a JAX tracer (so it can be checked in Python)."""
    leaves = jax.tree_util.tree_leaves(values)
    return not any(isinstance(v, jax.core.Tracer) for v in leaves)


def check_positive(name: str, value, *, allow_zero: bool = False, what: str = "") -> None:
    """Raise ValueError naming ``name`` unless ``value`` (if concrete) is positive and finite."""
    if value is None or not is_concrete(value):
        return
    if isinstance(value, (str, bool)) or (isinstance(value, (list, tuple)) and any(
            isinstance(v, (str, bool)) for v in np.ravel(np.asarray(value, dtype=object)))):
        raise ValueError(f"{name} must be a number, got {value!r}")
    arr = np.asarray(value, dtype=float)
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        need = ">= 0" if allow_zero else "> 0"
        extra = f" ({what})" if what else ""
        raise ValueError(f"{name} must be finite and {need}{extra}; got {arr.tolist()}")


def check_choice(name: str, value, allowed) -> None:
    """Raise ValueError naming ``name`` and listing the allowed values."""
    if value not in allowed:
        raise ValueError(
            f"{name} must be one of {', '.join(repr(a) for a in allowed)}; got {value!r}"
        )


def one_minus_exp_over(u):
    """f(u) = (1 - e^{-u}) / u for u >= 0, with f(0) = 1 (smooth; series below 1e-2)."""
    u = asarray(u)
    small = u < 1e-2
    us = jnp.where(small, 1.0, u)
    direct = -jnp.expm1(-us) / us
    series = jnp.zeros_like(u)
    for n in range(7, -1, -1):  # sum_n (-u)^n / (n+1)!
        series = series * (-u) + 1.0 / math.factorial(n + 1)
    return jnp.where(small, series, direct)


def sinhc(u):
    """sinh(u)/u for real u, = 1 at 0 (series for |u| < 0.5). Overflows like sinh."""
    u = asarray(u)
    small = jnp.abs(u) < 0.5
    us = jnp.where(small, 1.0, u)
    series = jnp.zeros_like(u)
    y = u * u
    for n in range(8, -1, -1):
        series = series * y + 1.0 / math.factorial(2 * n + 1)
    return jnp.where(small, series, jnp.sinh(us) / us)


_SERIES_Y = 1.0  # |t^2 x| below this: power series (11 terms, error < 1e-18)


def _branches(t, pbar, x, p_hi, p_lo):
    """Shared pieces: y, branch masks, the damping and the two exponentials."""
    y = t * t * x
    small = jnp.abs(y) < _SERIES_Y
    pos = y >= _SERIES_Y
    neg = y <= -_SERIES_Y
    return y, small, pos, neg


def _damped_primal(t, pbar, x, p_hi, p_lo):
    y, small, pos, neg = _branches(t, pbar, x, p_hi, p_lo)
    damp = jnp.exp(-t * pbar)
    ys = jnp.where(small, y, 0.0)
    c_ser = jnp.zeros_like(y)
    s_ser = jnp.zeros_like(y)
    for n in range(11, -1, -1):
        c_ser = c_ser * ys + 1.0 / math.factorial(2 * n)
        s_ser = s_ser * ys + 1.0 / math.factorial(2 * n + 1)
    # y >= 1: real delta; the exponents are combined (p_lo, p_hi) so nothing overflows
    xs = jnp.where(pos, x, 1.0)
    delta = jnp.sqrt(xs)
    hi = jnp.where(pos, p_hi, pbar + 1.0)
    lo = jnp.where(pos, p_lo, pbar - 1.0)
    e_lo = jnp.exp(-t * lo)
    e_hi = jnp.exp(-t * hi)
    td = jnp.where(pos, t * delta, 1.0)
    ec_pos = 0.5 * (e_lo + e_hi)
    es_pos = 0.5 * (e_lo - e_hi) / td
    # y <= -1: complex pair, delta = i omega
    xn = jnp.where(neg, -x, 1.0)
    tw = jnp.where(neg, t * jnp.sqrt(xn), 1.0)
    ec_neg = damp * jnp.cos(tw)
    es_neg = damp * jnp.sin(tw) / tw
    ec = jnp.where(small, damp * c_ser, jnp.where(pos, ec_pos, ec_neg))
    es = jnp.where(small, damp * s_ser, jnp.where(pos, es_pos, es_neg))
    return ec, es, y, small, damp


def _damped_all(t, pbar, x, p_hi, p_lo):
    """(Ec, Es, Eu), Eu = exp(-t pbar) U(t^2 x), U(y) = (C(y) - S(y))/y = 2 S'(y), U(0) = 1/3."""
    ec, es, y, small, damp = _damped_primal(t, pbar, x, p_hi, p_lo)
    ys = jnp.where(small, y, 0.0)
    u_ser = jnp.zeros_like(y)
    for m in range(10, -1, -1):
        u_ser = u_ser * ys + 2.0 * (m + 1) / math.factorial(2 * m + 3)
    yl = jnp.where(small, 1.0, y)
    return ec, es, jnp.where(small, damp * u_ser, (ec - es) / yl)


@jax.custom_jvp
def damped_cosh_sinhc(t, pbar, x, p_hi, p_lo):
    """Bounded pieces of exp(-t (pbar I + J)), J = [[0, 1], [x, 0]] (J^2 = x I).

    Returns (Ec, Es) with
        Ec = exp(-t pbar) C(t^2 x),   C(y) = cosh(sqrt y)  (= cos(sqrt(-y)) for y < 0),
        Es = exp(-t pbar) S(t^2 x),   S(y) = sinh(sqrt y)/sqrt y  (= sin/ for y < 0),
    so that exp(-t (pbar I + J)) = [[Ec, -t Es], [-t x Es, Ec]].

    ``x`` = delta^2 = ((p1 - p2)/2)^2 is real (negative for a complex-conjugate pair p1, p2
    with mean ``pbar`` > 0); both functions are entire in x, so repeated roots (x = 0, the
    isotropic case) are regular (power series for |t^2 x| < 1). For x > 0 the exponentials
    are combined before evaluation, exp(-t (pbar -+ sqrt x)) = exp(-t p_lo), exp(-t p_hi),
    so nothing overflows: every output lies in [-1, 1] (Es <= 1 because min Re p > 0).
    ``p_hi`` = pbar + sqrt(x) and ``p_lo`` = p1 p2 / p_hi (computed stably by the caller) are
    the same information as (pbar, x): their tangents are ignored.

    Derivatives are analytic (custom JVP), with Eu = exp(-t pbar) (C - S)/y:
        dEc = (-pbar Ec + t x Es) dt - t Ec dpbar + t^2 Es / 2 dx
        dEs = (-pbar Es + t x Eu) dt - t Es dpbar + t^2 Eu / 2 dx
    """
    ec, es, *_ = _damped_primal(t, pbar, x, p_hi, p_lo)
    return ec, es


@damped_cosh_sinhc.defjvp
def _damped_jvp(primals, tangents):
    t, pbar, x, p_hi, p_lo = primals
    dt, dp, dx = tangents[:3]
    ec, es, eu = _damped_all(t, pbar, x, p_hi, p_lo)
    dec = (-pbar * ec + t * x * es) * dt - t * ec * dp + 0.5 * t * t * es * dx
    des = (-pbar * es + t * x * eu) * dt - t * es * dp + 0.5 * t * t * eu * dx
    return (ec, es), (dec, des)


def inv2(a):
    """Inverse of a stack of 2x2 matrices (..., 2, 2) by the explicit formula."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    adj = jnp.stack(
        [
            jnp.stack([a[..., 1, 1], -a[..., 0, 1]], axis=-1),
            jnp.stack([-a[..., 1, 0], a[..., 0, 0]], axis=-1),
        ],
        axis=-2,
    )
    return adj / det[..., None, None]
