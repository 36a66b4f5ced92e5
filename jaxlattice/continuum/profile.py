"""Floor-stress profiles of a homogeneous slab: the public ``floor_profile`` entry point.

``floor_profile(x, h, moduli, floor, dim)`` is the compressive vertical floor stress per unit
applied force (a downward point force on top of a slab of thickness h) at floor positions x
(2D, per unit length) or radii r (3D, per unit area). It integrates to 1. Method:

1. a transfer function G(q) = g(q h): the closed forms of ``isotropic.py`` when the moduli
   are isotropic (``isotropic(...)``), otherwise the bounded 4x4 propagator
   (``propagator.py``; orthotropic moduli, compliant floors, elastic supports);
2. smoothing, if w > 0: G(q) exp(-q^2 w^2 / 4);
3. the inverse transform (``transforms.py``): Gauss-Legendre panels for an infinite floor,
   the cosine series (2D) or the 2D Fourier series (3D) for side walls at spacing ``width``.

For floor="half-space" (no floor: the stress at depth h in a half space) with w = 0 and no
side walls, the real-space closed forms are used (Flamant, Boussinesq, orthotropic half
plane); ``method="transform"`` forces the numerical route instead.
"""

from __future__ import annotations

import math
import warnings

import jax.numpy as jnp
import numpy as np

from . import isotropic as iso
from ._util import asarray, check_choice, check_positive, is_concrete
from .moduli import as_moduli, triangular_moduli
from .orthotropic import half_plane_profile
from .propagator import decay_rate, stack_transfer
from .smoothing import gaussian_transfer
from .transforms import (
    QuadRule,
    cosine_series,
    fourier_series_2d,
    inverse_fourier_cos,
    inverse_hankel0,
    scaled_nodes,
)

__all__ = [
    "FLOORS",
    "floor_profile",
    "anisotropic_floor_profile",
    "floor_transfer",
    "load_curvature",
]

FLOORS = ("rough", "frictionless", "half-space", "compliant")
METHODS = ("auto", "closed", "transform", "propagator")


def _is_zero(w) -> bool:
    return is_concrete(w) and bool(np.all(np.asarray(w) == 0))


def _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=None):
    """Validate the floor options; return (kind for the propagator, stiffness, support)."""
    check_choice("floor", floor, FLOORS)
    if floor == "compliant":
        if (floor_stiffness is None) == (floor_moduli is None):
            raise ValueError(
                "floor='compliant' needs exactly one of floor_stiffness (Winkler bed: "
                "traction per displacement, a scalar or (k_x, k_z)) or floor_moduli "
                "(an elastic half space below)"
            )
    elif floor_stiffness is not None:
        raise ValueError(f"floor_stiffness is only used with floor='compliant'; floor={floor!r}")
    if floor_moduli is not None and floor not in ("compliant", "half-space"):
        raise ValueError(f"floor_moduli is only used with floor='compliant' or 'half-space'; "
                         f"floor={floor!r}")
    if floor in ("rough", "frictionless"):
        return floor, None, None
    if floor_stiffness is not None:
        ks = floor_stiffness
        if isinstance(ks, (tuple, list)):
            if len(ks) != 2:
                raise ValueError("floor_stiffness must be a scalar or a pair (k_x, k_z)")
            kx, kz = ks
        else:
            kx = kz = ks
        check_positive("floor_stiffness (k_x)", kx, allow_zero=True)
        check_positive("floor_stiffness (k_z)", kz)
        return "winkler", (asarray(kx), asarray(kz)), None
    sup = own if floor_moduli is None else as_moduli(floor_moduli, "floor_moduli", dim)
    return "half-space", None, (sup.C11, sup.C33, sup.C13, sup.C55)


def floor_transfer(q, h, moduli, floor="rough", *, method="auto", floor_stiffness=None,
                   floor_moduli=None, dim=2):
    """G(q) of a homogeneous slab (thickness h) for wavenumbers q >= 0 (no smoothing).

    Same arguments as :func:`floor_profile`. Returns an array like q with G(0) = 1.
    """
    m = as_moduli(moduli, dim=dim)
    check_choice("method", method, METHODS)
    kind, stiff, sup = _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=m)
    q, h = asarray(q), asarray(h)
    closed_ok = m.kind == "isotropic" and floor_stiffness is None and floor_moduli is None
    if method == "closed" and not closed_ok:
        raise ValueError("method='closed' needs isotropic moduli (isotropic(...)) and a rough, "
                         "frictionless or half-space floor without floor_moduli")
    if closed_ok and method in ("auto", "closed", "transform"):
        k = q * h
        if floor == "rough":
            return iso.g_rough(k, m.kappa)
        if floor == "frictionless":
            return iso.g_frictionless(k)
        return iso.g_halfspace(k)
    shape = q.shape
    g = stack_transfer(q.ravel(), h[None], m.C11[None], m.C33[None], m.C13[None],
                       m.C55[None], floor=kind, stiffness=stiff, support=sup)
    return g.reshape(shape)


