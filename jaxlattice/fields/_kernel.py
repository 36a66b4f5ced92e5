r"""Gaussian coarse-graining kernel and its closed-form line integral.

Pure array functions (no lattice objects); the stress engine in
:mod:`jaxlattice.fields._coarse_grain` is built on them.

Kernel (``D`` = 2 or 3, width ``w`` in lattice spacings, units length^-D)::

    phi(R) = exp(-|R|^2 / w^2) / (pi^(D/2) w^D),        int phi(R) d^D R = 1.

Line integral along a bond (units length^-D, like phi)::

    I(r) = int_0^1 phi(a + s b) ds,     a = r - r_i,  b = r_ij = r_i - r_j,  L = |b|.

Completing the square, |a + s b|^2 = L^2 (s - s0)^2 + d_perp^2 with s0 = -(a.b)/L^2 and
d_perp the distance from r to the bond's line.  In the variable t = L (s - s0) / w the bond
runs from t_lo = (a.b)/(L w) to t_hi = t_lo + L/w and

    I = exp(-d_perp^2/w^2) [erf(t_hi) - erf(t_lo)] / (2 pi^((D-1)/2) w^(D-1) L)

which is the ``[erf(L(1-s0)/w) + erf(L s0/w)]`` form of docs/conventions.md.

Numerics (float64; all statements are for finite inputs with |r|/w < 1e150):

* The bracket is evaluated from x1 = |t_lo|, x2 = |t_hi| with two ``erfc`` calls:
  ``2 - erfc(x1) - erfc(x2)`` when the foot of the perpendicular lies on the bond
  (t_lo < 0 < t_hi: two positive erf terms, no cancellation) and ``|erfc(x1) - erfc(x2)|``
  otherwise (s0 outside [0, 1]: the erf difference that cancels is replaced by an erfc
  difference of positive arguments, each known to relative accuracy ~1e-15 even where
  erfc ~ 1e-300).  The remaining loss is the conditioning of the integral itself,
  ~ eps / (L/w), bounded by the small-segment switch below.
* Every factor is bounded -- exp(-d_perp^2/w^2) <= 1, 0 <= erfc <= 2, L >= 1e-3 w -- so the
  product underflows only where the value itself is below ~1e-300 of the kernel peak;
  there is no 0 * inf and nothing overflows.  (Writing erfc = exp(-x^2) erfcx(x) and adding
  exponents in log space gives the same accuracy here; the bounded form needs no logs.)
  d_perp^2 is formed from the perpendicular vector a + s0 b, not as |a|^2 - (a.b)^2/L^2,
  which would cancel for points on the bond's axis.
* Short bonds, L < 1e-3 w (including L = 0): a series about the bond's midpoint, accurate
  to ~1e-12 relative there (see ``_short_segment``); at L = 0 it returns phi(a), the limit.
* Guarded branches use the double-``where`` trick (the discarded branch is evaluated on a
  safe dummy bond), so values *and* gradients are NaN-free everywhere, including r = r_i,
  L = 0 and far points where the value underflows to 0.

Truncated kernel (``cutoff`` = c, in units of w): phi_c(R) = phi(R) [|R| < c w].  On the bond
this clips t to [-h, h] with h = sqrt(c^2 - d_perp^2/w^2), so the clipped integral has the
same closed form; it is continuous in all positions (bonds shorter than 1e-3 w count in or
out by their midpoint).  Its mass is ``truncated_mass(c, D)`` = P(D/2, c^2)
(1 - exp(-c^2) in 2D).

Performance: the internals work on lists of coordinate components (``segment_components``)
rather than on a trailing axis of size D; XLA on the CPU runs reductions over such a minor
axis several times slower.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jax.scipy.special import erfc

from .. import _check

__all__ = ["SMALL_SEGMENT", "kernel", "line_integral", "truncated_mass"]

SMALL_SEGMENT = 1e-3
"""Bonds shorter than ``SMALL_SEGMENT * w`` use a midpoint series instead of erfc."""


def check_dim(dim) -> int:
    """Return ``dim`` as an int; ValueError unless it is 2 or 3."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim)


def check_positive(name: str, value) -> None:
    """ValueError naming ``name`` unless a concrete ``value`` is a finite scalar > 0.

    Traced values (under jit / grad / vmap) cannot be inspected and pass unchecked.
    """
    if isinstance(value, jax.core.Tracer):
        return
    _check.array(name, value, shape=(), positive=True)


