"""Bounded propagation of the 4x4 first-order system of a stack of orthotropic layers.

State and ODE
-------------
In a layer with moduli C11, C33, C13, C55 and wavenumber q, take (tension-positive)
u_x = U sin qx, u_z = W cos qx, sigma_xz = T sin qx, sigma_zz = S cos qx (in 3D the same with
J1(qr), J0(qr): the ODEs are identical for media transversely isotropic about z). The state
y = (a, b, T, S) = (qU, qW, T, S) obeys y' = q M y (z up) with the constant matrix

    M = [[0, 1, 1/C55, 0], [-c, 0, 0, 1/C33], [e, 0, 0, c], [0, 0, -1, 0]],
    c = C13/C33,  e = C11 - C13^2/C33.

Its eigenvalues are +-p1, +-p2, where p^2 solves p^4 - Sigma p^2 + Pi = 0,
Sigma = e/C55 - 2c, Pi = c^2 + e/C33 (p = s of the half-plane solution; Re p > 0). They
may be real and distinct, equal (isotropic: p1 = p2 = 1, a Jordan pair) or a complex
conjugate pair. With pbar = (p1 + p2)/2 and x = delta^2 = ((p1 - p2)/2)^2 (real in all three
cases) and the polynomial eigenvector v(mu) = (mu^2 + c, mu^3 + (c - e/C55) mu, e mu, -e),
the basis

    m_+ = (v(p1) + v(p2))/2,   d_+ = (v(p1) - v(p2))/(p1 - p2)       (growing upward)
    m_- , d_-  likewise from v(-p)                                     (decaying upward)

is real, depends analytically on the moduli, and stays a basis at p1 = p2. On the growing
block M acts as A = pbar I + J, J = [[0, 1], [x, 0]], so across a layer of thickness h
(k = q h) the growing coefficients grow by exp(k A) and the decaying ones shrink by
Phi = exp(-k A) = [[Ec, -k Es], [-k x Es, Ec]] (see ``_util.damped_cosh_sinhc``): every
entry of Phi lies in [-k, 1].

Bounded propagation (reflection / Riccati form)
-----------------------------------------------
The states allowed by the floor and the layers below a level form a 2D subspace. In the
local mode coordinates it is written  y = V [I; R] c  (c: growing coefficients), with the
2x2 "reflection" matrix R. Going up a layer R -> Phi R Phi (bounded), and at an interface
to the next layer [W+; W-] = V_next^{-1} V [I; R],  R -> W- W+^{-1}. A row vector F with
S_floor = F c is carried along (F -> F Phi, F -> F W+^{-1}). At the top surface the traction
(T, S) = (0, -1) (unit downward point force; sigma_zz < 0 is compression) fixes c, and the
compressive floor stress transform is g = -S_floor = -F c. No step multiplies by a growing
exponential, so nothing overflows or cancels, for any k (underflowing terms just give 0),
any anisotropy and any number of layers. At k -> 0 everything tends to the identity (no
1/k), so g(0) = 1 exactly.

Floors (the subspace at z = 0, columns in (a, b, T, S)):
    rough        d = 0:              (0,0,1,0), (0,0,0,1)
    frictionless b = 0, T = 0:       (1,0,0,0), (0,0,0,1)
    winkler      T = kx U, S = kz W: (q,0,kx,0)/n1, (0,q,0,kz)/n2  (kx >= 0, kz > 0)
    half-space   an elastic half space below, moduli Cf: its growing modes (m_+, d_+)(Cf)
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._util import asarray, damped_cosh_sinhc

__all__ = ["ModeBasis", "mode_basis", "system_matrix", "stack_transfer", "decay_rate",
           "max_rate"]


class ModeBasis(NamedTuple):
    """Mode data of a layer (leaves may carry a leading layer axis)."""

    pbar: jax.Array  # (p1 + p2)/2 (real, > 0)
    x: jax.Array  # delta^2 = ((p1 - p2)/2)^2 (real; < 0 for a complex pair)
    p_hi: jax.Array  # pbar + sqrt(x) when x > 0 (else pbar)
    p_lo: jax.Array  # p1 p2 / p_hi (the small real root, computed without cancellation)
    V: jax.Array  # (..., 4, 4) columns m_+, d_+, m_-, d_-
    Vinv: jax.Array  # (..., 4, 4)


def system_matrix(C11, C33, C13, C55):
    """The 4x4 matrix M of y' = q M y (for tests and for the naive reference solution)."""
    C11, C33, C13, C55 = (asarray(v) for v in (C11, C33, C13, C55))
    c = C13 / C33
    e = C11 - C13 * c
    z = jnp.zeros_like(c)
    o = jnp.ones_like(c)
    rows = [
        [z, o, 1.0 / C55, z],
        [-c, z, z, 1.0 / C33],
        [e, z, z, c],
        [z, z, -o, z],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _roots(C11, C33, C13, C55):
    """pbar, x = delta^2, p1 p2 and the stable p_hi, p_lo, plus c, e (broadcasting)."""
    c = C13 / C33
    e = C11 - C13 * c
    r = e / C55
    sq = jnp.sqrt(c * c + e / C33)  # p1 p2 = sqrt(Pi)
    # Sigma + 2 sqrt(Pi) = 4 pbar^2 without cancellation when c >= 0
    stable = r + 2.0 * (e / C33) / (sq + jnp.abs(c))
    direct = r - 2.0 * c + 2.0 * sq
    four_pbar2 = jnp.where(c >= 0, stable, direct)
    pbar = 0.5 * jnp.sqrt(four_pbar2)
    x = 0.25 * (r - 2.0 * c - 2.0 * sq)
    pos = x > 0
    sx = jnp.sqrt(jnp.where(pos, x, 1.0))
    p_hi = jnp.where(pos, pbar + sx, pbar)
    p_lo = sq / p_hi
    return pbar, x, sq, p_hi, p_lo, c, e, r


def mode_basis(C11, C33, C13, C55) -> ModeBasis:
    """Real mode basis (see module docstring) for moduli arrays of any common shape."""
    C11, C33, C13, C55 = (asarray(v) for v in (C11, C33, C13, C55))
    C11, C33, C13, C55 = jnp.broadcast_arrays(C11, C33, C13, C55)
    pbar, x, _, p_hi, p_lo, c, e, r = _roots(C11, C33, C13, C55)
    g = c - r
    A = pbar * pbar + x + c
    B3 = pbar**3 + 3.0 * pbar * x
    D3 = 3.0 * pbar * pbar + x
    z = jnp.zeros_like(pbar)
    m_p = [A, B3 + g * pbar, e * pbar, -e]
    d_p = [2.0 * pbar, D3 + g, e, z]
    m_m = [A, -(B3 + g * pbar), -e * pbar, -e]
    d_m = [2.0 * pbar, -(D3 + g), -e, z]
    cols = [jnp.stack(v, axis=-1) for v in (m_p, d_p, m_m, d_m)]
    V = jnp.stack(cols, axis=-1)  # (..., 4 rows, 4 cols)
    # Closed-form inverse. The rows (a, S) of V are [E, E] and the rows (b, T) are [O, -O]
    # (v(-p) flips the sign of the odd components), with the 2x2 blocks
    #   E = [[A, 2 pbar], [-e, 0]],  det E = 2 e pbar > 0,
    #   O = [[B3 + g pbar, D3 + g], [e pbar, e]],  det O = -2 e pbar p1 p2 != 0,
    # so c+ = (E^-1 y_even + O^-1 y_odd)/2 and c- = (E^-1 y_even - O^-1 y_odd)/2.
    det_e = 2.0 * e * pbar
    ei = [[z, -1.0 / e], [1.0 / (2.0 * pbar), A / det_e]]  # E^-1
    o11, o12, o21, o22 = B3 + g * pbar, D3 + g, e * pbar, e
    det_o = o11 * o22 - o12 * o21
    oi = [[o22 / det_o, -o12 / det_o], [-o21 / det_o, o11 / det_o]]  # O^-1
    half = 0.5
    rows = []
    for sgn in (1.0, -1.0):  # c+ rows, then c- rows
        for i in range(2):
            # columns in state order (a, b, T, S) = (even0, odd0, odd1, even1)
            rows.append(jnp.stack([half * ei[i][0], sgn * half * oi[i][0],
                                   sgn * half * oi[i][1], half * ei[i][1]], axis=-1))
    Vinv = jnp.stack(rows, axis=-2)
    return ModeBasis(pbar, x, p_hi, p_lo, V, Vinv)


def decay_rate(C11, C33, C13, C55):
    """A smooth lower bound on min Re p (the decay rate of g(qh) in units of qh)."""
    pbar, x, sq, *_ = _roots(*(asarray(v) for v in (C11, C33, C13, C55)))
    soft_hi = pbar + jnp.sqrt(jnp.maximum(x, 0.0) + (0.1 * pbar) ** 2)
    return jnp.minimum(pbar, sq / soft_hi)


def max_rate(C11, C33, C13, C55):
    """max |p| over the four roots (p_hi for real roots, sqrt(p1 p2) for a complex pair)."""
    pbar, x, sq, p_hi, *_ = _roots(*(asarray(v) for v in (C11, C33, C13, C55)))
    return jnp.where(x > 0, p_hi, jnp.sqrt(sq))


def _phi(k, pbar, x, hi, lo):
    """Phi = exp(-k A) as a 2x2 tuple (00, 01, 10, 11) of (nq,) arrays."""
    ec, es = damped_cosh_sinhc(k, pbar, x, hi, lo)
    kes = k * es
    return ec, -kes, -x * kes, ec


# 2x2 matrices as tuples (m00, m01, m10, m11) of arrays and row vectors as (v0, v1): all the
# algebra is elementwise, which XLA fuses (batched 2x2 dot products compile and run slowly)
def _mm(a, b):
    return (a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3],
            a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3])


