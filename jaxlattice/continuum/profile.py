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

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check
from . import isotropic as iso
from ._util import asarray, check_choice, check_positive, is_concrete
from .moduli import as_moduli, triangular_moduli
from .orthotropic import half_plane_profile
from .propagator import decay_rate, max_rate, stack_transfer
from .smoothing import gaussian_transfer
from .transforms import (
    QuadRule,
    annulus_edges,
    bin_transfer,
    cosine_series,
    fourier_series_2d,
    inverse_fourier_cos,
    inverse_hankel0,
    inverse_hankel0_annulus,
    rule_nodes,
    scale_nodes,
)

__all__ = [
    "FLOORS",
    "floor_profile",
    "anisotropic_floor_profile",
    "floor_transfer",
    "load_curvature",
    "suggest_quad",
    "rule_for",
]

#: floor conditions of the slab solutions (``half-space``: no floor, the Flamant / Boussinesq
#: limit; ``compliant``: a Winkler floor of given stiffness)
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


def _closed_ok(m, floor_stiffness, floor_moduli):
    return m.kind == "isotropic" and floor_stiffness is None and floor_moduli is None


def _transfer(q, h, m, floor, kind, stiff, sup, closed):
    """G(q) without validation (shared by the public functions and the jitted cores)."""
    if closed:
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


def floor_transfer(q, h, moduli, floor="rough", *, method="auto", floor_stiffness=None,
                   floor_moduli=None, dim=2):
    """G(q) of a homogeneous slab (thickness h) for wavenumbers q >= 0 (no smoothing).

    Same arguments as :func:`floor_profile`. Returns an array like q with G(0) = 1 (for the
    frictionless floor through the propagator use q > 0: q = 0 is degenerate there).
    """
    m = as_moduli(moduli, dim=dim)
    check_choice("method", method, METHODS)
    kind, stiff, sup = _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=m)
    closed_ok = _closed_ok(m, floor_stiffness, floor_moduli)
    if method == "closed" and not closed_ok:
        raise ValueError("method='closed' needs isotropic moduli (isotropic(...)) and a rough, "
                         "frictionless or half-space floor without floor_moduli")
    closed = closed_ok and method in ("auto", "closed", "transform")
    return _transfer(asarray(q), asarray(h), m, floor, kind, stiff, sup, closed)


def _needed_terms(width, length):
    """Series terms for G(2 pi n / L) to reach e^{-44}: n > 7 L / s (None if traced)."""
    if is_concrete(width, length):
        return math.ceil(7.0 * float(np.max(np.asarray(width))) / float(
            np.min(np.asarray(length))) + 4)
    return None


def check_series(width, length, n_terms, dim):
    """Validate ``width``; return the number of series terms (warn if too few)."""
    if width is None:
        return None
    check_positive("width", width, what="side-wall spacing L")
    if n_terms is None:
        n_terms = 512 if dim == 2 else 96
    if int(n_terms) < 2:
        raise ValueError(f"n_terms must be >= 2; got {n_terms}")
    need = _needed_terms(width, length)
    if need is not None and need > n_terms:
        warnings.warn(f"n_terms={n_terms} may truncate the series for width/decay length "
                      f"{float(np.max(np.asarray(width))) / float(np.min(np.asarray(length))):.3g}"
                      f"; about {need} terms are needed", stacklevel=3)
    return int(n_terms)


