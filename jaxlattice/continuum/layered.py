"""Layered slabs: a stack of (thickness, moduli) layers on a rigid, compliant or elastic floor.

``layered_floor_profile(x, layers, floor)`` is the compressive floor stress per unit force
below a point load on top of the stack (top layer first). Each layer is isotropic or
orthotropic; the layers are joined perfectly (displacement and traction continuous). The
transfer function of the stack comes from the bounded propagator (``propagator.py``), the
profile from the same inverse transforms as :func:`floor_profile` (2D Fourier or 3D Hankel,
periodic side walls with ``width``, Gaussian smoothing with ``w``).

Floors: "rough", "frictionless", "compliant" (a Winkler bed, ``floor_stiffness`` = traction
per displacement in both directions or (k_x, k_z); or an elastic half space of
``floor_moduli``), "half-space" (an elastic half space of ``floor_moduli``, by default the
bottom layer's moduli, i.e. the bottom layer continued downwards).

The paper's remark (Goldenberg & Goldhirsch 2002, last paragraph) is reproduced by this
module: with the same total thickness, the floor profile is wider or narrower than the
homogeneous one depending on how the moduli vary with depth, and it widens as the support
gets softer (see tests/continuum/test_continuum_layered.py).

Example
-------
>>> import jax.numpy as jnp, jaxlattice.continuum as jc
>>> soft, stiff = jc.isotropic(nu=0.25, E=0.1), jc.isotropic(nu=0.25, E=10.0)
>>> x = jnp.array([0.0])
>>> p1 = jc.layered_floor_profile(x, [(0.5, stiff), (0.5, soft)])    # stiff on soft
>>> p2 = jc.layered_floor_profile(x, [(0.5, soft), (0.5, stiff)])    # soft on stiff
>>> bool(p1[0] < p2[0])                                              # stiff cap spreads
True
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp

from ._util import asarray, check_choice, check_positive, is_concrete
from .moduli import Moduli, as_moduli
from .profile import (
    GRADED,
    _floor_spec,
    _is_zero,
    _quad_key,
    _reach_of,
    check_bin,
    check_series,
    inverse,
    rule_for,
)
from .propagator import decay_rate, max_rate, stack_transfer
from .smoothing import gaussian_transfer
from .transforms import rule_nodes

__all__ = ["layered_floor_profile", "layered_transfer", "layers_from_factors", "stack_layers",
           "suggest_layered_quad"]

LAYERED_FLOORS = ("rough", "frictionless", "compliant", "half-space")


def stack_layers(layers, dim: int = 2):
    """(thickness (L,), Moduli with (L,) leaves) from the accepted ``layers`` forms.

    Accepted: a sequence of (thickness, moduli) pairs, top first; or a pair
    (thicknesses (L,), Moduli whose leaves have shape (L,)) ("stacked" form, jit/vmap
    friendly); a single (thickness, moduli) pair is one layer.
    """
    if (isinstance(layers, (tuple, list)) and len(layers) == 2
            and isinstance(layers[1], (Moduli, Mapping))):
        h = asarray(layers[0])
        m = as_moduli(layers[1], "layers moduli", dim)
        if h.ndim == 0:
            h = h[None]
            m = Moduli(*(asarray(v)[None] for v in (m.C11, m.C33, m.C13, m.C55)), kind=m.kind)
        mods = [jnp.broadcast_to(asarray(v), h.shape) for v in (m.C11, m.C33, m.C13, m.C55)]
        out = h, Moduli(*mods, kind=m.kind)
    elif isinstance(layers, Sequence) and len(layers) > 0:
        hs, cs = [], []
        for i, item in enumerate(layers):
            if not (isinstance(item, (tuple, list)) and len(item) == 2):
                raise ValueError(f"layers[{i}] must be a (thickness, moduli) pair; got {item!r}")
            hs.append(asarray(item[0]))
            m = as_moduli(item[1], f"layers[{i}] moduli", dim)
            cs.append([asarray(v) for v in (m.C11, m.C33, m.C13, m.C55)])
        h = jnp.stack(hs)
        mods = [jnp.stack([c[j] for c in cs]) for j in range(4)]
        out = h, Moduli(*mods, kind="orthotropic")
    else:
        raise ValueError("layers must be a non-empty sequence of (thickness, moduli) pairs, "
                         "top first, or a pair (thicknesses (L,), Moduli with (L,) leaves)")
    h = out[0]
    if h.ndim != 1:
        raise ValueError(f"layer thicknesses must form a 1D array; got shape {h.shape}")
    check_positive("layer thickness", h)
    return out


def layers_from_factors(thickness, moduli, factors, bottom_first=True):
    """Equal sublayers of a slab of total ``thickness``, moduli scaled by ``factors``.

    Returns the stacked form (thicknesses, Moduli) **top first**, ready for
    :func:`layered_floor_profile`. ``bottom_first=True`` (default) reads ``factors`` like the
    scene file's ``layer_factors``: index 0 is the layer at the floor.
    """
    check_positive("thickness", thickness)
    f = asarray(factors)
    if f.ndim != 1 or f.shape[0] < 1:
        raise ValueError(f"factors must be a non-empty 1D sequence; got shape {f.shape}")
    check_positive("factors", f)
    if bottom_first:
        f = f[::-1]
    m = as_moduli(moduli)
    n = f.shape[0]
    h = jnp.full((n,), asarray(thickness) / n)
    return h, Moduli(m.C11 * f, m.C33 * f, m.C13 * f, m.C55 * f, kind="orthotropic")


def _beta_length(h, m):
    return jnp.sum(h * decay_rate(m.C11, m.C33, m.C13, m.C55))


def _feature_length(h, m):
    return jnp.sum(h * max_rate(m.C11, m.C33, m.C13, m.C55))


def suggest_layered_quad(x, layers):
    """The quadrature rule ``layered_floor_profile`` picks (see ``profile.rule_for``)."""
    h, m = stack_layers(layers)
    return rule_for(x, _beta_length(h, m), _feature_length(h, m), n_graded=GRADED)


def layered_transfer(q, layers, floor="rough", *, floor_stiffness=None, floor_moduli=None,
                     dim=2):
    """G(q) of the stack (q: any shape, >= 0; frictionless floor: q > 0). G(0) = 1."""
    if floor not in LAYERED_FLOORS:
        _floor_spec(floor, None, None, dim)  # raises the standard message
    h, m = stack_layers(layers, dim)
    bottom = Moduli(m.C11[-1], m.C33[-1], m.C13[-1], m.C55[-1])
    kind, stiff, sup = _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=bottom)
    q = asarray(q)
    g = stack_transfer(q.ravel(), h, m.C11, m.C33, m.C13, m.C55, floor=kind, stiffness=stiff,
                       support=sup)
    return g.reshape(q.shape)


def layered_floor_profile(x, layers, floor="rough", dim=2, *, floor_stiffness=None,
                          floor_moduli=None, width=None, w=0.0, quad=None, n_terms=None,
                          bin=0.0):
    """Compressive floor stress per unit force below a point load on a layered slab.

    Parameters
    ----------
    x : floor positions (2D) / radii (3D) relative to the load, any shape (3D with width:
        points (..., 2) or x along the axis).
    layers : sequence of (thickness, moduli) pairs, **top first** (moduli as accepted by
        ``floor_profile``), or the stacked form (thicknesses (L,), Moduli with (L,) leaves).
    floor : "rough" | "frictionless" | "compliant" | "half-space" (see module docstring).
    floor_stiffness, floor_moduli : the compliant floor / elastic support.
    dim, width, w, quad, n_terms, bin : as in :func:`floor_profile` (``bin`` > 0: the mean
        over bins, 2D intervals or 3D annuli, exact in the transform).

    Returns an array like x, per unit force (integrates to 1), compression positive.
    Differentiable with respect to every thickness and modulus (and floor stiffness,
    floor moduli, width, w).

    Example
    -------
    >>> import jax.numpy as jnp, jaxlattice.continuum as jc
    >>> m = jc.isotropic(nu=0.25)
    >>> p = jc.layered_floor_profile(jnp.array([0.0]), [(0.5, m), (0.5, m)], "rough")
    >>> round(float(p[0]), 4)                                         # = one layer of h = 1
    0.8105
    """
    h, m = stack_layers(layers, dim)
    if floor not in LAYERED_FLOORS:
        _floor_spec(floor, None, None, dim)
    bottom = Moduli(m.C11[-1], m.C33[-1], m.C13[-1], m.C55[-1])
    kind, stiff, sup = _floor_spec(floor, floor_stiffness, floor_moduli, dim, own=bottom)
    check_choice("dim", dim, (2, 3))
    check_positive("w", w, allow_zero=True, what="smoothing width")
    b = check_bin(bin, dim, width)
    length = _beta_length(h, m)
    n_terms = check_series(width, length, n_terms, dim)
    if quad is None and width is None:
        quad = rule_for(_reach_of(x, b) if is_concrete(x) else x, length,
                        _feature_length(h, m), n_graded=GRADED)
    nodes = rule_nodes(_quad_key(quad)) if width is None else None
    return _layered_core(asarray(x), h, m, asarray(w), None if width is None else asarray(width),
                         stiff, sup, nodes, kind=kind, dim=dim, smooth=not _is_zero(w),
                         n_terms=n_terms, bin=b)


@functools.partial(jax.jit, static_argnames=("kind", "smooth"))
def _layered_G(q, h, m, w, stiff, sup, *, kind, smooth):
    """G(q) exp(-q^2 w^2/4) of the stack (jitted; independent of x)."""
    g = stack_transfer(q.ravel(), h, m.C11, m.C33, m.C13, m.C55, floor=kind, stiffness=stiff,
                       support=sup).reshape(q.shape)
    return g * gaussian_transfer(q, w) if smooth else g


def _layered_core(x, h, m, w, width, stiff, sup, nodes, *, kind, dim, smooth, n_terms,
                  bin=0.0):
    def Gs(q):
        return _layered_G(q, h, m, w, stiff, sup, kind=kind, smooth=smooth)

    return inverse(Gs, x, dim, _beta_length(h, m), width, nodes, n_terms=n_terms, bin=bin)