def _inv(a):
    det = a[0] * a[3] - a[1] * a[2]
    return a[3] / det, -a[1] / det, -a[2] / det, a[0] / det


def _vm(v, a):
    return v[0] * a[0] + v[1] * a[2], v[0] * a[1] + v[1] * a[3]


def _add(a, b):
    return tuple(u + w for u, w in zip(a, b, strict=True))


def _block(Xm, r0, c0):
    """2x2 block of a (4, 4) matrix as a tuple of scalars."""
    return Xm[r0, c0], Xm[r0, c0 + 1], Xm[r0 + 1, c0], Xm[r0 + 1, c0 + 1]


def _floor_subspace(q, floor: str, stiffness=None, support: ModeBasis | None = None):
    """Floor subspace: its four state rows (a, b, T, S) as 2-vectors (tuples of arrays)."""
    z = jnp.zeros_like(q)
    o = jnp.ones_like(q)
    if floor == "rough":
        return (z, z), (z, z), (o, z), (z, o)
    if floor == "frictionless":
        return (o, z), (z, z), (z, z), (z, o)
    if floor == "winkler":
        kx, kz = stiffness
        n1 = jnp.sqrt(q * q + kx * kx)
        n2 = jnp.sqrt(q * q + kz * kz)
        return (q / n1, z), (z, q / n2), (kx / n1, z), (z, kz / n2)
    if floor == "half-space":
        V = support.V
        return tuple((V[i, 0] + z, V[i, 1] + z) for i in range(4))
    raise ValueError(f"unknown floor {floor!r}")  # pragma: no cover - validated by callers