def inverse(Gs, x, dim, length, width, nodes, *, n_terms, bin=0.0):
    """Inverse transform of the (smoothed) transfer function Gs (callable of q), no validation.

    length: the decay length s with G(q) ~ e^{-q s} (sets the quadrature scale).
    ``width`` None: infinite floor, ``nodes`` = (t, wt) of the panel rule on t = q s;
    otherwise the periodic series with n_terms (``nodes`` unused). ``bin`` > 0: the mean over
    bins of that width centred on x, exactly in the transform (2D: the factor
    ``bin_transfer``; 3D, infinite floor: the annuli of ``annulus_edges`` around the radii
    ``x``, ``inverse_hankel0_annulus``).

    Not jitted itself: Gs (the expensive part: closed forms or the propagator) and the
    transforms are jitted separately, so a new x (shape) only recompiles the cheap transform.
    """
    x = asarray(x)
    binned = bin > 0
    if width is None:
        q, wq = scale_nodes(*nodes, length)
        Gq = Gs(q)
        if dim == 2:
            return inverse_fourier_cos(Gq * bin_transfer(q, bin) if binned else Gq, q, wq, x)
        if binned:
            return inverse_hankel0_annulus(Gq, q, wq, *annulus_edges(x, bin))
        return inverse_hankel0(Gq, q, wq, x)
    L = asarray(width)
    q_safe = _series_q(L, n_terms=n_terms, dim=dim)  # q = 0 replaced (G_0 = 1 exactly)
    Gn = _series_g0(Gs(q_safe))
    if dim == 2:
        if binned:  # the n = 0 term (q_safe is not 0 there) keeps its factor 1
            f = bin_transfer(q_safe, bin)
            Gn = Gn * f.at[0].set(1.0)
        return cosine_series(Gn, L, x)
    xy = x if (x.ndim >= 2 and x.shape[-1] == 2) else jnp.stack([x, jnp.zeros_like(x)], -1)
    return fourier_series_2d(Gn, L, xy)


@functools.partial(jax.jit, static_argnames=("n_terms", "dim"))
def _series_q(L, *, n_terms, dim):
    """Series wavenumbers 2 pi n / L (2D) or 2 pi |(m, n)| / L (3D), with q = 0 replaced by
    2 pi / L (its value is overwritten by G_0 = 1: no 0/0 anywhere, also in gradients)."""
    n = jnp.arange(n_terms)
    if dim == 2:
        return jnp.where(n == 0, 1.0, n) * (2.0 * jnp.pi / L)
    r = jnp.sqrt(n[:, None] ** 2 + n[None, :] ** 2 + 0.0)
    return jnp.where(r == 0, 1.0, r) * (2.0 * jnp.pi / L)


@jax.jit
def _series_g0(G):
    """Set the q = 0 coefficient to G(0) = 1 (the load)."""
    return G.at[(0,) * G.ndim].set(1.0)


@functools.partial(jax.jit, static_argnames=("floor", "kind", "closed", "smooth"))
def _homog_G(q, h, m, w, stiff, sup, *, floor, kind, closed, smooth):
    """G(q) exp(-q^2 w^2/4) of a homogeneous slab (jitted; independent of x)."""
    g = _transfer(q, h, m, floor, kind, stiff, sup, closed)
    return g * gaussian_transfer(q, w) if smooth else g


@functools.partial(jax.jit, static_argnames=("dim",))
def _half_space_closed(x, h, m, *, dim):
    if m.kind == "isotropic":
        return iso.flamant(x, h) if dim == 2 else iso.boussinesq(x, h)
    return half_plane_profile(x, h, m)


def _homog_core(x, h, m, w, width, stiff, sup, nodes, *, floor, kind, dim, closed, plain_half,
                smooth, n_terms, bin=0.0):
    if plain_half:
        return _half_space_closed(x, h, m, dim=dim)
    beta = 1.0 if m.kind == "isotropic" else decay_rate(m.C11, m.C33, m.C13, m.C55)

    def Gs(q):
        return _homog_G(q, h, m, w, stiff, sup, floor=floor, kind=kind, closed=closed,
                        smooth=smooth)

    return inverse(Gs, x, dim, beta * h, width, nodes, n_terms=n_terms, bin=bin)


def check_bin(bin, dim, width) -> float:
    """The bin width of a profile (a float >= 0; 0: point values), or a ValueError: a 3D
    profile with side walls is not axisymmetric, so it has no annuli."""
    b = _check.number("bin (the bin width; 0: point values)", bin, nonneg=True)
    if b > 0 and dim == 3 and width is not None:
        raise ValueError("bin (annular bins) needs the infinite floor in 3D (width=None): "
                         "with side walls the profile is not axisymmetric")
    return b


def _reach_of(x, b: float):
    """The largest distance from the load a profile (binned with width b) samples."""
    return jnp.abs(asarray(x)) + 0.5 * b if b > 0 else x