def truncated_mass(cutoff: float, dim: int) -> float:
    """Mass of the Gaussian kernel inside |R| < cutoff * w (independent of w).

    P(D/2, c^2): ``1 - exp(-c^2)`` in 2D, ``erf(c) - 2 c exp(-c^2) / sqrt(pi)`` in 3D.

    >>> round(truncated_mass(4.0, 2), 12)
    0.999999887465
    """
    dim = check_dim(dim)
    check_positive("cutoff", cutoff)
    c = float(cutoff)
    if dim == 2:
        return -math.expm1(-c * c)
    return math.erf(c) - 2.0 * c * math.exp(-c * c) / math.sqrt(math.pi)


def kernel(R, w, dim: int):
    """Gaussian kernel phi(R) = exp(-|R|^2/w^2) / (pi^(D/2) w^D); R (..., D) -> (...)."""
    dim = check_dim(dim)
    R = jnp.asarray(R)
    r2 = _dot([R[..., k] for k in range(dim)], [R[..., k] for k in range(dim)])
    return jnp.exp(-r2 / w**2) / (math.pi ** (dim / 2) * w**dim)


def _dot(x, y):
    """Sum of x[k] y[k] over the components (lists of arrays): fast on CPU, unlike a
    reduction over a minor axis of size 2 or 3."""
    total = x[0] * y[0]
    for xk, yk in zip(x[1:], y[1:], strict=True):
        total = total + xk * yk
    return total


def _closed_form(a, b, w, dim, cutoff):
    """Closed-form integral for bonds with L >= SMALL_SEGMENT * w (b must be such a bond).

    ``a``, ``b``: sequences of D broadcastable component arrays.
    """
    bb = _dot(b, b)
    ab = _dot(a, b)
    length = jnp.sqrt(bb)
    s0 = -ab / bb
    perp = [ak + s0 * bk for ak, bk in zip(a, b, strict=True)]
    dp2 = _dot(perp, perp) / w**2
    t_lo = ab / (length * w)
    t_hi = (ab + bb) / (length * w)
    inside = None
    if cutoff is not None:
        h2 = cutoff**2 - dp2
        hit = h2 > 0.0
        h = jnp.where(hit, jnp.sqrt(jnp.where(hit, h2, 1.0)), 0.0)
        t_lo = jnp.maximum(t_lo, -h)
        t_hi = jnp.minimum(t_hi, h)
        inside = hit & (t_hi > t_lo)
    e_lo = erfc(jnp.abs(t_lo))
    e_hi = erfc(jnp.abs(t_hi))
    straddle = (t_lo < 0.0) & (t_hi > 0.0)
    bracket = jnp.where(straddle, 2.0 - e_lo - e_hi, jnp.abs(e_lo - e_hi))
    if inside is not None:
        bracket = jnp.where(inside, bracket, 0.0)
    norm = 2.0 * math.pi ** ((dim - 1) / 2) * w ** (dim - 1)
    return jnp.exp(-dp2) * bracket / (norm * length)


def _short_segment(a, b, w, dim, cutoff):
    """Expansion about the midpoint m = a + b/2, for L < SMALL_SEGMENT * w (exact at L = 0).

    With u = s - 1/2, mu = m.b / w^2 and gamma = L^2 / w^2 the integral is
    phi(m) int_{-1/2}^{1/2} exp(-2 u mu - u^2 gamma) du
    = phi(m) [sinh(mu)/mu - gamma (1/12 + mu^2/40)] + O(gamma mu^4, gamma^2).
    While phi(m) has not underflowed |m| < 27.3 w, so |mu| < 0.03 and gamma < 1e-6: the
    truncation is below 1e-12 relative.  mu is clipped to [-1, 1] (only reached where the
    value is 0) so that nothing overflows.  With a cut-off the bond counts in full when its
    midpoint lies inside the ball (an error below 1e-3 exp(-c^2) of the kernel peak).
    """
    m = [ak + 0.5 * bk for ak, bk in zip(a, b, strict=True)]
    r2 = _dot(m, m) / w**2
    mu = jnp.clip(_dot(m, b) / w**2, -1.0, 1.0)
    gamma = _dot(b, b) / w**2
    mu2 = mu * mu
    sinhc = 1.0 + mu2 * (1.0 / 6.0 + mu2 * (1.0 / 120.0 + mu2 / 5040.0))
    value = jnp.exp(-r2) * (sinhc - gamma * (1.0 / 12.0 + mu2 / 40.0))
    if cutoff is not None:
        value = jnp.where(r2 < cutoff**2, value, 0.0)
    return value / (math.pi ** (dim / 2) * w**dim)


