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
``c33_ratio``          [0.05, 20]                  C33/C11 (transverse model): within, the
                                                   jitted profile (the continuum's default
                                                   quadrature under tracing, 100 panels) is
                                                   exact to 3e-5 of its peak for |x| <= 4 h
                                                   at every point of the box (at the corners
                                                   of [0.01, 100] it is off by up to 50 %)
``c55_ratio``          [0.05, 20]                  C55/C11 (3D: C44/C11), the same reason
``c13_coupling``       [-0.95, 0.95]               t = C13/sqrt(C11 C33): positive definite
                                                   needs |t| < 1 (C11 C33 > C13^2); the 5 %
                                                   margin keeps C11 C33 - C13^2 >= 0.0975
                                                   C11 C33 and the quadrature exact (at
                                                   |t| = 0.99 it is off by 2 %, even with
                                                   the ratios in [0.1, 10]); C13/C11 =
                                                   t sqrt(c33_ratio) is derived, so every
                                                   point of the box is positive definite;
                                                   with ``cauchy`` (C13 = C55 = t sqrt(C11
                                                   C33) > 0) t in [0.05, 0.95], in log:
                                                   C55/C11 from 0.011 to 4.2, the profile
                                                   exact to 5e-11 over that box
=====================  ==========================  ==========================================

The optimiser works on the unconstrained coordinates of :mod:`~jaxlattice.fitting.models`
(log K2/K1, log A, the log factors or, on a rigid floor, their coordinates v on the sum-zero
subspace: log f = Q v with Q orthonormal ``(G, G-1)``; nu and the transverse model's coupling
t on their values, log C33/C11 and log C55/C11, with ``cauchy`` log t). Log ranges are
boxes directly; for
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
>>> lo, hi = bounds.theta_bounds(models.make_model("transverse", nuisance=()), ())
>>> sorted(lo), float(lo["c13_coupling"]), float(hi["c13_coupling"])
(['c13_coupling', 'log_c33_ratio', 'log_c55_ratio'], -0.95, 0.95)
"""

from __future__ import annotations

import math

import numpy as np

from . import models as fm

__all__ = ["RANGES", "theta_bounds", "at_bound", "range_text"]

#: physical ranges; a ``None`` bound is ``h_min / 2`` (d) of the fitted curves, signed
RANGES = {"k_ratio": (1e-3, 1e3), "layer_factors": (1e-3, 1e3), "amplitude": (1e-3, 1e3),
          "thickness_offset": (None, None), "shift": (None, None), "nu": (-0.95, 0.495),
          "c33_ratio": (0.05, 20.0), "c55_ratio": (0.05, 20.0), "c13_coupling": (-0.95, 0.95),
          "c13_coupling_cauchy": (0.05, 0.95)}
_LOG = {"log_k_ratio": "k_ratio", "log_amplitude": "amplitude", "log_c33_ratio": "c33_ratio",
        "log_c55_ratio": "c55_ratio", "log_c13_coupling": "c13_coupling_cauchy"}
#: parameters bounded on their value (a box on the value itself)
_LINEAR = ("nu", "c13_coupling")
#: a coordinate within this fraction of its box's width from a face is at the bound
AT_BOUND_RTOL = 1e-6


def _length_bound(curves) -> float:
    hs = [c.h for c in curves]
    return 0.5 * min(hs) if hs else 1.0


def range_text(name: str, curves=()) -> str:
    """``"[lo, hi]"`` of the physical parameter ``name`` for these curves.

    >>> range_text("c13_coupling")
    '[-0.95, 0.95] ([0.05, 0.95] with cauchy)'
    """
    if name == "c13_coupling":
        (a, b), (c, d) = RANGES[name], RANGES["c13_coupling_cauchy"]
        return f"[{a:g}, {b:g}] ([{c:g}, {d:g}] with cauchy)"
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
        elif key in _LINEAR:  # a box on the value itself
            lo[key], hi[key] = (np.full(shape, float(v)) for v in RANGES[key])
        else:  # thickness_offset, shift (d)
            L = _length_bound(curves)
            lo[key], hi[key] = np.full(shape, -L), np.full(shape, L)
    return lo, hi


def at_bound(x, lo, hi, rtol: float = AT_BOUND_RTOL) -> np.ndarray:
    """Boolean mask ``(P,)``: flat coordinates within ``rtol`` of the box width of a face."""
    x, lo, hi = (np.asarray(a, float) for a in (x, lo, hi))
    tol = rtol * (hi - lo)
    return (x <= lo + tol) | (x >= hi - tol)
