r"""Inverse fitting of anisotropy and layered moduli to measured floor-stress curves.

The experiments (Reydellet & Clement, PRL 86, 3308 (2001); Serero et al., EPJE 6, 169
(2001)) measure the vertical stress on the floor below a point force on a granular layer of
thickness h, for several h. This package fits elastic models of the layer to such curves:

* ``data``: the measured-curve CSV format (``docs/fitting.md``), its validating
  loader, writer, and the dimensionless form h sigma_zz(x/h) / F (h^2 sigma in 3D).
* ``models``: forward models -- anisotropy K2/K1 (log parameter) or one modulus multiplier
  per layer group (smoothness penalty of user-set weight), with nuisance parameters
  amplitude A, effective-thickness offset dh and horizontal shift x0; the profile from the
  lattice (implicit differentiation through the equilibrium) or the continuum slab.
* ``fit``: weighted least squares over one or several curves (different h, fitted jointly)
  inside the parameters' ranges (``bounds``: one table), from the best of the scene's
  constants and a coarse log scan (``starts``), by a trust-region engine (``engines``:
  scipy ``trf`` by default, optimistix ``lm``, optax ``lbfgs`` / ``adam``), with one verdict
  for every engine (``verdict``: ``converged`` only at first-order optimality; ``stalled``,
  ``max_steps``, ``at_bound``, ``not_identifiable``, ``nonfinite``), GCV regularisation of
  unresolved layer groups (``regularise``), uncertainties from the Jacobian (scaled by
  sqrt(chi2/dof) when flagged) or a bootstrap over per-realisation curves; returns an
  immutable :class:`FitResult`.
* ``cli``: ``jaxlattice fit DATA.csv --model anisotropy|layers --forward lattice|continuum
  --out DIR`` writes ``DIR/fit.json`` and ``DIR/fit.png`` / ``.pdf``.

Conventions: lengths in lattice spacings d (grain diameters), stress positive in
compression and per unit applied force, x relative to the point of application.

API
---
``load_curves(path) -> tuple[MeasuredCurve, ...]`` (one per thickness),
``make_curve(x, stress, h, error=None, *, w=0, dim=2, bin=0, covariance=None,
realisations=None)``, ``write_curves(path, curves, *,
source, note="")``, ``dimensionless(curve) -> Dimensionless(xi, P, dP, w)``;
``make_model(kind, forward, *, scene=None, n_groups=None, smoothness=0.0,
nuisance=None, fixed=None, floor=None) -> FitModel`` (``nuisance=None``: decided by the
data when fitted, ``default_nuisance(curves)``, the rule of ``jaxlattice fit``),
``init_params(model, *, k_ratio=1, layer_factors=None, amplitude=1, thickness_offset=0,
shift=0) -> dict``, ``predict(model, params, curve, x=None)``, ``physical(model, params)``;
``fit(curves, model, params0=None, *, optimizer="trf", max_steps=200, scan=True,
regularise="gcv", bootstrap=None, ...) -> FitResult`` (``.params``, ``.uncertainty``,
``.residuals``, ``.chi2_dof``, ``.status``, ``.singular_values``,
``.effective_parameters``, ``.uncertainty_scaling``, ``.quality``, ``.history``,
``.model``: the model fitted, its nuisances decided).

Measured curves: what is shipped, and how to add yours
------------------------------------------------------
The digitised curves of the papers are **not shipped**: they are not ours to redistribute,
and jaxlattice never invents "experimental" numbers. ``jaxlattice/data`` holds synthetic
example curves made by ``experiments/make_synthetic_curves.py`` from stated parameters (a
triangular lattice with K2/K1 below and above 1, giving profiles narrower and wider than the
isotropic rough-floor slab, like the loose and dense packings of Serero et al.; three
thicknesses; seeded Gaussian noise of 1 % of each curve's peak); their ``# source:`` line
says "synthetic". Load them by name: ``load_curves("synthetic_wide")``.

To fit a published figure, digitise it (WebPlotDigitizer, Engauge; calibrate both axes on
distant ticks, click data points and error-bar ends), write ``x,stress[,error][,h]`` rows in
the figure's units, and state the metadata: ``# source:`` (paper, figure, who digitised it
and when), ``# units: x=mm, stress=Pa, force=N`` (or ``x=d, stress=1/d`` when already
scaled by the grain size and the force), ``# h:``, ``# force:``, ``# d:`` (grain diameter in
the x unit), ``# w:`` (sensor width, 0 for point values). Scaled plots (x/h, h sigma/F) are
multiplied back by h. The full recipe is in the docstring of :mod:`jaxlattice.fitting.data`.

How precise is a fit?
---------------------
The floor profile depends weakly on K2/K1: with noise of 1 % of the peak, one curve of 41
points over |x| <= 2.5 h determines K2/K1 to about 2 % at K2/K1 = 2.5, 5 % at 1 and 10 % at
0.5 (Gauss-Newton sigma). Several thicknesses fitted jointly, and more points, shrink this
like 1/sqrt(N). A free thickness offset is separable from the moduli only with two or more
thicknesses. Layer factors: two groups are determined to a few per cent; three or more need
the smoothness penalty or many thicknesses. Check ``chi2_dof``: far above 1 means the model
(or the error bars) does not describe the data; the uncertainties are then scaled by
sqrt(chi2/dof) and ``uncertainty_scaling`` says so.

Example
-------
>>> import numpy as np, jaxlattice.continuum as jc
>>> from jaxlattice import fitting
>>> x = np.linspace(-15.0, 15.0, 61)
>>> curves = [fitting.make_curve(x, np.asarray(jc.anisotropic_floor_profile(x, h, 2.5, w=1.0)),
...                              h=h, error=1e-3, w=1.0) for h in (4.0, 6.0)]
>>> model = fitting.make_model("anisotropy", "continuum", nuisance=("amplitude",))
>>> res = fitting.fit(curves, model, progress=False)
>>> res.status, round(float(res.params["k_ratio"]), 5)
('converged', 2.5)
"""

from .data import (
    Dimensionless,
    MeasuredCurve,
    dimensionless,
    load_curves,
    make_curve,
    parse_curves,
    shipped_curves,
    write_curves,
)
from .fit import FitQualityWarning, FitResult, fit, gauss_newton, loss, residuals
from .models import (
    DEFAULT_NUISANCE,
    FitModel,
    default_nuisance,
    init_params,
    make_model,
    physical,
    predict,
)

__all__ = [
    "RANGES", "bounds", "engines", "regularise", "starts", "verdict",
    "DEFAULT_NUISANCE", "Dimensionless", "FitModel", "FitQualityWarning", "FitResult",
    "MeasuredCurve", "default_nuisance", "dimensionless", "fit",
    "gauss_newton", "init_params", "load_curves", "loss", "make_curve", "make_model",
    "parse_curves", "physical", "predict", "residuals", "shipped_curves", "write_curves",
]
