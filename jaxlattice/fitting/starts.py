r"""Starts that do not decide the answer: the scene's constants, then a coarse log scan.

The local solve starts from the best of a few candidates, judged by chi-square with the
amplitude A profiled out (the prediction is linear in A: ``A* = sum p y / e^2 / sum p^2 /
e^2``, clipped to its range) and the other nuisance parameters at their start:

* the given start, or :func:`scene_start`: the scene's own K2/K1 (``k_oblique / k_horizontal``,
  cubic ``k_diagonal / k_nearest``; 1 without a scene), layer factors 1, amplitude 1,
  shift and offset 0; for the transverse model the ratios of the scene's triangular moduli
  (the isotropic nu = 1/4 without a triangular scene);
* for the shape coordinates (log K2/K1, or the log layer coordinates when there are at most
  three), a grid in log space over ratios 1e-2 .. 1e2: 9 points for one coordinate, 7 x 7
  for two, 5 x 5 x 5 for three (inside the box of :mod:`~jaxlattice.fitting.bounds`); for
  nu and for the transverse model's coordinates (log C33/C11, the coupling, log C55/C11;
  ``cauchy``: log C33/C11, log coupling) the same numbers of points evenly spaced over the
  interior of the box (its faces left out), which is narrower than the log scan's span.

Example
-------
>>> from jaxlattice.fitting import models
>>> m = models.make_model("anisotropy", "continuum", nuisance=())
>>> c = scan_candidates(m, models.init_params(m))
>>> len(c), [round(float(v["log_k_ratio"]), 3) for v in c[:2]]
(10, [0.0, -4.605])
"""

from __future__ import annotations

import itertools
import math

import jax.numpy as jnp
import numpy as np

from .. import continuum as jc
from . import models as fm

__all__ = ["scene_start", "scan_candidates", "SCAN_DECADES"]

#: the scan covers shape ratios 10^-SCAN_DECADES .. 10^SCAN_DECADES
SCAN_DECADES = 2.0
_POINTS = {1: 9, 2: 7, 3: 5}


def scene_start(model: fm.FitModel) -> dict:
    """Unconstrained start from the scene's own constants (see the module docstring)."""
    k = 1.0
    sc = model.scene
    if model.kind == "transverse":
        if sc is not None and sc.lattice.kind == "triangular":
            m = jc.triangular_moduli(*sc.springs.family_constants("triangular"))
            c11 = float(m.C11)
            return fm.init_params(model, c33_ratio=float(m.C33) / c11,
                                  c55_ratio=float(m.C55) / c11)
        return fm.init_params(model)
    if model.kind == "anisotropy" and sc is not None and sc.lattice.kind in ("triangular",
                                                                              "cubic"):
        k0, k1 = sc.springs.family_constants(sc.lattice.kind)
        k = k1 / k0 if k0 > 0 and k1 > 0 else 1.0
    return fm.init_params(model, k_ratio=k)


def _box_grid(model: fm.FitModel, th0: dict) -> list[dict]:
    """``th0`` first, then the product grid over the interior of the box of the model's
    scalar shape keys (nu; the transverse model's), ``_POINTS[n]`` per key."""
    from .bounds import theta_bounds

    keys = fm.shape_keys(model)
    lo, hi = theta_bounds(model, ())
    n = _POINTS[len(keys)]
    axes = [np.linspace(float(lo[k]), float(hi[k]), n + 2)[1:-1] for k in keys]
    out = [th0]
    for vals in itertools.product(*axes):
        out.append(dict(th0, **{k: jnp.asarray(float(v), jnp.float64)
                                for k, v in zip(keys, vals, strict=True)}))
    return out


def scan_candidates(model: fm.FitModel, th0: dict) -> list[dict]:
    """``th0`` first, then the grid of the shape coordinates (module docstring); just
    ``[th0]`` when there are more than three.

    >>> from jaxlattice.fitting import models
    >>> t = models.make_model("transverse", "continuum", nuisance=())
    >>> c = scan_candidates(t, models.init_params(t))
    >>> len(c), sorted(c[1]), round(float(c[1]["c13_coupling"]), 4)
    (126, ['c13_coupling', 'log_c33_ratio', 'log_c55_ratio'], -0.6333)
    """
    if model.kind in ("isotropic", "transverse"):
        return _box_grid(model, th0)
    key = fm.shape_key(model)
    v0 = np.atleast_1d(np.asarray(th0[key], float))
    n = v0.size
    if n == 0 or n > 3:
        return [th0]
    span = SCAN_DECADES * math.log(10.0)
    if model.normalised:  # ratios of neighbouring factors over the span: v = Q^T log f
        span = span / max(1.0, float(np.abs(fm._zero_sum_basis(model.n_groups)).sum(1).max()))
    grid = np.linspace(-span, span, _POINTS[n])
    out = [th0]
    for vals in itertools.product(grid, repeat=n):
        th = dict(th0)
        th[key] = jnp.asarray(np.reshape(np.asarray(vals), np.shape(th0[key])), jnp.float64)
        out.append(th)
    return out