def _quad_key(quad):
    if quad is None:
        return None
    rule = QuadRule(*quad)
    if rule.t_max <= 0 or rule.n_panels < 1 or rule.order < 1 or rule.n_graded < 0:
        raise ValueError("quad must be (t_max > 0, n_panels >= 1, order >= 1[, n_graded >= 0]);"
                         f" got {quad}")
    return QuadRule(float(rule.t_max), int(rule.n_panels), int(rule.order), int(rule.n_graded))


MIN_PANELS = 32
MAX_PANELS = 32768
GRADED = 16  # geometric panels towards q = 0 for the propagator paths (+256 nodes)
PHASE_PER_PANEL = 8.0


def rule_for(x, length, feature_length, t_max=50.0, order=16, n_graded=0):
    """The Gauss-Legendre panel rule for profile points x (None where values are traced).

    In t = q s (s = ``length``, the decay length of G) the integrand oscillates with
    frequency up to F = max(feature_length, max|x|) / s, where feature_length = sum_j
    |p|_max,j h_j is the fastest variation of G itself (strong anisotropy: sharp peaks or
    a wide skirt). Panels are made narrow enough that the phase across one stays below
    8 rad (16 nodes then integrate to ~1e-16): n_panels = t_max F / 8, rounded up to
    32 * 2^j (so that nearby parameter values share one compilation), at least 32 (enough
    for |x| <= 5 s: measured error 1e-15, see experiments/results/bench_continuum.md) and at
    most 32768 (with a warning). ``n_graded`` geometric panels refine the first one towards
    q = 0 (used for layered media, where a stiff layer on soft ones acts as a plate whose
    bending length far exceeds the thickness). Without concrete values the default
    ``QuadRule()`` (100 panels: |x| <= 16 s) is used.
    """
    if not is_concrete(length, feature_length):
        return None
    s = float(np.min(np.asarray(length)))
    X = float(np.max(np.abs(np.asarray(x)))) if is_concrete(x) and np.size(x) else 15.0 * s
    F = max(float(np.max(np.asarray(feature_length))), X) / s
    need = math.ceil(t_max * F / PHASE_PER_PANEL)
    n = MIN_PANELS
    while n < need and n < MAX_PANELS:
        n *= 2
    n = min(n, MAX_PANELS)
    if need > MAX_PANELS:
        warnings.warn(f"the profile needs ~{need:.3g} quadrature panels (max |x|/s = {X / s:.3g}, "
                      f"feature length/s = {F:.3g}); using {MAX_PANELS}: expect reduced "
                      "accuracy at the largest |x|", stacklevel=3)
    return QuadRule(float(t_max), n, int(order), int(n_graded))


def suggest_quad(x, h, moduli):
    """The rule ``floor_profile`` picks automatically (pass it explicitly under jit / grad,
    where the moduli are traced and the automatic choice falls back to ``QuadRule()``)."""
    m = as_moduli(moduli)
    h = asarray(h)
    if m.kind == "isotropic":
        return rule_for(x, h, h)
    return rule_for(x, decay_rate(m.C11, m.C33, m.C13, m.C55) * h,
                    max_rate(m.C11, m.C33, m.C13, m.C55) * h)


