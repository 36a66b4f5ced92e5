r"""Forward models for fitting floor-stress curves: anisotropy, isotropy, transverse isotropy
and layered moduli.

A :class:`FitModel` (static, hashable) says *what* is fitted and *how* the floor profile is
computed; the fitted quantities live in an unconstrained parameter dict (a pytree of float64
arrays) so that any optimiser can move them freely:

==================  ======================  ==========================================
physical            unconstrained           meaning
==================  ======================  ==========================================
``k_ratio``         ``log_k_ratio``         K2/K1 (oblique / horizontal springs of the
                                            triangular lattice; k_diagonal / k_nearest
                                            for a cubic scene), > 0 through the log
``layer_factors``   ``log_factors``         one multiplier of the moduli (spring
                                            constants) per layer group, bottom first;
                                            on a rigid floor normalised to geometric
                                            mean 1 (see below)
``amplitude``       ``log_amplitude``       scale A of the stress (calibration), > 0
``thickness_offset`` ``thickness_offset``   dh: the continuum slab has h + dh (d); the
                                            lattice behaves like h + ~0.27 d
``shift``           ``shift``               horizontal offset x0 of the load (d)
``nu``              ``nu``                  Poisson ratio of the isotropic slab, on the
                                            value itself (-1 < nu < 1/2)
``c33_ratio``       ``log_c33_ratio``       C33/C11 of the transverse model (vertical
                                            over horizontal stiffness), > 0 via the log
``c13_coupling``    ``c13_coupling``        t = C13/sqrt(C11 C33), on the value itself:
                                            |t| < 1 is positive definiteness; with
                                            ``cauchy``: ``log_c13_coupling`` (t > 0)
``c13_ratio``       (t sqrt(c33_ratio))     C13/C11, derived: inside the positive-
                                            definite range by construction
``c55_ratio``       ``log_c55_ratio``       C55/C11 (3D: C44/C11, the vertical shear),
                                            > 0 via the log; with ``cauchy``: = c13_ratio
==================  ======================  ==========================================

The prediction for a curve of thickness h at positions x (relative to the nominal load) is

.. math::  \hat\sigma(x) = A\, P(x - x_0;\ h + dh,\ \theta),

with P the compressive floor stress per unit force of the forward model:

* ``forward="continuum"``: the anisotropic slab ``continuum.floor_profile(x, h, triangular_
  moduli(1, K2/K1), floor, w=w)`` (3D: the transversely isotropic slab of the hexagonal
  close-packed lattice, ``hcp_moduli(1, K2/K1)``: K1 within a horizontal layer, K2
  between layers; radial profiles), the isotropic slab ``isotropic(nu)``, the
  transversely isotropic slab of the moduli ``{C11: 1, C33: c33_ratio, C13: c13_ratio,
  C55: c55_ratio}`` (see below), or the layered
  slab ``continuum.layered_floor_profile`` with ``layers_from_factors(h + dh, base,
  factors)`` (G equal sublayers; base = the scene's triangular moduli, isotropic nu =
  1/4 by default), smoothed with the curve's Gaussian width w. Fast (milliseconds per
  profile), the right first step for thick layers.
* ``forward="lattice"``: the floor reactions of the lattice, ``jaxlattice.floor_reaction_z
  (scene, params)`` (implicit differentiation; the exact sparse "linear" solver for linear
  scenes), smeared with :func:`jaxlattice.fields.smear_reactions` of the curve's width w.
  Point-value data (w = 0: e.g. the floor reactions of a simulation, per site) are compared
  with the lattice's own point values: the reaction of each floor site divided by the site
  spacing (2D; per site area a^2 in 3D, along the row of sites through the load), with a
  C1 cubic (Catmull-Rom) interpolant in between -- exact at the sites and smooth in the
  shift x0 (:mod:`~jaxlattice.fitting._interp`). When ``lattice_w`` is given the
  lattice's reactions are instead smeared with ``lattice_w``. Binned data (``bin`` = b > 0)
  are compared with the bin means of the lattice: differences of the C1 interpolant of the
  reactions' cumulative sum over cell boundaries, exact for bins whose edges are cell
  boundaries; 3D annuli take each floor site's reaction spread uniformly over its floor
  cell (exact areas: the average over load positions in one cell, as loads at random
  positions relative to the floor grains give; ``lattice_bins="sites"``: at the sites,
  the load above one); the continuum's point profile is averaged over each bin (8-point
  Gauss-Legendre). The scene of each
  curve is the template scene with ``layers = round(h / dz) + 1`` (dz = sqrt(3)/2 d for
  triangular rows, d for cubic layers). When h is not a lattice height, h_L = (layers - 1)
  dz, the lattice profile is rescaled to h: ``sigma(x) = s^p sigma_L(x s)``, s = h_L / h
  (p = dim - 1), exact for a scale-free medium. Reactions are divided by the scene's load
  ``force`` (per unit force); with gravity the response is the loaded minus the unloaded
  reactions. ``thickness_offset`` is not available with the lattice (a lattice has a whole
  number of layers).

Layer groups: group g = 0 .. G-1 (bottom first) covers heights z/h in [g/G, (g+1)/G) of
every slab (the same fraction of each thickness in a joint fit). On the lattice the bonds of
layer r (lower row r, z from r dz to (r+1) dz) belong to the group containing their mid
height (r + 1/2)/(L - 1); the top row's horizontal bonds to the top group. A smoothness
penalty ``smoothness * sum_g (log f_{g+1} - log f_g)^2`` is added to the loss (the weight
is the user's; 0 switches it off). On a rigid (rough or frictionless) floor the profile per
unit force does not change when all moduli are multiplied by one number, so only ratios of
the factors are determined: they are parameterised on the sum-zero subspace of log f
(geometric mean 1). A compliant lattice floor fixes the scale: then all G are free.

The transverse model
--------------------
``kind="transverse"`` (continuum forward, 2D and 3D) fits the stiffness of a medium that is
transversely isotropic about z (3D; in 2D plane-strain orthotropic with the same four
numbers, docs/continuum.md) through the ratios that a floor profile per unit force can
depend on: the overall modulus scale cancels, so C11 = 1 and the shape parameters are
``c33_ratio`` = C33/C11, ``c55_ratio`` = C55/C11 (log coordinates) and the coupling
``c13_coupling`` t = C13/sqrt(C11 C33) (its value; C13/C11 = ``c13_ratio`` = t
sqrt(c33_ratio) is derived). A box in these coordinates is positive definite at every point
(C11 C33 - C13^2 = C11 C33 (1 - t^2) > 0 for |t| <= 0.95: :mod:`~jaxlattice.fitting.bounds`).
In 3D C12 (and so C66) does not enter an axisymmetric floor profile: it is not fitted.
``make_model("transverse", cauchy=True)`` ties C13 = C55 (the Cauchy relation that the
central-force networks without prestress obey, the hcp and triangular lattices among them):
then c33_ratio and the coupling t = C55/sqrt(C11 C33) (in log, t in [0.05, 0.95]) are
fitted and c13_ratio = c55_ratio = t sqrt(c33_ratio).

The default fits all three ratios (a Cauchy tie is a property of the network, not of the
symmetry; prestress and friction break it), and the fit's resolution rule says when the data
cannot resolve them. Measured (``FitResult.singular_values`` and the sigma of the fit; 1 %
noise of each curve's peak, 41 points over |x| <= 2.5 h, or r in [0, 2.5 h] in 3D, the
amplitude and (2D smoothed) the shift fitted, rough floor; the table of docs/fitting.md):

* 2D, triangular_moduli(1, 1.7) (c33 1.577, c13 = c55 0.526, t 0.419), smoothed w = 1,
  h = 4, 6, 10: singular values 579, 325, 115, 25.4, 13; sigma of log c33 0.041, of t
  0.033, of log c55 0.069: all three resolved (point values alike); one thickness (h = 6):
  0.069, 0.057, 0.126 -- a continuum slab's profile is scale-free (h P(x/h)), so more
  thicknesses add points, not information: sigma falls like 1/sqrt(thicknesses). At strong
  anisotropy less is resolved: curves of (C33, C13, C55)/C11 = (40, 1.5, 0.5) are fitted
  as well (chi2/dof 0.99) by (7.3, -0.10, 0.094), ``not_identifiable``.
* 3D, hcp_moduli(1, 1.7) (c33 1.695, c13 = c55 0.424), the same three thicknesses: singular
  values 837, 167, 13, 1.93; sigma of log c33 0.17, of t 0.225, of log c55 0.44 (t just
  resolved; point values: 0.248); one thickness: t's sigma 0.40, ``not_identifiable``;
  hcp_moduli(1, 0.5): 648, 124, 3.6, 0.70, sigma 0.57, 0.73, 1.12, ``not_identifiable``.
  The radial profile fixes about two combinations; ``cauchy=True`` resolves the remaining
  two everywhere measured (hcp(1, 1.7): singular values 683, 157, 11.1, sigma of log c33
  0.087, of log c55 0.067; hcp(1, 0.5): 545, 110, 2.9, sigma 0.32, 0.29).

The anisotropy model is a one-parameter curve through this space: ``triangular_moduli(1,
K2/K1)`` (2D) and ``hcp_moduli(1, K2/K1)`` (3D) obey the Cauchy relation (C13 = C55) with
c33_ratio = 9 K/(8 + K), c55_ratio = 3 K/(8 + K) (2D) and 32 K/(3 (9 + K)), 8 K/(3 (9 + K))
(3D), K = K2/K1; a transverse fit to a curve of either recovers those ratios.

Example
-------
>>> import numpy as np
>>> from jaxlattice.fitting import models, data
>>> m = models.make_model("anisotropy", "continuum")
>>> c = data.make_curve(np.linspace(-10, 10, 5), np.zeros(5), h=5.0, w=1.0)
>>> th = models.init_params(m, k_ratio=2.0)
>>> p = models.predict(m, th, c)
>>> p.shape, round(float(models.physical(m, th)["k_ratio"]), 6)
((5,), 2.0)
>>> t = models.make_model("transverse", "continuum")
>>> ph = models.physical(t, models.init_params(t, c33_ratio=4.0, c13_ratio=1.0))
>>> [round(float(ph[k]), 6) for k in ("c33_ratio", "c13_ratio", "c55_ratio", "c13_coupling")]
[4.0, 1.0, 0.333333, 0.5]
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import continuum as jc
from ..fields import smear_reactions
from ..network import build_model
from ..scene import Scene, load_scene, replace
from ..solvers import floor_reaction_z
from . import verdict as fv
from ._interp import annulus_means, bin_means, site_values
from .data import MeasuredCurve

__all__ = ["FitModel", "make_model", "init_params", "physical", "physical_names", "predict",
           "penalty_residuals",
           "predict_many", "lattice_scene", "layer_groups", "param_names", "check_curves", "KINDS",
           "FORWARDS", "NUISANCE", "DEFAULT_NUISANCE", "default_nuisance", "default_scene",
           "resolve_nuisance", "shape_keys", "shape_names", "shape_coordinates"]

KINDS = ("anisotropy", "layers", "isotropic", "transverse")
FORWARDS = ("lattice", "continuum")
LATTICE_BINS = ("cell", "sites")
NUISANCE = ("amplitude", "thickness_offset", "shift")
_NUISANCE_DEFAULT = {"amplitude": 1.0, "thickness_offset": 0.0, "shift": 0.0}
#: the nuisance parameters of smoothed 2D curves, and of a model made without curves
#: (:func:`make_model` without ``nuisance``) until :func:`resolve_nuisance` sees the data
DEFAULT_NUISANCE = ("amplitude", "shift")


def default_nuisance(curves=()) -> tuple[str, ...]:
    """The default nuisance parameters for ``curves``, per data kind (identifiable ones).

    The one rule: ``jaxlattice fit`` without ``--nuisance`` and :func:`~jaxlattice.fitting.fit`
    of a model made without ``nuisance`` (:func:`make_model`, :func:`resolve_nuisance`) both
    use it.

    * smoothed 2D curves (``w > 0``): :data:`DEFAULT_NUISANCE` (amplitude and shift: a
      sensor's position relative to the load is uncertain by a fraction of its width);
    * point values (``w = 0``, e.g. a simulation's floor reactions per site) and binned
      curves: amplitude only -- their x are the sites (bins) relative to the loaded site,
      so a shift is not a property of the data (it can still be asked for; the lattice's
      values are then a C1 interpolant of the sites, smooth in the shift);
    * 3D curves (of the radius): amplitude only (a horizontal shift is not defined).

    >>> from jaxlattice.fitting import data
    >>> default_nuisance([data.make_curve([0.0, 1.0], [1.0, 0.5], h=4.0, w=1.0)])
    ('amplitude', 'shift')
    >>> default_nuisance([data.make_curve([0.0, 1.0], [1.0, 0.5], h=4.0)])
    ('amplitude',)
    """
    if any(c.dim == 3 or c.kind != "smoothed" for c in curves):
        return tuple(n for n in DEFAULT_NUISANCE if n != "shift")
    return DEFAULT_NUISANCE


def resolve_nuisance(model: FitModel, curves) -> FitModel:
    """``model`` with its nuisance parameters decided by the data: a model made without
    ``nuisance`` (``model.auto_nuisance``) gets :func:`default_nuisance` ``(curves)``
    (amplitude only for point values, binned and 3D curves); a model whose nuisances were
    given is returned unchanged. :func:`~jaxlattice.fitting.fit` calls it first.

    >>> from jaxlattice.fitting import data
    >>> points = [data.make_curve([0.0, 1.0], [1.0, 0.5], h=4.0)]  # w = 0: point values
    >>> m = make_model("anisotropy", "continuum")
    >>> m.auto_nuisance, m.nuisance, resolve_nuisance(m, points).nuisance
    (True, ('amplitude', 'shift'), ('amplitude',))
    >>> resolve_nuisance(make_model(nuisance=("amplitude", "shift")), points).nuisance
    ('amplitude', 'shift')
    """
    if not model.auto_nuisance:
        return model
    nuisance = tuple(n for n in default_nuisance(tuple(curves)) if n not in dict(model.fixed))
    return dataclasses.replace(model, nuisance=nuisance, auto_nuisance=False)


_UNCONSTRAINED = {"amplitude": "log_amplitude", "thickness_offset": "thickness_offset",
                  "shift": "shift"}


@dataclasses.dataclass(frozen=True)
class FitModel:
    """What is fitted and with which forward model (static and hashable; see the module
    docstring). Make it with :func:`make_model`, which validates.

    Attributes:
      kind: ``"anisotropy"`` (K2/K1), ``"layers"`` (one factor per layer group),
        ``"isotropic"`` (the Poisson ratio nu of an isotropic continuum slab, 2D or 3D) or
        ``"transverse"`` (C33/C11, C13/C11, C55/C11 of a transversely isotropic continuum
        slab, 2D or 3D; module docstring).
      forward: ``"continuum"`` or ``"lattice"``.
      n_groups: number of layer groups G (layers model; 1 for anisotropy).
      smoothness: weight of the penalty on differences of log layer factors (>= 0).
      nuisance: names of the nuisance parameters that are fitted (subset of NUISANCE).
      auto_nuisance: True when :func:`make_model` was given no ``nuisance``: the fit then
        replaces ``nuisance`` by :func:`default_nuisance` of its curves
        (:func:`resolve_nuisance`); until then ``nuisance`` is :data:`DEFAULT_NUISANCE`
        (less any fixed ones).
      fixed: ``((name, value), ...)`` values of the nuisance parameters (start values of the
        fitted ones are given to :func:`init_params`); defaults amplitude 1, offset 0,
        shift 0.
      floor: ``"rough"`` | ``"frictionless"`` (continuum; the lattice uses its scene's
        floor, of which this is a copy).
      scene: template scene of the lattice forward (also the base moduli K1, K2 of the
        layered continuum), or None (default: :func:`default_scene`).
      lattice_w: lattice smoothing width (d) for curves with point values (w = 0), or
        None (default): the lattice's own point values in 2D (reaction per site spacing),
        1 d in 3D.
      lattice_bins: how the cubic lattice's floor reactions fill the annuli of 3D binned
        curves: ``"cell"`` (default) each site's reaction spread uniformly over its floor
        cell (a x a), exact areas -- the average over load positions uniform in one cell,
        as loads at random positions relative to the floor grains give (a packing, an
        experiment); ``"sites"`` each reaction at its site with the load above a site, as
        a lattice simulation's own output binned around its load. Imported networks' floors
        have no grid: their reactions are at their sites.
      cauchy: transverse model: C13 = C55 tied (the Cauchy relation; two ratios fitted,
        c33_ratio and the coupling) instead of all three free (False, the default).
    """

    kind: str = "anisotropy"
    forward: str = "continuum"
    n_groups: int = 1
    smoothness: float = 0.0
    nuisance: tuple = ("amplitude", "shift")
    fixed: tuple = ()
    floor: str = "rough"
    scene: Scene | None = None
    lattice_w: float | None = None
    auto_nuisance: bool = False
    lattice_bins: str = "cell"
    cauchy: bool = False

    @property
    def normalised(self) -> bool:
        """Layer factors on the sum-zero log subspace (rigid floor; see module docstring): one
        group then has no free factor (the homogeneous slab: only the nuisances are fitted)."""
        return self.kind == "layers" and self.floor != "compliant"

    def fixed_value(self, name: str) -> float:
        return dict(self.fixed).get(name, _NUISANCE_DEFAULT[name])


def default_scene(width: int = 41, floor: str = "rough") -> Scene:
    """The default lattice template: triangular, harmonic, linearised, K1 = K2 = 1, unit load,
    ``floor`` (rough by default), free sides, exact linear solver; ``layers`` is set per
    curve."""
    return load_scene({"lattice": {"kind": "triangular", "width": int(width), "layers": 2},
                       "springs": {"law": "harmonic", "linear": True},
                       "boundary": {"floor": floor},
                       "solver": {"method": "linear"}})


def _checked_nuisance(nuisance, fixed) -> tuple[tuple, dict, bool]:
    """``make_model``'s nuisance and fixed parameters, checked: ``(nuisance, fixed, auto)``
    (``auto``: none given, the data decide; :data:`DEFAULT_NUISANCE` less the fixed ones
    until then)."""
    auto = nuisance is None
    if auto:
        nuisance = tuple(n for n in DEFAULT_NUISANCE if n not in dict(fixed or {}))
    nuisance = tuple(nuisance or ())
    bad = [n for n in nuisance if n not in NUISANCE]
    if bad:
        raise ValueError(f"unknown nuisance parameter(s) {bad}; allowed: {', '.join(NUISANCE)}")
    if len(set(nuisance)) != len(nuisance):
        raise ValueError(f"nuisance parameters listed twice: {list(nuisance)}")
    fixed = dict(fixed or {})
    bad = [n for n in fixed if n not in NUISANCE]
    if bad:
        raise ValueError(f"unknown fixed parameter(s) {bad}; allowed: {', '.join(NUISANCE)}")
    both = [n for n in fixed if n in nuisance]
    if both:
        raise ValueError(f"{both} are both fitted (nuisance) and fixed; give their start "
                         f"values to init_params instead")
    if "amplitude" in fixed and not float(fixed["amplitude"]) > 0:
        raise ValueError(f"fixed amplitude must be > 0; got {fixed['amplitude']}")
    return nuisance, fixed, auto


def make_model(kind: str = "anisotropy", forward: str = "continuum", *, scene=None,
               n_groups: int | None = None, smoothness: float = 0.0,
               nuisance=None, fixed: dict | None = None,
               floor: str | None = None, lattice_w: float | None = None,
               lattice_bins: str = "cell", cauchy: bool = False) -> FitModel:
    """A validated :class:`FitModel`.

    Args:
      kind: ``"anisotropy"`` | ``"layers"`` | ``"isotropic"`` (continuum only) |
        ``"transverse"`` (continuum only).
      forward: ``"continuum"`` | ``"lattice"``.
      scene: template scene (path, built-in name, mapping or Scene) for the lattice forward;
        its K1, K2 are the base moduli of the layered continuum. Default None.
      n_groups: layer groups G for ``"layers"`` (default 4); must be 1 or None for
        ``"anisotropy"``.
      smoothness: penalty weight (>= 0) on squared differences of neighbouring log factors.
      nuisance: fitted nuisance parameters, a subset of ``("amplitude",
        "thickness_offset", "shift")`` (``()``: none). Default None: decided by the data
        when the model is fitted, by the rule ``jaxlattice fit`` uses too,
        :func:`default_nuisance` ``(curves)`` (amplitude and shift for smoothed 2D curves,
        the amplitude alone for point values, binned and 3D curves; see
        :func:`resolve_nuisance`). Until then the model carries :data:`DEFAULT_NUISANCE`
        (less any ``fixed`` ones) with ``auto_nuisance = True``.
      fixed: values of nuisance parameters that are not fitted, e.g.
        ``{"thickness_offset": 0.27}``.
      floor: ``"rough"`` | ``"frictionless"`` for the continuum; default the scene's floor
        (or rough). Must match the scene's floor when both are given.
      lattice_w: smoothing width (d, > 0) of the lattice reactions for point-value curves,
        or None: the lattice's point values (2D; 1 d in 3D).
      lattice_bins: ``"cell"`` (default) | ``"sites"``: the cubic lattice's reactions in
        the annuli of 3D binned curves spread over their floor cells (the average over load
        positions in a cell) or at their sites (see :class:`FitModel`).
      cauchy: transverse model only: tie C13 = C55 (two ratios fitted; default False, all
        three; module docstring).
    """
    if kind not in KINDS:
        raise ValueError(f"model must be one of {', '.join(KINDS)}; got {kind!r}")
    if forward not in FORWARDS:
        raise ValueError(f"forward must be one of {', '.join(FORWARDS)}; got {forward!r}")
    if scene is not None:
        scene = load_scene(scene)
    if kind == "isotropic" and forward != "continuum":
        raise ValueError("the isotropic model (Poisson ratio nu) is a continuum slab's: use "
                         "forward='continuum' (a lattice's nu is fixed by its springs: fit "
                         "K2/K1 with the anisotropy model)")
    _check_transverse(kind, forward, cauchy)
    if kind in ("anisotropy", "isotropic", "transverse"):
        if n_groups not in (None, 1):
            raise ValueError(f"n_groups (--n-layers) applies to the layers model only; got "
                             f"{n_groups} with model {kind!r}")
        n_groups = 1
    else:
        n_groups = 4 if n_groups is None else n_groups
        if isinstance(n_groups, bool) or not isinstance(n_groups, (int, np.integer)) \
                or n_groups < 1:
            raise ValueError(f"n_groups (--n-layers) must be an integer >= 1; got {n_groups!r}")
        n_groups = int(n_groups)
    if not (isinstance(smoothness, (int, float)) and math.isfinite(smoothness)
            and smoothness >= 0):
        raise ValueError(f"smoothness must be a finite number >= 0; got {smoothness!r}")
    nuisance, fixed, auto = _checked_nuisance(nuisance, fixed)
    scene_floor = scene.boundary.floor if scene is not None else None
    if floor is None:
        floor = scene_floor or "rough"
    if floor not in ("rough", "frictionless", "compliant"):
        raise ValueError(f"floor must be 'rough' or 'frictionless'; got {floor!r}")
    if scene_floor is not None and floor != scene_floor:
        raise ValueError(f"floor={floor!r} contradicts the scene's [boundary] floor = "
                         f"{scene_floor!r}; leave floor out to use the scene's")
    if forward == "continuum" and floor == "compliant":
        raise ValueError("the continuum forward supports floor = 'rough' or 'frictionless'; "
                         "use forward='lattice' for a compliant floor")
    if forward == "lattice":
        if floor == "compliant" and scene is None:
            raise ValueError("floor='compliant' with the lattice needs a scene")
        if "thickness_offset" in nuisance or fixed.get("thickness_offset", 0.0) != 0.0:
            raise ValueError("thickness_offset applies to the continuum forward only (a lattice "
                             "has a whole number of layers); drop it from nuisance/fixed")
        if scene is not None and scene.load.force <= 0:
            raise ValueError("the lattice forward needs [load] force > 0 (the response to the "
                             "point force is fitted)")
        if scene is not None and scene.lattice.kind == "random" and kind == "anisotropy":
            raise ValueError("the anisotropy model needs a regular lattice (triangular or "
                             "cubic) whose two spring families are K1 and K2")
    if lattice_w is not None and not (math.isfinite(lattice_w) and lattice_w > 0):
        raise ValueError(f"lattice_w must be > 0 (d) or None; got {lattice_w}")
    if lattice_bins not in LATTICE_BINS:
        raise ValueError(f"lattice_bins must be one of {', '.join(map(repr, LATTICE_BINS))}; "
                         f"got {lattice_bins!r}")
    return FitModel(kind=kind, forward=forward, n_groups=n_groups, smoothness=float(smoothness),
                    nuisance=nuisance, fixed=tuple(sorted((k, float(v)) for k, v in
                                                          fixed.items())),
                    floor=floor, scene=scene,
                    lattice_w=None if lattice_w is None else float(lattice_w),
                    auto_nuisance=auto, lattice_bins=lattice_bins, cauchy=bool(cauchy))


def _check_transverse(kind: str, forward: str, cauchy) -> None:
    """``make_model``'s checks of the transverse model and its ``cauchy`` flag."""
    if not isinstance(cauchy, (bool, np.bool_)):
        raise ValueError(f"cauchy must be True or False; got {cauchy!r}")
    if cauchy and kind != "transverse":
        raise ValueError(f"cauchy (C13 = C55) applies to the transverse model only; got model "
                         f"{kind!r}")
    if kind == "transverse" and forward != "continuum":
        raise ValueError("the transverse model (C33/C11, C13/C11, C55/C11) is a continuum "
                         "slab's: use forward='continuum' (a lattice's moduli are fixed by its "
                         "springs: fit K2/K1 with the anisotropy model)")


# -- parameters --------------------------------------------------------------------------------

@functools.lru_cache(maxsize=64)
def _zero_sum_basis(G: int) -> np.ndarray:
    """Orthonormal basis ``(G, G-1)`` of the vectors with zero sum."""
    C = np.eye(G) - 1.0 / G
    q, _ = np.linalg.qr(C[:, : G - 1])
    return q


def device_f64(v) -> jax.Array:
    """``v`` (a number, a numpy or a concrete jax array) copied into a float64 jax array by
    ``jax.device_put``, which runs no XLA program: ``jnp.asarray`` compiles one per new shape
    (a copy, or a conversion of a weak type), tens of them in a fit's first call."""
    return jax.device_put(np.array(v, dtype=np.float64))


def init_params(model: FitModel, *, k_ratio=1.0, layer_factors=None, amplitude=1.0,
                thickness_offset=0.0, shift=0.0, nu=0.25, c33_ratio=1.0, c13_ratio=None,
                c55_ratio=1.0 / 3.0) -> dict:
    """Unconstrained start parameters from physical start values.

    Args: start K2/K1 (> 0), layer factors ``(G,)`` (> 0, bottom first; default all 1;
    normalised to geometric mean 1 on a rigid floor), amplitude (> 0), thickness offset (d),
    shift (d), Poisson ratio nu (isotropic model; -1 < nu < 1/2); the transverse model's
    C33/C11 (> 0), C13/C11 (``c13_ratio^2 < c33_ratio``; default None: = c55_ratio) and
    C55/C11 (> 0; with ``cauchy`` c13_ratio must equal it) -- the default, 1, 1/3, 1/3, is
    the isotropic nu = 1/4. Only the fitted nuisance parameters appear in the dict (float64
    jax arrays, made on the host: no eager XLA program).
    """
    th = {}
    if model.kind == "transverse":
        th.update(_transverse_start(model, c33_ratio, c13_ratio, c55_ratio))
    elif model.kind == "isotropic":
        if not -1.0 < float(nu) < 0.5:
            raise ValueError(f"start nu must satisfy -1 < nu < 1/2; got {nu}")
        th["nu"] = device_f64(nu)
    elif model.kind == "anisotropy":
        if not float(k_ratio) > 0:
            raise ValueError(f"start k_ratio must be > 0; got {k_ratio}")
        th["log_k_ratio"] = device_f64(np.log(float(k_ratio)))
    else:
        G = model.n_groups
        f = np.ones(G) if layer_factors is None else np.asarray(layer_factors, float)
        if f.shape != (G,):
            raise ValueError(f"layer_factors must have one value per group ({G}); got shape "
                             f"{f.shape}")
        if not np.all(f > 0):
            raise ValueError(f"layer_factors must be > 0; got {f.tolist()}")
        u = np.log(f)
        if model.normalised:
            u = _zero_sum_basis(G).T @ (u - u.mean())
        th["log_factors"] = device_f64(u)
    start = {"amplitude": amplitude, "thickness_offset": thickness_offset, "shift": shift}
    for n in model.nuisance:
        v = float(start[n])
        if n == "amplitude":
            if not v > 0:
                raise ValueError(f"start amplitude must be > 0; got {v}")
            v = math.log(v)
        th[_UNCONSTRAINED[n]] = device_f64(v)
    return th


def _transverse_start(model: FitModel, c33, c13, c55) -> dict:
    """The transverse model's unconstrained start (:func:`init_params`): ``log_c33_ratio``
    and ``c13_coupling``, ``log_c55_ratio`` (free) or ``log_c13_coupling`` (``cauchy``)."""
    c33, c55 = float(c33), float(c55)
    c13 = c55 if c13 is None else float(c13)
    if not (c33 > 0 and c55 > 0):
        raise ValueError(f"start c33_ratio and c55_ratio must be > 0; got {c33}, {c55}")
    if not c13**2 < c33:
        raise ValueError(f"start c13_ratio must satisfy c13_ratio^2 < c33_ratio (positive "
                         f"definite: C13^2 < C11 C33); got c13_ratio = {c13}, c33_ratio = {c33}")
    t = c13 / math.sqrt(c33)
    out = {"log_c33_ratio": device_f64(math.log(c33))}
    if model.cauchy:
        if not math.isclose(c13, c55, rel_tol=1e-12):
            raise ValueError(f"with cauchy (C13 = C55) the start c13_ratio must equal "
                             f"c55_ratio; got {c13} and {c55} (leave c13_ratio out)")
        out["log_c13_coupling"] = device_f64(math.log(t))
    else:
        out["c13_coupling"] = device_f64(t)
        out["log_c55_ratio"] = device_f64(math.log(c55))
    return out


def shape_keys(model: FitModel) -> tuple[str, ...]:
    """The unconstrained keys of the model's elastic (shape) parameters: ``log_k_ratio``,
    ``log_factors`` or ``nu``; the transverse model's ``log_c33_ratio``, ``c13_coupling``,
    ``log_c55_ratio`` (``cauchy``: ``log_c33_ratio``, ``log_c13_coupling``).

    >>> shape_keys(make_model("transverse", cauchy=True))
    ('log_c33_ratio', 'log_c13_coupling')
    """
    if model.kind == "transverse":
        return (("log_c33_ratio", "log_c13_coupling") if model.cauchy else
                ("log_c33_ratio", "c13_coupling", "log_c55_ratio"))
    return ({"anisotropy": "log_k_ratio", "layers": "log_factors", "isotropic": "nu"}
            [model.kind],)


def shape_key(model: FitModel) -> str:
    """The unconstrained key of the elastic (shape) parameters of a model with one key
    (anisotropy ``log_k_ratio``, layers ``log_factors``, isotropic ``nu``); the transverse
    model has several: :func:`shape_keys`."""
    keys = shape_keys(model)
    if len(keys) != 1:
        raise ValueError(f"the {model.kind} model has several shape keys {keys}: use "
                         f"shape_keys")
    return keys[0]


def shape_names(model: FitModel) -> tuple[str, ...]:
    """The physical names of the shape coordinates, as fits report them (their resolution,
    quadratic check and profile intervals), in the order of :func:`shape_coordinates`.

    >>> shape_names(make_model("transverse"))
    ('c33_ratio', 'c13_coupling', 'c55_ratio')
    """
    if model.kind == "layers":
        return tuple(f"layer_factors[{g}]" for g in range(model.n_groups))
    if model.kind == "transverse":
        return (("c33_ratio", "c55_ratio") if model.cauchy else
                ("c33_ratio", "c13_coupling", "c55_ratio"))
    return ("k_ratio",) if model.kind == "anisotropy" else ("nu",)


def shape_coordinates(model: FitModel, phys: dict) -> jax.Array:
    """The shape coordinates phi ``(K,)`` of the physical parameters ``phys``
    (:func:`physical`), one per :func:`shape_names` entry: the log of a ratio (K2/K1, a
    layer factor, C33/C11, C55/C11), or a value over its scale for the parameters of
    ``verdict.LINEAR_SHAPES`` (nu, the coupling C13/sqrt(C11 C33)). Each is linear in the
    unconstrained parameters (a fit's resolution rule compares their sigma with
    ``verdict.RESOLVED_SIGMA``; the profile intervals are exact in them)."""
    keys = ("layer_factors",) if model.kind == "layers" else shape_names(model)
    out = [jnp.atleast_1d(jnp.asarray(phys[k], jnp.float64)) for k in keys]
    return jnp.concatenate([v / fv.LINEAR_SHAPES[k] if k in fv.LINEAR_SHAPES else jnp.log(v)
                            for k, v in zip(keys, out, strict=True)])


def fitted_params(th: dict) -> set:
    """The physical parameters that the unconstrained ``th`` fits (the others are held at
    their fixed values): ``k_ratio`` or ``layer_factors`` (not when a single normalised
    factor is left, e.g. the isotropic one-group slab), and the fitted nuisance names."""
    out = {n for n, key in _UNCONSTRAINED.items() if key in th}
    if "log_k_ratio" in th:
        out.add("k_ratio")
    if "nu" in th:
        out.add("nu")
    if "log_c33_ratio" in th:
        out |= set(_TRANSVERSE)
    if "log_factors" in th and np.size(th["log_factors"]) > 0:
        out.add("layer_factors")
    return out


def _log_factors(model: FitModel, th: dict):
    v = jnp.asarray(th["log_factors"])
    if model.normalised:
        return jnp.asarray(_zero_sum_basis(model.n_groups)) @ v
    return v


#: the physical parameters of the transverse model, in :func:`physical`'s order
_TRANSVERSE = ("c33_ratio", "c13_ratio", "c55_ratio", "c13_coupling")


def physical_names(model: FitModel) -> tuple[str, ...]:
    """The keys of :func:`physical`, in its order: the shape parameters (``nu``,
    ``k_ratio``, ``layer_factors``, or the transverse ``c33_ratio``, ``c13_ratio``,
    ``c55_ratio``, ``c13_coupling``), then the nuisances of :data:`NUISANCE`."""
    if model.kind == "transverse":
        return (*_TRANSVERSE, *NUISANCE)
    shape = {"isotropic": "nu", "anisotropy": "k_ratio"}.get(model.kind, "layer_factors")
    return (shape, *NUISANCE)


def _transverse_physical(model: FitModel, th: dict) -> dict:
    """C33/C11, C13/C11, C55/C11 and the coupling t = C13/sqrt(C11 C33) (dimensionless
    scalars) of the transverse model's unconstrained ``th``."""
    c33 = jnp.exp(th["log_c33_ratio"])
    t = jnp.exp(th["log_c13_coupling"]) if model.cauchy else jnp.asarray(th["c13_coupling"],
                                                                          jnp.float64)
    c13 = t * jnp.sqrt(c33)
    c55 = c13 if model.cauchy else jnp.exp(th["log_c55_ratio"])
    return {"c33_ratio": c33, "c13_ratio": c13, "c55_ratio": c55, "c13_coupling": t}


def physical(model: FitModel, th: dict) -> dict:
    """Physical parameters from unconstrained ones (differentiable): ``k_ratio``,
    ``layer_factors`` ``(G,)``, ``nu`` or the transverse ratios (``c33_ratio`` = C33/C11,
    ``c13_ratio`` = C13/C11, ``c55_ratio`` = C55/C11, ``c13_coupling`` = C13/sqrt(C11
    C33)), and ``amplitude``, ``thickness_offset``, ``shift`` (fitted or fixed). With a
    model whose nuisances the data decide (``auto_nuisance``), a nuisance missing from
    ``th`` (a fit's ``theta`` of point values: no shift) is at its fixed value."""
    out = {}
    if model.kind == "transverse":
        out.update(_transverse_physical(model, th))
    elif model.kind == "isotropic":
        out["nu"] = jnp.asarray(th["nu"], jnp.float64)
    elif model.kind == "anisotropy":
        out["k_ratio"] = jnp.exp(th["log_k_ratio"])
    else:
        out["layer_factors"] = jnp.exp(_log_factors(model, th))
    for n in NUISANCE:
        key = _UNCONSTRAINED[n]
        if n in model.nuisance and (key in th or not model.auto_nuisance):
            v = th[key]
            out[n] = jnp.exp(v) if n == "amplitude" else v
        else:
            out[n] = jnp.asarray(model.fixed_value(n), jnp.float64)
    return out


def penalty_residuals(model: FitModel, th: dict, weight=None) -> jax.Array:
    """``sqrt(weight) * diff(log f)`` ``(G-1,)``, weight = ``model.smoothness`` unless given
    (it may be traced): the loss adds their sum of squares. Empty for the anisotropy model
    and for one group."""
    if model.kind != "layers" or model.n_groups < 2:
        return jnp.zeros((0,), jnp.float64)
    w = model.smoothness if weight is None else weight
    return jnp.sqrt(jnp.asarray(w, jnp.float64)) * jnp.diff(_log_factors(model, th))


def param_names(th: dict) -> tuple[str, ...]:
    """Names of the entries of the flattened parameter vector (``ravel_pytree`` order)."""
    names = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(th)[0]:
        key = "".join(str(getattr(p, "key", p)) for p in path)
        n = int(np.size(leaf))
        names.extend([key] if np.ndim(leaf) == 0 else [f"{key}[{i}]" for i in range(n)])
    return tuple(names)


# -- lattice forward ----------------------------------------------------------------------------

def _row_height(scene: Scene) -> float:
    a = scene.lattice.spacing
    return a if scene.lattice.kind == "cubic" else a * math.sqrt(3.0) / 2.0


def lattice_scene(model: FitModel, curve: MeasuredCurve) -> tuple[Scene, float]:
    """The scene used for ``curve`` and its height h_L (d): the template with ``layers =
    round(h / dz) + 1`` and, for linear scenes, the exact "linear" solver.

    Without a template scene the default (:func:`default_scene`) has width ``max(41,
    2 ceil(4 h) + 1)``: free sides at about +-4 h, where the response has decayed (use a
    template scene to choose otherwise).
    """
    base = model.scene
    if base is None:
        base = default_scene(max(41, 2 * math.ceil(4.0 * curve.h) + 1), model.floor)
    dz = _row_height(base)
    layers = max(2, int(round(curve.h / dz)) + 1)
    h_l = (layers - 1) * dz
    if base.dim != curve.dim:
        raise ValueError(f"the curve at h = {curve.h:.4g} is {curve.dim}D but the scene is "
                         f"{base.dim}D ({base.lattice.kind}); use a "
                         f"{'cubic' if curve.dim == 3 else 'triangular'} scene")
    changes: dict = {"lattice": {"layers": layers}}
    if base.springs.layer_factors and len(base.springs.layer_factors) != layers:
        raise ValueError(f"the template scene has {len(base.springs.layer_factors)} "
                         f"layer_factors but the curve at h = {curve.h:.4g} d needs {layers} "
                         f"layers; remove [springs] layer_factors from the scene")
    if base.is_linear and base.solver.method != "linear":
        changes["solver"] = {"method": "linear"}
    scene = replace(base, **changes)
    return scene, h_l


@functools.lru_cache(maxsize=64)
def _geometry(scene: Scene):
    """(floor positions relative to the load (Nf,) or (Nf, 2), number of layers)."""
    m, _ = build_model(scene)
    pos = np.asarray(m.positions)
    fl = pos[np.asarray(m.floor_index)]
    load = np.asarray(m.load_position)
    rel = fl[:, :-1] - load[:-1]
    return (rel[:, 0] if m.dim == 2 else rel), int(m.n_layers)


def layer_groups(n_layers: int, n_groups: int) -> np.ndarray:
    """Group index ``(n_layers,)`` of each lattice layer (bond layer r = its lower row): the
    group containing the mid height (r + 1/2)/(L - 1) of the row interval; the top row's
    horizontal bonds (r = L - 1) join the top group."""
    L, G = n_layers, n_groups
    if G > L - 1:
        raise ValueError(f"{G} layer groups need at least {G + 1} lattice layers (rows); the "
                         f"slab has {L}; use fewer groups (--n-layers) or thicker data")
    r = np.arange(L)
    g = np.floor(G * (r + 0.5) / (L - 1)).astype(int)
    return np.minimum(g, G - 1)


def _lattice_params(model: FitModel, scene: Scene, phys: dict, n_layers: int) -> dict:
    k0, k1 = scene.springs.family_constants(scene.lattice.kind)
    names = ("k_nearest", "k_diagonal") if scene.lattice.kind == "cubic" else (
        "k_horizontal", "k_oblique")
    if model.kind == "anisotropy":
        return {names[0]: jnp.asarray(k0), names[1]: k0 * phys["k_ratio"]}
    f = phys["layer_factors"][jnp.asarray(layer_groups(n_layers, model.n_groups))]
    base = np.asarray(scene.springs.layer_factors or (1.0,) * n_layers)
    return {"layer_factors": f * base}


@functools.lru_cache(maxsize=64)
def _unloaded(scene: Scene) -> Scene:
    return replace(scene, load={"force": 0.0})


def _lattice_profile(model: FitModel, phys: dict, curve: MeasuredCurve, x) -> jax.Array:
    scene, h_l = lattice_scene(model, curve)
    floor_pos, n_layers = _geometry(scene)
    params = _lattice_params(model, scene, phys, n_layers)
    R = floor_reaction_z(scene, params, throw=True)
    if scene.load.gravity > 0:  # the response to the load: loaded minus unloaded
        R = R - floor_reaction_z(_unloaded(scene), params, throw=True)
    R = R / scene.load.force  # per unit applied force
    s = h_l / curve.h
    xs = (jnp.asarray(x) - phys["shift"]) * s
    if curve.bin > 0 and curve.dim == 3:  # annular bins: force per annulus area
        cell = _floor_cell(model, scene)
        return s ** 2 * annulus_means(jnp.abs(xs), floor_pos, R, curve.bin * s, cell)
    if curve.bin > 0:  # binned: the C1 cumulative of the reactions, differenced per bin
        order = np.argsort(floor_pos)
        return s * bin_means(xs, np.asarray(floor_pos)[order], R[order], curve.bin * s)
    if curve.w == 0 and model.lattice_w is None:
        # point values: the reaction of each floor site per site area, C1 (Catmull-Rom)
        # in between (exact at the sites, smooth in the shift)
        xf, Rf = _point_row(floor_pos, curve.dim)
        spacing = float(np.median(np.diff(xf)))
        dens = Rf(R) / spacing ** (curve.dim - 1)
        if curve.dim == 3:  # the radius r along the row of sites through the load
            xs = jnp.abs(xs)
        return s ** (curve.dim - 1) * site_values(xs, xf, dens)
    w = curve.w * s if curve.w > 0 else (model.lattice_w or 1.0)
    pts = xs if curve.dim == 2 else jnp.stack([xs, jnp.zeros_like(xs)], -1)
    return s ** (curve.dim - 1) * smear_reactions(floor_pos, R, pts, w)


def _floor_cell(model: FitModel, scene: Scene):
    """The floor cell ``(a, a)`` over which a site's reaction is spread in annular bins
    (``lattice_bins = "cell"`` on a cubic lattice), or None: at the site."""
    if model.lattice_bins == "cell" and scene.lattice.kind == "cubic":
        a = float(scene.lattice.spacing)
        return (a, a)
    return None


def _point_row(floor_pos, dim):
    """(sorted site positions (n,), a function picking their reactions from the floor's):
    every floor site in 2D; in 3D the sites on the x axis through the load (y = 0), x >= 0
    (the radius of an axisymmetric curve)."""
    fp = np.asarray(floor_pos)
    if dim == 2:
        order = np.argsort(fp)
        return fp[order], lambda R: R[order]
    sel = np.flatnonzero((np.abs(fp[:, 1]) < 1e-9) & (fp[:, 0] > -1e-9))
    sel = sel[np.argsort(fp[sel, 0])]
    if sel.size < 2:
        raise ValueError("3D point values need a row of floor sites through the load (an "
                         "odd lattice width); use a smoothing width (lattice_w) instead")
    return fp[sel, 0], lambda R: R[sel]


# -- continuum forward --------------------------------------------------------------------------

def _base_moduli(model: FitModel, dim: int):
    sc = model.scene
    if dim == 3:
        if sc is not None and sc.lattice.kind == "cubic":
            k1, k2 = sc.springs.family_constants("cubic")
            if not math.isclose(k1, k2, rel_tol=1e-12):
                raise ValueError("the 3D layered continuum is axisymmetric: it needs an "
                                 "isotropic base (cubic k_nearest = k_diagonal)")
        return jc.isotropic(nu=0.25)
    if sc is not None and sc.lattice.kind == "triangular":
        return jc.triangular_moduli(*sc.springs.family_constants("triangular"))
    return jc.triangular_moduli(1.0, 1.0)


def _continuum_profile(model: FitModel, phys: dict, curve: MeasuredCurve, x, h=None):
    h = (curve.h if h is None else h) + phys["thickness_offset"]
    xs = jnp.asarray(x) - phys["shift"]
    # binned curves: the profile's mean over each bin (2D intervals, 3D annuli around the
    # radii |x - x0|), exact in the transform (``floor_profile(..., bin=)``; smooth in x0)
    where = jnp.abs(xs) if curve.bin > 0 and curve.dim == 3 else xs
    if model.kind in ("isotropic", "transverse"):
        moduli = (jc.isotropic(nu=phys["nu"]) if model.kind == "isotropic" else
                  jc.Moduli(jnp.ones_like(phys["c33_ratio"]), phys["c33_ratio"],
                            phys["c13_ratio"], phys["c55_ratio"]))
        return jc.floor_profile(where, h, moduli, model.floor, dim=curve.dim, w=curve.w,
                                bin=curve.bin)
    if model.kind == "anisotropy":  # 2D: the triangular lattice's; 3D: the hcp lattice's
        moduli = (jc.triangular_moduli(1.0, phys["k_ratio"]) if curve.dim == 2
                  else jc.hcp_moduli(1.0, phys["k_ratio"]))
        return jc.floor_profile(where, h, moduli, model.floor, dim=curve.dim, w=curve.w,
                                bin=curve.bin)
    layers = jc.layers_from_factors(h, _base_moduli(model, curve.dim), phys["layer_factors"])
    return jc.layered_floor_profile(where, layers, model.floor, dim=curve.dim, w=curve.w,
                                    bin=curve.bin)


def predict(model: FitModel, th: dict, curve: MeasuredCurve, x=None) -> jax.Array:
    """Predicted compressive floor stress per unit force ``(n,)`` at ``x`` (default
    ``curve.x``, d relative to the nominal load) for the curve's thickness and smoothing
    width: ``A P(x - x0; h + dh, theta)`` (see the module docstring). Differentiable with
    respect to ``th``."""
    phys = physical(model, th)
    x = curve.x if x is None else x
    if model.forward == "lattice":
        p = _lattice_profile(model, phys, curve, x)
    else:
        p = _continuum_profile(model, phys, curve, x)
    return phys["amplitude"] * p


def predict_many(model: FitModel, th: dict, curves, xs=None) -> list:
    """:func:`predict` for several curves (``xs``: one x array per curve, default the
    curves' x). For the continuum, curves with the same w, bin and dim are evaluated in one
    ``vmap`` over (x, h), each x padded to the group's longest with its own last point (the
    padding is sliced off): one traced profile instead of one per thickness, which cuts the
    compilation time of a joint fit several-fold."""
    curves = tuple(curves)
    xs = [c.x for c in curves] if xs is None else list(xs)
    if model.forward == "lattice":
        return [predict(model, th, c, x) for c, x in zip(curves, xs, strict=True)]
    phys = physical(model, th)
    groups: dict = {}
    for i, c in enumerate(curves):
        groups.setdefault((c.w, c.bin, c.dim), []).append(i)
    out: list = [None] * len(curves)
    for idx in groups.values():
        c0 = curves[idx[0]]
        lens = [int(np.shape(xs[i])[0]) for i in idx]
        n = max(lens)
        X = jnp.stack([jnp.pad(jnp.asarray(xs[i], jnp.float64), (0, n - m), mode="edge")
                       for i, m in zip(idx, lens, strict=True)])
        H = jnp.asarray([curves[i].h for i in idx], jnp.float64)
        P = jax.vmap(lambda x, h, c0=c0: _continuum_profile(model, phys, c0, x, h))(X, H)
        for j, (i, m) in enumerate(zip(idx, lens, strict=True)):
            out[i] = phys["amplitude"] * P[j, :m]
    return out


def check_curves(model: FitModel, curves) -> tuple[MeasuredCurve, ...]:
    """Validate that the curves suit the model; returns them as a tuple."""
    curves = tuple(curves)
    if not curves:
        raise ValueError("no curves to fit")
    for c in curves:
        if not isinstance(c, MeasuredCurve):
            raise ValueError(f"curves must be MeasuredCurve objects (data.load_curves / "
                             f"data.make_curve); got {type(c).__name__}")
        if c.dim == 3 and "shift" in model.nuisance and not model.auto_nuisance:
            raise ValueError("a horizontal shift is not defined for axisymmetric (3D) curves "
                             "of the radius r; drop 'shift' from nuisance")
        if model.forward == "lattice":
            scene, h_l = lattice_scene(model, c)
            if abs(h_l - c.h) > 1e-6 * c.h:
                n_l = scene.lattice.layers
                warnings.warn(f"h = {c.h:.6g} d is not a lattice height; using {n_l} "
                              f"layers (h_L = {h_l:.6g} d) and rescaling the profile "
                              f"by h_L/h = {h_l / c.h:.6g}", stacklevel=3)
            if model.kind == "layers":
                layer_groups(_geometry(scene)[1], model.n_groups)
    return curves