def _needed_terms(width, length):
    if is_concrete(width, length):
        need = math.ceil(7.0 * float(np.max(np.asarray(width))) / float(
            np.min(np.asarray(length))) + 4)
        return need
    return None


def profile_from_transfer(G_of_q, x, dim, length, *, width=None, w=0.0, quad=None,
                          n_terms=None):
    """Inverse transform of a transfer function (internal, shared with the layered module).

    G_of_q: callable, G at an array of q (shape preserved). length: the decay length s with
    G(q) ~ e^{-q s} (sets the quadrature scale and the number of series terms).
    """
    check_choice("dim", dim, (2, 3))
    check_positive("w", w, allow_zero=True, what="smoothing width")
    x = asarray(x)
    smooth = not _is_zero(w)

    def G(q):
        g = G_of_q(q)
        return g * gaussian_transfer(q, w) if smooth else g

    if width is None:
        rule = QuadRule() if quad is None else QuadRule(*quad)
        q, wq = scaled_nodes(rule, length)
        Gq = G(q)
        if dim == 2:
            return inverse_fourier_cos(Gq, q, wq, x)
        return inverse_hankel0(Gq, q, wq, x)

    check_positive("width", width, what="side-wall spacing L")
    L = asarray(width)
    need = _needed_terms(L, length)
    if n_terms is None:
        n_terms = 512 if dim == 2 else 96
    if need is not None and need > n_terms:
        warnings.warn(f"n_terms={n_terms} may truncate the series for width/decay length "
                      f"{float(L) / float(length):.3g}; about {need} terms are needed",
                      stacklevel=3)
    n = jnp.arange(n_terms)
    if dim == 2:
        qn = 2.0 * jnp.pi * n / L
        q_safe = jnp.where(n == 0, 2.0 * jnp.pi / L, qn)
        Gn = jnp.where(n == 0, 1.0, G(q_safe))
        return cosine_series(Gn, L, x)
    qmn = 2.0 * jnp.pi * jnp.sqrt(n[:, None] ** 2 + n[None, :] ** 2 + 0.0) / L
    zero = (n[:, None] == 0) & (n[None, :] == 0)
    q_safe = jnp.where(zero, 2.0 * jnp.pi / L, qmn)
    Gmn = jnp.where(zero, 1.0, G(q_safe))
    xy = x if (x.ndim >= 2 and x.shape[-1] == 2) else jnp.stack([x, jnp.zeros_like(x)], -1)
    return fourier_series_2d(Gmn, L, xy)