def segment_components(a, b, w, dim: int, cutoff: float | None = None):
    """int_0^1 phi_(c)(a + s b) ds from components; no input checks.

    ``a``, ``b``: sequences of D arrays that broadcast together (e.g. bond quantities of
    shape (1, m) against pair quantities (B, m): per-bond work is then done once per bond).
    ``cutoff`` (static float or None) selects the truncated kernel.
    """
    a = [jnp.asarray(x) for x in a]
    b = [jnp.asarray(x) for x in b]
    short = _dot(b, b) < (SMALL_SEGMENT * w) ** 2
    b_long = [jnp.where(short, w if k == 0 else 0.0, bk) for k, bk in enumerate(b)]
    b_short = [jnp.where(short, bk, 0.0) for bk in b]
    long_val = _closed_form(a, b_long, w, dim, cutoff)
    short_val = _short_segment(a, b_short, w, dim, cutoff)
    return jnp.where(short, short_val, long_val)


def segment_integral(a, b, w, dim: int, cutoff: float | None = None):
    """int_0^1 phi_(c)(a + s b) ds for broadcastable a, b (..., D); no input checks.

    The internal workhorse of :func:`line_integral` (``a = r - r_i``, ``b = r_ij``).
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    return segment_components(
        [a[..., k] for k in range(dim)], [b[..., k] for k in range(dim)], w, dim, cutoff
    )


def line_integral(r, r_i, r_ij, w, dim: int, cutoff: float | None = None):
    r"""Closed-form line integral of the Gaussian kernel along a bond.

    I(r) = int_0^1 phi(r - r_i + s r_ij) ds, phi(R) = exp(-(R/w)^2) / (pi^(D/2) w^D): the
    kernel averaged over the segment from r_i (s = 0) to r_j = r_i - r_ij (s = 1).

    Args:
      r: evaluation points, (..., D), in lattice spacings.
      r_i: first end of each bond, (..., D).
      r_ij: bond vector r_i - r_j, (..., D).  ``r``, ``r_i`` and ``r_ij`` broadcast.
      w: kernel width (> 0), same length unit; a scalar (may be traced / differentiated).
      dim: 2 or 3; must equal the size of the last axis.
      cutoff: None for the full Gaussian, or c > 0 for the truncated kernel
        phi(R) [|R| < c w] (not renormalised; see :func:`truncated_mass`).

    Returns:
      I with the broadcast leading shape (...), units length^-D.  Integrated over all r it
      gives 1 for every bond (the sum rule).  NaN-free, with NaN-free gradients, for
      coincident points, zero-length bonds and far points (where it underflows to 0).
      Relative accuracy ~1e-13 against adaptive quadrature where the value has not
      underflowed (see the module notes).

    Example:
      >>> import jaxlattice, jax.numpy as jnp
      >>> from jaxlattice.fields import line_integral
      >>> # bond from r_i = (0, 0) to r_j = (-1, 0), point at its midpoint, w = 1
      >>> v = line_integral(jnp.array([-0.5, 0.0]), jnp.array([0.0, 0.0]),
      ...                   jnp.array([1.0, 0.0]), 1.0, 2)
      >>> round(float(v), 12)   # exp(0) [2 erf(1/2)] / (2 sqrt(pi) w L)
      0.2936606093
    """
    dim = check_dim(dim)
    check_positive("w", w)
    if cutoff is not None:
        check_positive("cutoff", cutoff)
        cutoff = float(cutoff)
    r = jnp.asarray(r)
    r_i = jnp.asarray(r_i)
    r_ij = jnp.asarray(r_ij)
    for name, x in (("r", r), ("r_i", r_i), ("r_ij", r_ij)):
        if x.ndim < 1 or x.shape[-1] != dim:
            raise ValueError(f"{name} must have shape (..., {dim}), got {x.shape}")
    try:
        shape = jnp.broadcast_shapes(r.shape, r_i.shape, r_ij.shape)
    except ValueError as exc:
        raise ValueError(
            f"r, r_i and r_ij must broadcast, got {r.shape}, {r_i.shape}, {r_ij.shape}"
        ) from exc
    return _line_integral_jit(r, r_i, r_ij, w, dim, cutoff, shape)


@functools.partial(jax.jit, static_argnames=("dim", "cutoff", "shape"))
def _line_integral_jit(r, r_i, r_ij, w, dim, cutoff, shape):
    a = jnp.broadcast_to(r - r_i, shape)
    return segment_integral(a, jnp.broadcast_to(r_ij, shape), w, dim, cutoff)