@functools.partial(jax.jit, static_argnames=("floor",))
def stack_transfer(q, thickness, C11, C33, C13, C55, floor="rough", stiffness=None,
                   support=None):
    """g(q): compressive floor stress transform per unit top load for a stack of layers.

    Parameters
    ----------
    q : (nq,) wavenumbers >= 0 (1/length).
    thickness, C11, C33, C13, C55 : (L,) arrays, layers ordered **top first**.
    floor : "rough" | "frictionless" | "winkler" | "half-space" (already validated).
    stiffness : (kx, kz) Winkler stiffness per unit area (traction / displacement) for
        "winkler"; kx >= 0, kz > 0.
    support : (C11, C33, C13, C55) of the elastic half space for "half-space".

    Returns (nq,) float64. For the frictionless floor q = 0 is degenerate (horizontal rigid
    motion); use q > 0 (g(0) = 1 by equilibrium).
    """
    q = asarray(q)
    h = asarray(thickness)[::-1]
    mods = [asarray(v)[::-1] for v in (C11, C33, C13, C55)]
    mb = mode_basis(*mods)
    n_layers = h.shape[0]
    eye = jnp.eye(4)[None]
    X = jnp.concatenate([jnp.einsum("lij,ljk->lik", mb.Vinv[1:], mb.V[:-1]), eye], axis=0) \
        if n_layers > 1 else eye
    sup = None
    if floor == "half-space":
        sup = mode_basis(*(asarray(v).reshape(()) for v in support))
    if floor == "winkler":
        stiffness = tuple(asarray(s) for s in stiffness)
    rows = _floor_subspace(q, floor, stiffness, sup)  # Y: 4 rows of 2-vectors
    V0i = mb.Vinv[0]
    # W = V0^-1 Y, split into the growing (rows 0, 1) and decaying (rows 2, 3) blocks
    W = [tuple(sum(V0i[i, j] * rows[j][c] for j in range(4)) for c in range(2))
         for i in range(4)]
    wi = _inv((W[0][0], W[0][1], W[1][0], W[1][1]))
    R = _mm((W[2][0], W[2][1], W[3][0], W[3][1]), wi)
    F = _vm(rows[3], wi)

    def step(carry, layer):
        R, F = carry
        hj, pbar, x, hi, lo, Xj = layer
        phi = _phi(q * hj, pbar, x, hi, lo)
        R = _mm(_mm(phi, R), phi)
        F = _vm(F, phi)
        Wp = _add(_block(Xj, 0, 0), _mm(_block(Xj, 0, 2), R))
        Wm = _add(_block(Xj, 2, 0), _mm(_block(Xj, 2, 2), R))
        wi = _inv(Wp)
        return (_mm(Wm, wi), _vm(F, wi)), None

    (R, F), _ = jax.lax.scan(jax.checkpoint(step), (R, F), (h, mb.pbar, mb.x, mb.p_hi, mb.p_lo, X))
    Vt = mb.V[-1]
    A = _add(_block(Vt, 2, 0), _mm(_block(Vt, 2, 2), R))
    ai = _inv(A)  # A c = (0, -1)  =>  c = -(ai01, ai11)
    return F[0] * ai[1] + F[1] * ai[3]