def floor_profile(x, h, moduli, floor="rough", dim=2, *, width=None, w=0.0, method="auto",
                  floor_stiffness=None, floor_moduli=None, quad=None, n_terms=None):
    """Compressive floor stress per unit force below a point load on a slab of thickness h.

    Parameters
    ----------
    x : positions on the floor relative to the load (any shape; 2D: x, 3D: radius r). In 3D
        with ``width`` the profile is not axisymmetric: pass points of shape (..., 2), or a
        1D x for points (x, 0).
    h : slab thickness (> 0), same length unit as x.
    moduli : ``isotropic(nu=...)``, ``triangular_moduli(K1, K2)``, a mapping with C11, C33,
        C13, C55 (or lam, mu / nu [, E] / C11, C12, C44); see ``moduli.as_moduli``.
    floor : "rough" (no slip) | "frictionless" | "half-space" (no floor: the stress at depth
        h in a half space, or an elastic support of ``floor_moduli``) | "compliant" (a Winkler
        bed of ``floor_stiffness`` = traction per displacement, scalar or (k_x, k_z), or an
        elastic half space of ``floor_moduli`` below).
    dim : 2 (plane strain; Fourier transform) or 3 (axisymmetric; Hankel transform).
    width : side-wall spacing L (frictionless side walls, load midway): periodic series.
    w : Gaussian smoothing width (the lattice coarse-graining kernel), >= 0.
    method : "auto" (closed forms where they exist), "closed", "transform" (closed-form
        g, numerical transform even for the half space), "propagator" (4x4 propagator).
    quad : (t_max, n_panels, order) of the Gauss-Legendre panels (default (50, 100, 16)).
    n_terms : number of series terms per direction with ``width`` (default 512 in 2D, 96 in
        3D; a warning is issued when that is too few for width/h).

    Returns
    -------
    Array like x (or x.shape[:-1] for 3D points): sigma_zz on the floor, compression
    positive, per unit force (1/length in 2D, 1/area in 3D). h P(x) depends on x/h only.

    Math: P(x) = 1/(pi h) int_0^inf g(k) cos(k x/h) dk (2D),
    P(r) = 1/(2 pi h^2) int_0^inf g(k) J0(k r/h) k dk (3D), g(0) = 1.

    Example
    -------
    >>> import jax, jax.numpy as jnp, jaxlattice.continuum as jc
    >>> m = jc.isotropic(nu=0.25)
    >>> round(float(jc.floor_profile(0.0, 1.0, m, "rough")), 4)
    0.8105
    >>> dP = jax.grad(lambda h: jc.floor_profile(0.0, h, m, "rough"))(1.0)   # = -P(0)/h
    >>> round(float(dP), 4)
    -0.8105
    """
    check_choice("dim", dim, (2, 3))
    check_choice("method", method, METHODS)
    check_positive("h", h, what="slab thickness")
    m = as_moduli(moduli, dim=dim)
    _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=m)
    x, h = asarray(x), asarray(h)
    plain_half = (floor == "half-space" and floor_moduli is None and width is None
                  and _is_zero(w) and method in ("auto", "closed"))
    if plain_half:
        if m.kind == "isotropic":
            return iso.flamant(x, h) if dim == 2 else iso.boussinesq(x, h)
        if dim == 2:
            return half_plane_profile(x, h, m)
        if method == "closed":
            raise ValueError("method='closed': no closed form for an anisotropic 3D half space")
    if method == "propagator":
        m = m.as_orthotropic()
    beta = 1.0 if m.kind == "isotropic" else decay_rate(m.C11, m.C33, m.C13, m.C55)

    inner = "auto" if method == "propagator" else method

    def G(q):
        return floor_transfer(q, h, m, floor, method=inner, floor_stiffness=floor_stiffness,
                              floor_moduli=floor_moduli, dim=dim)

    return profile_from_transfer(G, x, dim, beta * h, width=width, w=w, quad=quad,
                                 n_terms=n_terms)


def anisotropic_floor_profile(x, h, k_ratio, floor="rough", **kwargs):
    """2D floor profile of a triangular-lattice slab with K2/K1 = ``k_ratio`` (one call).

    Same as ``floor_profile(x, h, triangular_moduli(1.0, k_ratio), floor, dim=2, **kwargs)``;
    the profile depends only on the ratio. Differentiable in k_ratio.
    """
    check_positive("k_ratio", k_ratio, what="K2/K1")
    return floor_profile(x, h, triangular_moduli(1.0, k_ratio), floor, 2, **kwargs)


def load_curvature(h, moduli, floor="rough", dim=2, **kwargs):
    """Curvature d^2 P / dx^2 at the load position, x = 0 (r = 0 in 3D).

    Negative: single peak over the load; positive: a dip, hence two (2D) or a ring (3D) of
    maxima. Computed from the transform: -(1/pi) int q^2 G dq (2D),
    -(1/(4 pi)) int q^3 G dq (3D). Accepts the keyword arguments of :func:`floor_profile`
    except ``width``.
    """
    m = as_moduli(moduli, dim=dim)
    h = asarray(h)
    method = kwargs.pop("method", "auto")
    w = kwargs.pop("w", 0.0)
    quad = kwargs.pop("quad", None)
    if method == "propagator":
        m = m.as_orthotropic()
        method = "auto"
    beta = 1.0 if m.kind == "isotropic" else decay_rate(m.C11, m.C33, m.C13, m.C55)
    rule = QuadRule() if quad is None else QuadRule(*quad)
    q, wq = scaled_nodes(rule, beta * h)
    G = floor_transfer(q, h, m, floor, method=method, dim=dim, **kwargs) * gaussian_transfer(q, w)
    if dim == 2:
        return -jnp.sum(wq * q**2 * G) / jnp.pi
    return -jnp.sum(wq * q**3 * G) / (4.0 * jnp.pi)