def floor_profile(x, h, moduli, floor="rough", dim=2, *, width=None, w=0.0, method="auto",
                  floor_stiffness=None, floor_moduli=None, quad=None, n_terms=None, bin=0.0):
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
    quad : (t_max, n_panels, order) of the Gauss-Legendre panels on t = q s in [0, t_max],
        s = h (isotropic) or beta h (beta = the smallest decay rate). Default: chosen from
        max|x| and the moduli (``rule_for``: from 32 panels of 16 nodes for |x| <= 5 s);
        under jit / grad with traced moduli the default 100 panels (|x| <= 16 s, moderate
        anisotropy) are used: pass ``quad=suggest_quad(x, h, moduli)`` for strong anisotropy.
    n_terms : number of series terms per direction with ``width`` (default 512 in 2D, 96 in
        3D; a warning is issued when that is too few for width/h).
    bin : > 0: the mean of the profile over bins of that width centred on x, exact in the
        transform (what a sensor of finite size, or floor forces summed in bins, measure):
        2D the interval ``|x' - x| <= bin/2``, the transform times ``sinc(q bin / 2)``; 3D
        the area-weighted mean over the annulus ``max(r - bin/2, 0) <= r' <= r + bin/2``
        (``transforms.annulus_edges``; J0 becomes ``2 (r2 J1(q r2) - r1 J1(q r1)) / (q
        (r2^2 - r1^2))``; the infinite floor only). Default 0: point values.

    Returns
    -------
    Array like x (or x.shape[:-1] for 3D points): sigma_zz on the floor, compression
    positive, per unit force (1/length in 2D, 1/area in 3D). h^(D-1) P depends on x/h only.

    Math: P(x) = 1/(pi h) int_0^inf g(k) cos(k x/h) dk (2D),
    P(r) = 1/(2 pi h^2) int_0^inf g(k) J0(k r/h) k dk (3D), g(0) = 1. The transfer function
    and the transform are jitted separately (a new x only recompiles the cheap transform);
    inside your own ``jit``, ``vmap`` or ``grad`` everything is traced like any JAX function.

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
    check_positive("w", w, allow_zero=True, what="smoothing width")
    b = check_bin(bin, dim, width)
    m = as_moduli(moduli, dim=dim)
    kind, stiff, sup = _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=m)
    smooth = not _is_zero(w)
    closed_ok = _closed_ok(m, floor_stiffness, floor_moduli)
    plain_half = (floor == "half-space" and floor_moduli is None and width is None
                  and not smooth and b == 0 and method in ("auto", "closed")
                  and (m.kind == "isotropic" or dim == 2))
    if method == "closed" and not (closed_ok or plain_half):
        raise ValueError("method='closed' needs isotropic moduli (isotropic(...)) and a rough, "
                         "frictionless or half-space floor without floor_moduli (or a 2D "
                         "half plane)")
    if method == "propagator":
        m = m.as_orthotropic()
    closed = closed_ok and method != "propagator"
    h_traced = not is_concrete(h)
    h = asarray(h)
    length = h if m.kind == "isotropic" else decay_rate(m.C11, m.C33, m.C13, m.C55) * h
    n_terms = check_series(width, length, n_terms, dim)
    x = asarray(_check.array("x", x) if is_concrete(x) else x)
    far = None
    if width is None and not plain_half and is_concrete(x, length) and np.size(x):
        # beyond what the finest quadrature resolves the transform returns noise: there a
        # slab's profile (exponentially decaying) is 0 to double precision; a half space's
        # (algebraic) is not known, NaN
        reach = MAX_PANELS * PHASE_PER_PANEL / 50.0 * float(np.min(np.asarray(length)))
        far = np.abs(np.asarray(x)) + 0.5 * b > reach
    xq = x if far is None or not far.any() else jnp.where(far, 0.0, x)
    if quad is None and width is None and not plain_half:
        quad = suggest_quad(_reach_of(xq, b), h, m)
    nodes = rule_nodes(_quad_key(quad)) if width is None and not plain_half else None
    out = _homog_core(xq, h, m, asarray(w), None if width is None else asarray(width),
                      stiff, sup, nodes, floor=floor, kind=kind, dim=dim, closed=closed,
                      plain_half=plain_half, smooth=smooth, n_terms=n_terms, bin=b)
    if far is not None and far.any():
        slab = floor in ("rough", "frictionless", "compliant") and floor_moduli is None
        out = jnp.where(far, 0.0 if slab else jnp.nan, out)
    if h_traced:  # a traced thickness cannot be refused: NaN unless it is positive
        out = out * jnp.where(_check.valid(h, positive=True), 1.0, jnp.nan)
    return out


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
    -(1/(4 pi)) int q^3 G dq (3D). Keyword arguments: ``method``, ``w``, ``quad``,
    ``floor_stiffness``, ``floor_moduli`` as in :func:`floor_profile`.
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
    q, wq = scale_nodes(*rule_nodes(_quad_key(quad)), beta * h)
    G = floor_transfer(q, h, m, floor, method=method, dim=dim, **kwargs) * gaussian_transfer(q, w)
    if dim == 2:
        return -jnp.sum(wq * q**2 * G) / jnp.pi
    return -jnp.sum(wq * q**3 * G) / (4.0 * jnp.pi)
