r"""The range of every fitted parameter: one table, and the box it makes for the optimiser.

=====================  ==========================  ==========================================
physical parameter     range                       why
=====================  ==========================  ==========================================
``k_ratio``            [1e-3, 1e3]                 K2/K1: beyond, one spring family carries
                                                   nothing and the profile stops changing
``layer_factors``      [1e-3, 1e3] (each)          the same for a layer group's moduli (on
                                                   a rigid floor: the normalised factors,
                                                   geometric mean 1)
``amplitude``          [1e-3, 1e3]                 calibration A of the stress
``thickness_offset``   [-h_min/2, h_min/2] (d)     dh, h_min the thinnest curve's h
``shift``              [-h_min/2, h_min/2] (d)     x0 of the load
``nu``                 [-0.95, 0.495]              the isotropic Poisson ratio: positive-
                                                   definite moduli need -1 < nu < 1/2 (the
                                                   limits, where a modulus vanishes, left out)
=====================  ==========================  ==========================================

The optimiser works on the unconstrained coordinates of :mod:`~jaxlattice.fitting.models`
(log K2/K1, log A, the log factors or, on a rigid floor, their coordinates v on the sum-zero
subspace: log f = Q v with Q orthonormal ``(G, G-1)``). Log ranges are boxes directly; for
the normalised factors the box is ``|v_j| <= log(1e3) / max_g sum_j |Q_gj|``, the largest box
whose every point keeps every factor in range (exactly the range for G = 2). The engines
cannot leave the box (trust-region reflective: bounds; Levenberg-Marquardt: a smooth map of
the box; optax: projection). A fit that ends on a face of the box has status ``at_bound``.

Example
-------
>>> from jaxlattice.fitting import models, bounds
>>> lo, hi = bounds.theta_bounds(models.make_model("anisotropy", "continuum", nuisance=()), ())
>>> round(float(lo["log_k_ratio"]), 4), round(float(hi["log_k_ratio"]), 4)
(-6.9078, 6.9078)
"""

from __future__ import annotations

import math

import numpy as np

from . import models as fm

__all__ = ["RANGES", "theta_bounds", "at_bound", "range_text"]

#: physical ranges; a ``None`` bound is ``h_min / 2`` (d) of the fitted curves, signed
RANGES = {"k_ratio": (1e-3, 1e3), "layer_factors": (1e-3, 1e3), "amplitude": (1e-3, 1e3),
          "thickness_offset": (None, None), "shift": (None, None), "nu": (-0.95, 0.495)}
_LOG = {"log_k_ratio": "k_ratio", "log_amplitude": "amplitude"}
#: a coordinate within this fraction of its box's width from a face is at the bound
AT_BOUND_RTOL = 1e-6


def _length_bound(curves) -> float:
    hs = [c.h for c in curves]
    return 0.5 * min(hs) if hs else 1.0


def range_text(name: str, curves=()) -> str:
    """``"[lo, hi]"`` of the physical parameter ``name`` for these curves."""
    lo, hi = RANGES[name]
    if lo is None:
        b = _length_bound(curves)
        return f"[{-b:.3g}, {b:.3g}] d"
    return f"[{lo:g}, {hi:g}]"


def theta_bounds(model: fm.FitModel, curves) -> tuple[dict, dict]:
    """(lower, upper) bounds of the unconstrained parameters, dicts shaped like
    :func:`~jaxlattice.fitting.models.init_params` (see the module docstring)."""
    th = fm.init_params(model)
    lo, hi = {}, {}
    for key, v in th.items():
        shape = np.shape(v)
        if key in _LOG:
            a, b = RANGES[_LOG[key]]
            lo[key], hi[key] = np.full(shape, math.log(a)), np.full(shape, math.log(b))
        elif key == "log_factors":
            a, b = RANGES["layer_factors"]
            if model.normalised:
                q = fm._zero_sum_basis(model.n_groups)
                box = math.log(b) / max(float(np.abs(q).sum(1).max(initial=0.0)), 1e-300)
                lo[key], hi[key] = np.full(shape, -box), np.full(shape, box)
            else:
                lo[key], hi[key] = np.full(shape, math.log(a)), np.full(shape, math.log(b))
        elif key == "nu":  # a box on the value itself
            lo[key], hi[key] = (np.full(shape, float(v)) for v in RANGES["nu"])
        else:  # thickness_offset, shift (d)
            L = _length_bound(curves)
            lo[key], hi[key] = np.full(shape, -L), np.full(shape, L)
    return lo, hi


def at_bound(x, lo, hi, rtol: float = AT_BOUND_RTOL) -> np.ndarray:
    """Boolean mask ``(P,)``: flat coordinates within ``rtol`` of the box width of a face."""
    x, lo, hi = (np.asarray(a, float) for a in (x, lo, hi))
    tol = rtol * (hi - lo)
    return (x <= lo + tol) | (x >= hi - tol)
