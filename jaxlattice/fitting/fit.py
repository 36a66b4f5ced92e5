r"""Weighted least-squares fits of floor-stress curves, with trustworthy statuses.

The loss of the flat unconstrained parameters x (:mod:`~jaxlattice.fitting.models`) over
one or several curves c (different thicknesses h fitted jointly) with points i is

.. math::  L(x) = \sum_c \sum_i r_{ci}^2 + \sum_g \rho_g^2, \qquad
           r_{ci} = \frac{\hat\sigma_c(x_{ci};x) - \sigma_{ci}}{e_{ci}},

the chi-square of the weighted residuals plus the smoothness penalty residuals rho
(``models.penalty_residuals``), minimised inside the box of the parameters' ranges
(:mod:`~jaxlattice.fitting.bounds`). Steps:

0. **nuisances**: a model made without ``nuisance`` gets those of the data kind
   (:func:`~jaxlattice.fitting.models.resolve_nuisance`, the rule of ``jaxlattice fit``);
1. **start** (:mod:`~jaxlattice.fitting.starts`): the given start or the scene's constants,
   and a coarse log scan of the shape parameters; the best candidate starts
2. **the local solve** (:mod:`~jaxlattice.fitting.engines`, ``optimizer=``): ``"trf"``
   (scipy trust-region reflective with bounds; the default), ``"lm"`` (optimistix
   Levenberg-Marquardt), or optax ``"lbfgs"`` / ``"adam"``. The Jacobian of the residuals
   is exact: ``jax.linearize`` + one tangent per parameter, through the implicit
   differentiation of :func:`jaxlattice.floor_reaction_z` for the lattice;
3. **the verdict** (:mod:`~jaxlattice.fitting.verdict`), the same for every engine:
   ``converged`` only at first-order optimality (scaled gradient <= gtol) with a
   Gauss-Newton step below xtol sigma; otherwise ``stalled``, ``max_steps``, ``at_bound``,
   ``not_identifiable`` or ``nonfinite``. The start is never called a solution unless it
   passes this test;
4. **layered inversions** with more groups than the data resolve (and smoothness 0):
   regularised by GCV (:mod:`~jaxlattice.fitting.regularise`) and refitted; a weight at an
   end of the grid extends it once, and one still at an end is noted; the singular
   values of the data Jacobian and the effective number of parameters are reported;
5. **uncertainties**: ``C = (J^T J)^+`` at the solution (with a penalty its posterior
   covariance); physical parameters by the delta method. Scaled by sqrt(chi2/dof) when the
   data have no error column or the chi-square is improbably large (probability below
   :data:`POOR_FIT_P`); ``uncertainty_scaling`` says which (``none`` | ``sqrt(chi2/dof)``).
6. **the quadratic check and profile intervals** (:mod:`~jaxlattice.fitting.profile`): the
   loss is evaluated one Gauss-Newton sigma either side of the optimum along each shape
   coordinate's covariance column (the other parameters following linearly); where its
   rise is not the quadratic's (1, times the scale, within ``profile.QUADRATIC_RTOL``) the
   likelihood is called non-quadratic, and (``intervals="auto"``) that shape parameter's
   68 % profile-likelihood interval ``{t : min_{phi(x) = t} L(x) <= L_min + s}`` (s the
   scale of step 5) is found by refits of the other parameters; its half-width replaces the
   Gauss-Newton sigma (``interval_method`` names those parameters);
7. **restarts**: a profile point below the end point's loss (by ``profile.LOWER_TOL``
   times the scale) means the local solve ended in a local minimum: it restarts from that
   point (steps 2-6 again, the same penalty weight), at most :data:`MAX_RESTARTS` times,
   and a restart that ends lower is taken (``restarts``, and the message says the losses).

Example
-------
>>> import numpy as np, jaxlattice.continuum as jc
>>> from jaxlattice.fitting import data, models, fit
>>> x = np.linspace(-12.0, 12.0, 41)
>>> s = np.asarray(jc.anisotropic_floor_profile(x, 6.0, 2.0, w=1.0))
>>> c = data.make_curve(x, s, h=6.0, error=0.01 * s.max(), w=1.0)
>>> m = models.make_model("anisotropy", "continuum", nuisance=())
>>> r = fit([c], m, progress=False)
>>> r.status, round(float(r.params["k_ratio"]), 6)
('converged', 2.0)
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from ..solvers import UnconvergedError
from . import bounds as fb
from . import engines as fe
from . import models as fm
from . import profile as fp
from . import regularise as fr
from . import starts as fs
from . import verdict as fv

__all__ = ["FitResult", "FitQualityWarning", "fit", "residuals", "loss", "gauss_newton",
           "OPTIMIZERS", "PARAMETER_RANGE", "UNCERTAINTY_SCALINGS", "REGULARISATION_RULES",
           "INTERVALS", "profile_rise"]

#: the engines of ``fit(optimizer=...)``; the first is the default
OPTIMIZERS = fe.ENGINES
#: the range of the elastic parameters (K2/K1, layer factors): ``bounds.RANGES``
PARAMETER_RANGE = fb.RANGES["k_ratio"]
UNCERTAINTY_SCALINGS = ("none", "sqrt(chi2/dof)", "bootstrap")
REGULARISATION_RULES = ("gcv", "none")
#: ``fit(intervals=...)``: where profile-likelihood intervals replace the Gauss-Newton sigma
#: (:mod:`~jaxlattice.fitting.profile`)
INTERVALS = fp.INTERVALS
#: a chi-square with a smaller probability (given dof) flags a poor fit
POOR_FIT_P = 1e-3
#: most restarts of the local solve from a lower point that its profile refits found
#: (:func:`fit`: a fit that ended in a local minimum goes on from the lower basin)
MAX_RESTARTS = 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit` (an immutable pytree; strings and counts are static).

    Attributes:
      params: physical fitted values (``k_ratio`` or ``layer_factors``, ``amplitude``,
        ``thickness_offset``, ``shift``; unfitted nuisance parameters at their fixed value).
      uncertainty: one standard deviation of each entry of ``params`` (0 for fixed ones),
        scaled as ``uncertainty_scaling`` says; for the shape parameters named in
        ``interval_method`` (unless ``bootstrap``), the half-width ``(hi - lo) / 2`` of
        their profile interval in physical units instead of the Gauss-Newton sigma.
      interval: per entry of ``params``, the 68 % profile-likelihood interval ``(lo, hi)``
        in physical units (arrays of shape ``shape + (2,)``; NaN where not computed: the
        nuisance parameters, and shape parameters not profiled). The interval of a shape
        coordinate phi (log K2/K1, a log factor, nu) is where ``min_{x: phi(x) = t} L(x)
        <= L_min + s`` (L the loss, chi2 plus any penalty; s the scale of the
        uncertainties: 1, or chi2/dof where ``uncertainty_scaling`` is
        ``sqrt(chi2/dof)``), mapped to the physical parameter (exp, or nu itself);
        :mod:`~jaxlattice.fitting.profile`. An end that the profile does not reach inside
        the parameter's range is the range's bound (``interval_open``).
      interval_method: the shape parameters (``models.shape_names``) whose ``interval`` was
        computed by the profile (``intervals="auto"``: those whose quadratic check fired).
      interval_open: ``(name, "lo" | "hi")`` for each interval end that is a bound of the
        range, not reached by the profile.
      quadratic_check: ``(name, rise at -1 sigma, rise at +1 sigma)`` per shape parameter:
        the loss's rise one Gauss-Newton sigma either side along its covariance column, over
        the scale (1 for a quadratic loss; NaN where not evaluated); the likelihood is
        non-quadratic in it where a rise differs from 1 by more than
        ``profile.QUADRATIC_RTOL``.
      theta: unconstrained optimum (the optimiser's variables).
      covariance: ``(P, P)`` covariance of the flat ``theta`` (``names``), same scaling.
      predictions: per curve ``(n_c,)`` fitted stress per unit force at the data x.
      residuals: per curve ``(n_c,)`` normalised residuals (data - fit) / error.
      chi2: sum of squared normalised residuals (no penalty); loss: chi2 + penalty.
      history: ``(iterations,)`` loss per engine iteration; grad_history: gradient norms.
      singular_values: ``(P,)`` singular values of the data Jacobian (whitened residuals,
        flat theta), largest first.
      dof: points minus fitted parameters.
      status: ``converged | stalled | max_steps | at_bound | not_identifiable | nonfinite``
        (:mod:`~jaxlattice.fitting.verdict`).
      steps: engine steps (trf: residual evaluations). names: flat parameter names.
      optimizer: the engine. message: how the fit ended.
      timing: ``(("start", s), ("solve", s), ("verdict", s))``: the start scan (with its
        compilation), the local solve(s) including any regularisation refits, and the
        verdict, uncertainties and bootstrap.
      scaled: whether the uncertainties are scaled (``uncertainty_scaling != "none"``).
      quality: notes that the model does not describe the data (chi2/dof improbably far
        above 1, or below it: errors overestimated), a parameter on a bound or unresolved,
        no significant amplitude, a model error; empty for a good fit. Each is also issued
        as a :class:`FitQualityWarning`.
      uncertainty_scaling: ``"none"`` or ``"sqrt(chi2/dof)"`` (no error column, or a
        chi-square improbably large) or ``"bootstrap"``.
      effective_parameters: ``tr(J_d C J_d^T)``: the rank of the Jacobian without penalty,
        fewer with one.
      regularisation: ``(("rule", "gcv" | "none" | "user"), ("smoothness", w), ...)``;
        with GCV also ``("reason", ...)``, ``("gcv", score)``, ``("grid", ((w, chi2,
        p_eff), ...))``, ``("extended", "" | "low" | "high")`` (the end the grid was
        extended beyond) and ``("edge", "" | "low" | "high")`` (the weight is still at
        that end of the grid: also a quality note).
      at_bound: names of the flat coordinates that ended on a bound (lm: on a saturated
        end of its map, pushed outwards; :mod:`~jaxlattice.fitting.verdict`).
      scaled_gradient, gn_step_sigma: the convergence test's two numbers.
      starts: candidates tried before the local solve (1: no scan).
      restarts: local solves restarted from a lower point that the profile refits found
        (the fit had ended in a local minimum; at most ``MAX_RESTARTS``; the message says
        the losses of those taken).
      model: the :class:`~jaxlattice.fitting.models.FitModel` that was fitted: the one
        given, with its nuisance parameters decided by the data kind when it was made
        without ``nuisance`` (:func:`~jaxlattice.fitting.models.resolve_nuisance`); use it
        with ``theta`` (``models.predict(res.model, res.theta, curve)``).
    """

    params: dict
    uncertainty: dict
    theta: dict
    covariance: jax.Array
    predictions: tuple
    residuals: tuple
    chi2: jax.Array
    loss: jax.Array
    history: jax.Array
    grad_history: jax.Array
    singular_values: jax.Array = None
    interval: dict = None
    dof: int = dataclasses.field(metadata=dict(static=True), default=0)
    status: str = dataclasses.field(metadata=dict(static=True), default="")
    steps: int = dataclasses.field(metadata=dict(static=True), default=0)
    names: tuple = dataclasses.field(metadata=dict(static=True), default=())
    optimizer: str = dataclasses.field(metadata=dict(static=True), default="trf")
    message: str = dataclasses.field(metadata=dict(static=True), default="")
    timing: tuple = dataclasses.field(metadata=dict(static=True), default=())
    scaled: bool = dataclasses.field(metadata=dict(static=True), default=False)
    quality: tuple = dataclasses.field(metadata=dict(static=True), default=())
    uncertainty_scaling: str = dataclasses.field(metadata=dict(static=True), default="none")
    effective_parameters: float = dataclasses.field(metadata=dict(static=True), default=0.0)
    regularisation: tuple = dataclasses.field(metadata=dict(static=True), default=())
    at_bound: tuple = dataclasses.field(metadata=dict(static=True), default=())
    scaled_gradient: float = dataclasses.field(metadata=dict(static=True), default=math.nan)
    gn_step_sigma: float = dataclasses.field(metadata=dict(static=True), default=math.nan)
    starts: int = dataclasses.field(metadata=dict(static=True), default=1)
    restarts: int = dataclasses.field(metadata=dict(static=True), default=0)
    model: fm.FitModel | None = dataclasses.field(metadata=dict(static=True), default=None)
    interval_method: tuple = dataclasses.field(metadata=dict(static=True), default=())
    interval_open: tuple = dataclasses.field(metadata=dict(static=True), default=())
    quadratic_check: tuple = dataclasses.field(metadata=dict(static=True), default=())

    @property
    def good(self) -> bool:
        """Converged, and the model describes the data (no :attr:`quality` warning)."""
        return self.converged and not self.quality

    @property
    def chi2_dof(self) -> float:
        return float(self.chi2) / self.dof if self.dof > 0 else float("nan")

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of the flat parameters ``(P, P)``."""
        C = np.asarray(self.covariance)
        s = np.sqrt(np.clip(np.diag(C), 1e-300, None))
        return C / np.outer(s, s)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def summary(self) -> str:
        """Fitted values +- one sigma, chi2/dof, the status and the notes, one per line."""
        lines = []
        fitted = fm.fitted_params(self.theta)
        for k, v in self.params.items():
            u = self.uncertainty[k]
            v, u = np.atleast_1d(np.asarray(v)), np.atleast_1d(np.asarray(u))
            if k not in fitted:
                lines.append(f"{k} = {', '.join(f'{a:.5g}' for a in v)} (fixed)")
                continue
            iv = np.full(v.shape + (2,), np.nan) if self.interval is None else \
                np.reshape(np.asarray(self.interval[k], float), v.shape + (2,))
            vals = ", ".join(f"{a:.5g} +- {b:.2g}" + (
                f" (profile interval [{c[0]:.4g}, {c[1]:.4g}])" if np.isfinite(c).all() else "")
                for a, b, c in zip(v, u, iv, strict=True))
            lines.append(f"{k} = {vals}")
        lines.append(f"chi2/dof = {self.chi2_dof:.4g} (chi2 {float(self.chi2):.5g}, dof "
                     f"{self.dof}); loss {float(self.loss):.6g}")
        sv = np.asarray(self.singular_values if self.singular_values is not None else [])
        lines.append(f"singular values of the Jacobian: "
                     f"{', '.join(f'{a:.3g}' for a in sv)}; effective parameters "
                     f"{self.effective_parameters:.3g}")
        reg = dict(self.regularisation)
        if reg.get("rule") == "gcv":
            edge = {"low": "; the weakest of its grid", "high": "; the strongest of its grid"}
            lines.append(f"regularised: smoothness {reg['smoothness']:.3g} chosen by "
                         f"generalised cross-validation ({reg.get('reason', '')}"
                         f"{edge.get(reg.get('edge', ''), '')})")
        lines.append(f"status: {self.status} ({self.message}; {self.optimizer}, "
                     f"{self.steps} steps" + (f", {self.restarts} restart(s)"
                                              if self.restarts else "") + ")")
        lines.append(f"uncertainty scaling: {self.uncertainty_scaling}")
        if self.interval_method:
            lines.append(f"profile intervals (68 %, the loss within {fp.DELTA:g} x the scale "
                         f"of its minimum): {', '.join(self.interval_method)}; their "
                         f"uncertainty is the interval's half-width")
        lines += [f"WARNING: {q}" for q in self.quality]
        return "\n".join(lines)


def whiten(curve, d):
    """``d / error`` ``(n,)``, or ``L^-1 d`` with ``C = L L^T`` the Cholesky factor of the
    curve's covariance when it has one (then ``sum whiten(d)^2 = d^T C^-1 d``); a numpy
    ``d`` is whitened by numpy (traceable otherwise)."""
    if isinstance(d, np.ndarray):  # host data (the start scan): numpy, no XLA programs
        if curve.covariance is None:
            return d / np.asarray(curve.error, float)
        import scipy.linalg

        L = np.linalg.cholesky(np.asarray(curve.covariance, float))
        return scipy.linalg.solve_triangular(L, d, lower=True)
    if curve.covariance is None:
        return d / jnp.asarray(curve.error)
    L = jnp.linalg.cholesky(jnp.asarray(curve.covariance))
    return jax.scipy.linalg.solve_triangular(L, d, lower=True)


def residuals(th: dict, model: fm.FitModel, curves) -> jax.Array:
    """Stacked normalised residuals ``(sum n_c,)``: (prediction - data) / error, whitened
    by the covariance for curves that have one (:func:`whiten`)."""
    preds = fm.predict_many(model, th, curves)
    out = [whiten(c, p - jnp.asarray(c.stress)) for p, c in zip(preds, curves, strict=True)]
    return jnp.concatenate(out)


def loss(th: dict, model: fm.FitModel, curves, weight=None) -> jax.Array:
    """chi2 + smoothness penalty (see module docstring); ``weight`` overrides
    ``model.smoothness`` (may be traced)."""
    r = residuals(th, model, curves)
    p = fm.penalty_residuals(model, th, weight)
    return jnp.sum(r**2) + jnp.sum(p**2)


# -- host-side maps of flat parameters: numpy, so that a fit's first call runs no eager XLA
# program per small operation (each compiles on its first use in a process, ~0.01-0.05 s)

_f64 = fm.device_f64


def _host_flat(tree) -> np.ndarray:
    """The leaves of ``tree`` raveled and concatenated in ``ravel_pytree``'s order (numpy)."""
    leaves = [np.ravel(np.asarray(a, np.float64)) for a in jax.tree_util.tree_leaves(tree)]
    return np.concatenate(leaves) if leaves else np.zeros(0)


def _host_unflat(like, flat) -> dict:
    """The inverse of :func:`_host_flat` onto the structure and shapes of ``like`` (float64
    jax arrays)."""
    leaves, treedef = jax.tree_util.tree_flatten(like)
    flat = np.asarray(flat, np.float64)
    out, at = [], 0
    for a in leaves:
        n = int(np.size(a))
        out.append(_f64(flat[at:at + n].reshape(np.shape(a))))
        at += n
    return jax.tree_util.tree_unflatten(treedef, out)


class FitQualityWarning(UserWarning):
    """The fitted model does not describe the data (see :attr:`FitResult.quality`)."""


# -- jitted pieces: curves are arguments (pytrees whose static fields -- h, w, bin, dim -- key
# the compilation), so fits of new data at the same thicknesses and shapes reuse the code; the
# smoothness weight is traced, so a scan over weights compiles once.

def _static(model: fm.FitModel) -> fm.FitModel:
    return dataclasses.replace(model, smoothness=0.0)


def _unravel(model: fm.FitModel):
    return ravel_pytree(fm.init_params(model))[1]


def _stacked_raw(flat, curves, weight, model):
    th = _unravel(model)(flat)
    return jnp.concatenate([residuals(th, model, curves),
                            fm.penalty_residuals(model, th, weight)])


@functools.partial(jax.jit, static_argnames=("model",))
def _stacked(flat, curves, weight, *, model):
    return _stacked_raw(flat, curves, weight, model)


#: XLA options of the residual-and-Jacobian program of a lattice forward solved by the
#: host's direct factorisation: its work is the host solve and the program only assembles
#: and post-processes, so LLVM optimises it at level 0 (the rule of a direct ``jl.solve``,
#: ``solvers.compiler_options``). Measured on the 41 x 20 K2/K1 fit (2 cores, load ~5):
#: compile 1.16 s against 1.98 s at XLA's default, a call 2-4 ms against 1.7-2.4 ms.
HOST_FORWARD_OPTIONS = {"xla_backend_optimization_level": 0}
#: XLA options of a continuum forward's programs: their work is the quadrature of the
#: slab's transform (Bessel functions or cosines at ~800 nodes per point), which LLVM's
#: optimisation (XLA's default level, 2) makes ~3x faster, so it is asked for whatever the
#: process's XLA_FLAGS say. Measured on the 3D three-layer fit of five thicknesses (41
#: points each; 2 cores, load ~2.6): a residual-and-Jacobian call 84 ms at level 0
#: against 30 ms at level 2, the fit 27.7 s against 13.9 s.
CONTINUUM_OPTIONS = {"xla_backend_optimization_level": 2}
#: the XLA options of a fit program, indexed by :func:`_options_index` (None: the process's)
_PROGRAM_OPTIONS = (None, HOST_FORWARD_OPTIONS, CONTINUUM_OPTIONS)


def _host_forward(model: fm.FitModel) -> bool:
    """Whether the fit's forward is a lattice solved by the host's direct factorisation (a
    linear scene: :func:`~jaxlattice.fitting.models.lattice_scene` gives it the exact
    ``linear`` solver)."""
    return model.forward == "lattice" and (model.scene is None or model.scene.is_linear)


def _options_index(model: fm.FitModel) -> int:
    """Which of :data:`_PROGRAM_OPTIONS` suits ``model``'s forward: 1 a host-solved lattice
    (:data:`HOST_FORWARD_OPTIONS`), 2 the continuum (:data:`CONTINUUM_OPTIONS`), 0 any
    other (the process's XLA options)."""
    if _host_forward(model):
        return 1
    return 2 if model.forward == "continuum" else 0


def _stacked_and_jac(flat, curves, weight, *, model):
    """(r (M,), J (M, P)): one forward solve and one tangent per parameter; one compiled
    program per model (and data shapes), every evaluation of a fit -- the start scan, the
    engine, the verdict, the profile -- calls it."""
    return _jitted(_JAC, model)(flat, curves, weight, model=model)


def _predictions_raw(flat, curves, model):
    return tuple(fm.predict_many(model, _unravel(model)(flat), curves))


def _jit_options(raw, static: tuple = ("model",)) -> tuple:
    """``raw`` (keyword-only ``static`` arguments, ``model`` among them) jitted with each
    forward's XLA options (:data:`_PROGRAM_OPTIONS`, in its order)."""
    return tuple(jax.jit(raw, static_argnames=static, compiler_options=o)
                 for o in _PROGRAM_OPTIONS)


def _jitted(programs: tuple, model):
    """The one of a :func:`_jit_options` that suits ``model``'s forward."""
    return programs[_options_index(model)]


_PREDICTIONS = _jit_options(_predictions_raw)


def _predictions(flat, curves, *, model):
    """The model's predictions of the curves (a tuple), jitted like
    :func:`_stacked_and_jac` (with its forward's XLA options)."""
    return _jitted(_PREDICTIONS, model)(flat, curves, model=model)


def _jac_raw(flat, curves, weight, model):
    r, tangent = jax.linearize(lambda f: _stacked_raw(f, curves, weight, model), flat)
    return r, jax.vmap(tangent, out_axes=1)(jnp.eye(flat.size, dtype=flat.dtype))


_JAC = _jit_options(_jac_raw)


# the small maps of the flat parameters, jitted as one program: eager, each of their
# operations compiles a program of its own the first time (tens of them in a fit, ~0.05 s
# each on 2 cores), and three programs cost three compiles where one does
@functools.partial(jax.jit, static_argnames=("model",))
def _at_point(x, *, model):
    """``(d log-shape / d x (S, P), d physical / d x, theta, physical)`` at the flat point
    ``x`` (:func:`_log_shape`, :func:`_physical_flat`; the dicts come back key-sorted)."""
    th = _unravel(model)(x)
    return (jax.jacfwd(lambda f: _log_shape(model, f))(x),
            jax.jacfwd(lambda f: _physical_flat(model, f))(x), th, fm.physical(model, th))


def _log_shape_jac(x, *, model):
    """``d log-shape / d x`` ``(S, P)`` (:func:`_log_shape`)."""
    return _at_point(x, model=model)[0]


def _physical_jac(x, *, model):
    """``d physical / d x`` (flat, :func:`_physical_flat`)."""
    return _at_point(x, model=model)[1]


def _theta_and_physical(x, *, model):
    """``(theta, physical)`` dicts of the flat point ``x``."""
    return _at_point(x, model=model)[2:]


@functools.lru_cache(maxsize=32)
def _lm_fn(model: fm.FitModel):
    """The residual function of the LM engine for ``model`` (one object per model, so that
    its compilation is cached). Its JVP is the materialised forward-mode Jacobian times the
    tangent: optimistix then transposes a dense matrix, never the equilibrium solve."""

    @jax.custom_jvp
    def fn(flat, a):
        return _stacked_raw(flat, a[0], a[1], model)

    @fn.defjvp
    def fn_jvp(primals, tangents):
        flat, a = primals
        r, J = _jac_raw(flat, a[0], a[1], model)
        return r, J @ tangents[0]

    return fn


def _optax_opt(cfg):
    name, lr = cfg
    if name == "lbfgs":
        return optax.lbfgs()
    # Adam with a learning rate halving every 200 steps
    return optax.adam(optax.exponential_decay(lr, transition_steps=200, decay_rate=0.5))


def _optax_step_raw(flat, state, curves, weight, fresh=True, *, model, cfg):
    """One optax step at ``flat``. L-BFGS reuses the loss and gradient its line search
    stored at the point it proposed, unless ``fresh`` (traced): the engine's projection
    moved ``flat`` off that point (or there is none), and the stored pair is another
    point's."""
    opt = _optax_opt(cfg)
    fun = lambda f: jnp.sum(_stacked_raw(f, curves, weight, model) ** 2)
    if cfg[0] == "lbfgs":
        value, grad = jax.lax.cond(
            fresh, lambda f: jax.value_and_grad(fun)(f),
            lambda f: optax.value_and_grad_from_state(fun)(f, state=state), flat)
        upd, state = opt.update(grad, state, flat, value=value, grad=grad, value_fn=fun)
    else:
        value, grad = jax.value_and_grad(fun)(flat)
        upd, state = opt.update(grad, state, flat)
    return optax.apply_updates(flat, upd), state, value, grad


_OPTAX_STEP = _jit_options(_optax_step_raw, ("model", "cfg"))


def _optax_step(flat, state, curves, weight, fresh=True, *, model, cfg):
    """:func:`_optax_step_raw`, jitted with its forward's XLA options (:func:`_jitted`)."""
    return _jitted(_OPTAX_STEP, model)(flat, state, curves, weight, fresh, model=model,
                                       cfg=cfg)


def _physical_flat(model, flat):
    return ravel_pytree(fm.physical(model, _unravel(model)(flat)))[0]


def _log_shape(model, flat):
    """The shape coordinates whose resolution a fit reports (``models.shape_coordinates``):
    log K2/K1, the log layer factors, the transverse log ratios, or nu and the coupling
    over their scales (differences of them, not ratios)."""
    return fm.shape_coordinates(model, fm.physical(model, _unravel(model)(flat)))


# -- the pieces of a fit ------------------------------------------------------------------------

def _check_args(model, curves, optimizer, max_steps, learning_rate, regularise, gtol, xtol,
                intervals="auto"):
    if intervals not in INTERVALS:
        raise ValueError(f"intervals must be one of {', '.join(INTERVALS)}; got {intervals!r}")
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}; got {optimizer!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) \
            or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1; got {max_steps!r}")
    if not (learning_rate > 0 and math.isfinite(learning_rate)):
        raise ValueError(f"learning_rate must be > 0; got {learning_rate}")
    if regularise not in REGULARISATION_RULES:
        raise ValueError(f"regularise must be one of {', '.join(REGULARISATION_RULES)}; got "
                         f"{regularise!r}")
    for name, v in (("gtol", gtol), ("xtol", xtol)):
        if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number > 0; got {v!r}")


def _start(model, params0, lo, hi, names):
    ref = fm.init_params(model)
    if params0 is None:
        th = fs.scene_start(model)
    else:
        th = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), dict(params0))
        if jax.tree_util.tree_structure(th) != jax.tree_util.tree_structure(ref) or any(
                np.shape(a) != np.shape(b) for a, b in zip(jax.tree.leaves(th),
                                                            jax.tree.leaves(ref), strict=True)):
            raise ValueError(f"params0 must have the keys and shapes of models.init_params("
                             f"model): { {k: np.shape(v) for k, v in ref.items()} }")
    x = _host_flat(th)
    bad = [f"{n} = {v:.4g} (range [{a:.4g}, {b:.4g}])" for n, v, a, b in
           zip(names, x, lo, hi, strict=True) if not a <= v <= b]
    if bad:
        raise ValueError(f"the start is outside the parameters' ranges (fitting.bounds.RANGES): "
                         f"{'; '.join(bad)}; start inside the range")
    return th


def _scan(model, th0, curves, weight, lo, hi):
    """The best start among :func:`starts.scan_candidates` (amplitude profiled out)."""
    cands = fs.scan_candidates(model, th0)
    if len(cands) == 1:
        return th0, 1
    key = _static(model)
    ys = np.concatenate([whiten(c, np.asarray(c.stress, float)) for c in curves])
    n = ys.size
    amp = "log_amplitude" in th0
    a_lo, a_hi = fb.RANGES["amplitude"]
    best, best_th = math.inf, th0
    for th in cands:
        if amp:
            th = dict(th, log_amplitude=_f64(0.0))
        flat = _host_flat(th)
        if not np.all((np.asarray(flat) >= lo) & (np.asarray(flat) <= hi)):
            continue
        # the residuals of the program the engine runs next (one compile for the fit)
        r = np.asarray(_stacked_and_jac(_f64(flat), curves, _f64(weight), model=key)[0])
        if not np.all(np.isfinite(r)):
            continue
        pen = float(np.sum(r[n:] ** 2))
        if amp:
            p = r[:n] + ys
            A = float(np.clip(p @ ys / max(float(p @ p), 1e-300), a_lo, a_hi))
            chi = float(np.sum((A * p - ys) ** 2)) + pen
            th = dict(th, log_amplitude=_f64(math.log(A)))
        else:
            chi = float(np.sum(r**2))
        if chi < best:
            best, best_th = chi, th
    return best_th, len(cands)


def _engine(optimizer, model, curves, weight, x0, lo, hi, max_steps, learning_rate, patience):
    key = _static(model)
    w = _f64(weight)
    if optimizer == "trf":
        def rj(x):
            r, J = _stacked_and_jac(_f64(x), curves, w, model=key)
            return np.asarray(r), np.asarray(J)
        return fe.trf(rj, x0, lo, hi, max_steps=max_steps)
    if optimizer == "lm":
        return fe.lm(_lm_fn(key), (curves, w), x0, lo, hi, max_steps=max_steps)
    cfg = (optimizer, float(learning_rate))
    opt = _optax_opt(cfg)

    def init(x):  # strong dtypes, so that the second step does not compile again
        return jax.tree.map(lambda a: jnp.asarray(a, dtype=jnp.asarray(a).dtype),
                            opt.init(jnp.asarray(x)))

    proposed = [None]  # the point the last step proposed (before the projection)

    def step(x, state):
        x = np.asarray(x, float)
        fresh = proposed[0] is None or not np.array_equal(proposed[0], x)
        out = _optax_step(jnp.asarray(x), state, curves, w, jnp.asarray(fresh), model=key,
                          cfg=cfg)
        proposed[0] = np.asarray(out[0], float)
        return out

    patience = (5 if optimizer == "lbfgs" else 50) if patience is None else int(patience)
    return fe.optax_loop(step, init, x0, lo, hi, max_steps=max_steps, patience=patience)


def _examine(model, curves, weight, x, lo, hi, names, n_points, dof, has_errors, gtol, xtol,
             hit_max, saturated=()):
    """Everything the verdict needs at the flat point ``x``; ``saturated``: lm's mask of
    coordinates on a saturated end of its map (``EngineOutcome.saturated``), at a bound
    when the data push them outwards (:func:`verdict.pushing_out`)."""
    key = _static(model)
    r, J = _stacked_and_jac(_f64(x), curves, _f64(weight),
                            model=key)
    r, J = np.asarray(r), np.asarray(J)
    finite = fv.finite(r, J)
    chi2 = float(np.sum(r[:n_points] ** 2))
    total = float(np.sum(r**2))
    if not finite:
        return dict(r=r, J=J, finite=False, chi2=chi2, total=total, la=None, scale=1.0,
                    status=fv.status_of(finite=False, bound_names=(), unresolved=(), la=None,
                                        hit_max=hit_max), bound=(), unresolved=(), p=math.nan)
    la = fv.linear_algebra(J, r, n_data=n_points)
    from scipy.special import chdtrc  # chi2 survival (scipy.stats imports in ~0.3-2 s)

    p = float(chdtrc(dof, chi2)) if dof > 0 else math.nan
    scale = _scale(chi2, dof, has_errors)
    on_face = fb.at_bound(x, lo, hi)
    if len(saturated):
        step = -la.covariance @ (J.T @ r)
        on_face = on_face | (np.asarray(saturated, bool) & fv.pushing_out(x, step, lo, hi))
    bound = tuple(n for n, b in zip(names, on_face, strict=True) if b)
    # shape coordinates resolved? (log K2/K1 or log factors, sigma with the scaling)
    Jl = np.asarray(_log_shape_jac(_f64(x), model=model))
    s_log = np.sqrt(np.clip(np.diag(Jl @ la.covariance @ Jl.T) * scale, 0.0, None))
    inf_cols = np.isinf(la.sigma)
    if inf_cols.any():
        s_log = np.where((np.abs(Jl[:, inf_cols]) > 0).any(1), np.inf, s_log)
    shape_names = fm.shape_names(model)
    unresolved = tuple(n for n, s in zip(shape_names, s_log, strict=True)
                       if not s < fv.RESOLVED_SIGMA)
    status = fv.status_of(finite=True, bound_names=bound, unresolved=unresolved, la=la,
                          hit_max=hit_max, gtol=gtol, xtol=xtol)
    return dict(r=r, J=J, finite=True, chi2=chi2, total=total, la=la, scale=scale,
                status=status, bound=bound, unresolved=unresolved, p=p)


def _scale(chi2: float, dof: int, has_errors: bool) -> float:
    """The covariance's scale: chi2/dof without an error column or for an improbably large
    chi-square (probability below :data:`POOR_FIT_P`), else 1."""
    from scipy.special import chdtrc  # chi2 survival (scipy.stats imports in ~0.3-2 s)

    poor = dof > 0 and float(chdtrc(dof, chi2)) < POOR_FIT_P
    return chi2 / dof if dof > 0 and (not has_errors or poor) else 1.0


def _needs_regularisation(model, ex, regularise):
    if regularise != "gcv" or model.kind != "layers" or model.smoothness > 0 \
            or model.n_groups < 2 or not ex["finite"]:
        return ""
    if ex["status"][0] in ("not_identifiable", "at_bound"):
        return f"the unregularised fit is {ex['status'][0]}"
    return ""


def _final_uncertainties(model, curves, weight, x, lo, hi, phys, ex, optimizer, max_steps,
                         learning_rate, patience, bootstrap, seed, P, intervals="none"):
    """The uncertainties of the end point: from the Jacobian (:func:`_uncertainties`,
    scaled by sqrt(chi2/dof) where the examination says so) or, for curves with
    realisations, the bootstrap; then the quadratic check and the profile intervals
    (:func:`_intervals`). Returns a dict: ``C``, ``sig``, ``sv``, ``p_eff``, ``sgrad``,
    ``gn``, ``scaling``, ``note`` (for the message) and :func:`_intervals`' entries."""
    C, sig, sv, p_eff, sgrad, gn = _uncertainties(model, x, phys, ex, P)
    scaling, note = ("sqrt(chi2/dof)" if ex["scale"] != 1.0 else "none"), ""
    if ex["finite"]:
        boot = _bootstrap_uncertainty(model, curves, weight, x, lo, hi, phys, optimizer,
                                      max_steps, learning_rate, patience, bootstrap, seed, P)
        if boot is not None:
            C, sig, note = boot
            scaling = "bootstrap"
    out = dict(C=C, sig=sig, sv=sv, p_eff=p_eff, sgrad=sgrad, gn=gn, scaling=scaling)
    out.update(_intervals(model, curves, weight, x, lo, hi, phys, ex, sig, intervals,
                          replace=scaling != "bootstrap"))
    out["note"] = note + out.pop("message")
    return out


def _intervals(model, curves, weight, x, lo, hi, phys, ex, sig, intervals, *, replace=True):
    """The quadratic check and the profile intervals at the end point
    (:func:`profile.shape_intervals`) on the loss the covariance describes (chi2 plus the
    penalty of ``weight``, the fit's compiled residuals and Jacobian), in its scaling."""
    iv = {k: _f64(np.full(np.shape(v) + (2,), np.nan)) for k, v in phys.items()}
    if not ex["finite"] or ex["la"] is None:
        return dict(sig=sig, interval=iv, method=(), open=(), check=(), message="",
                    notes=[], lower=None, basin=None)
    key, w = _static(model), _f64(weight)
    rj = fp.memo(lambda f: tuple(map(np.asarray, _stacked_and_jac(
        jnp.asarray(f), curves, w, model=key))))
    A = np.asarray(_log_shape_jac(_f64(x), model=model))
    resolved = ~np.any((np.abs(A) > 0) & np.isinf(ex["la"].sigma)[None, :], axis=1)
    out = fp.shape_intervals(model, rj, x, ex["la"].covariance * ex["scale"], A, resolved,
                             lo, hi, phys, sig, iv, scale=ex["scale"], loss_min=ex["total"],
                             status=ex["status"][0], intervals=intervals, replace=replace)
    for k in ("sig", "interval"):
        out[k] = {n: _f64(v) for n, v in out[k].items()}
    return out


def _adopt(reg: dict, reason: str, hist: list, ghist: list, say):
    """The regularised fit ``reg`` (:func:`_regularised`) taken: its histories appended to
    ``hist``, ``ghist``; returns ``(weight, x, examination, regularisation record)``."""
    hist += reg["history"]
    ghist += reg["grad_history"]
    say(f"fit: {reason}; GCV smoothness {reg['weight']:.3g}")
    regul = (("rule", "gcv"), ("smoothness", reg["weight"]), ("reason", reason),
             ("gcv", reg["score"]), ("grid", reg["grid"]), ("edge", reg["edge"]),
             ("extended", reg["extended"]))
    return reg["weight"], reg["x"], reg["ex"], regul


def fit(curves, model: fm.FitModel, params0: dict | None = None, *, optimizer: str = "trf",
        max_steps: int = 200, learning_rate: float = 0.05, gtol: float = fv.GTOL,
        xtol: float = fv.XTOL, patience: int | None = None, scan: bool = True,
        regularise: str = "gcv", bootstrap: int | None = None, seed: int = 0,
        intervals: str = "auto", progress: bool = False, throw: bool = False) -> FitResult:
    """Fit ``model`` to ``curves`` (one or several :class:`MeasuredCurve`, fitted jointly).

    Args:
      curves: sequence of curves (e.g. ``data.load_curves(path)``); every curve contributes
        its chi-square with its own thickness h.
      model: a :class:`~jaxlattice.fitting.models.FitModel` (``models.make_model``); one
        made without ``nuisance`` gets those of the data kind,
        :func:`~jaxlattice.fitting.models.resolve_nuisance` (the rule of ``jaxlattice
        fit``; ``FitResult.model`` is the model fitted).
      params0: unconstrained start (``models.init_params``), inside the ranges of
        :mod:`~jaxlattice.fitting.bounds`; default the scene's constants
        (:func:`~jaxlattice.fitting.starts.scene_start`). For a model whose nuisances the
        data decide, entries of nuisances the data kind does not fit (a shift of point
        values) are dropped.
      optimizer: ``"trf"`` (default), ``"lm"``, ``"lbfgs"`` or ``"adam"``
        (:mod:`~jaxlattice.fitting.engines`).
      max_steps: step limit (>= 1; trf: residual evaluations, lm: iterations, optax: steps).
      learning_rate: Adam's initial rate (log params), halved every 200 steps.
      gtol, xtol: the convergence test (:mod:`~jaxlattice.fitting.verdict`): scaled
        gradient <= gtol and Gauss-Newton step <= xtol sigma.
      patience: optax engines: steps without progress before they stop (5 / 50).
      scan: try the log scan of the shape parameters before the local solve.
      regularise: ``"gcv"`` (default): a layers fit with smoothness 0 that is
        ``not_identifiable`` or ``at_bound`` is regularised by generalised cross-validation
        and refitted (a weight at an end of the grid extends it once; one still at an end
        is said: ``regularisation`` ``("edge", "low" | "high")`` and a quality note);
        ``"none"``: never.
      bootstrap: resamples of the realisations (curves with ``realisations``: per-packing
        curves) refitted for the uncertainties (``uncertainty_scaling = "bootstrap"``);
        None: 50 when a curve has realisations, else 0. seed: the resampling's seed.
      intervals: ``"auto"`` (default): profile-likelihood intervals of the shape parameters
        whose quadratic check fires (:mod:`~jaxlattice.fitting.profile`), for a fit ended
        converged or on a bound: ``interval``, ``interval_method``, their ``uncertainty``
        the interval's half-width (a bootstrap's stays) and a message part; ``"profile"``:
        every shape parameter; ``"none"``: none (the check runs; without profiles there is
        no restart from one either). A profile: 20-90 evaluations.
      progress: print one line per stage (scan, solve, regularisation) to stderr.
      throw: False (default, as every entry point whose result carries its status);
        True raises :class:`~jaxlattice.solvers.UnconvergedError` unless ``converged``.

    Returns a :class:`FitResult`.
    """
    curves = tuple(curves)
    model, params0 = _resolved(model, curves, params0)
    curves = fm.check_curves(model, curves)
    _check_args(model, curves, optimizer, max_steps, learning_rate, regularise, gtol, xtol,
                intervals)
    names, lo, hi, th0, n_points, dof = _problem(model, curves, params0)
    has_errors = all(c.has_error for c in curves)
    say = _say if progress else (lambda *a: None)

    t0 = time.perf_counter()
    weight = float(model.smoothness)
    starts = 1
    if scan:
        th0, starts = _scan(model, th0, curves, weight, lo, hi)
        say(f"fit: scanned {starts} start(s)")
    t_start = time.perf_counter() - t0
    x0 = _host_flat(th0)
    cfg = dict(optimizer=optimizer, max_steps=max_steps, learning_rate=learning_rate,
               patience=patience, gtol=gtol, xtol=xtol, regularise=regularise)
    prob = (model, curves, lo, hi, names, n_points, dof, has_errors)
    loc = _local(prob, cfg, weight, x0, say)
    t1 = time.perf_counter()
    u = _final_uncertainties(model, curves, loc["weight"], loc["x"], lo, hi, loc["phys"],
                             loc["ex"], optimizer, max_steps, learning_rate, patience,
                             bootstrap, seed, len(names), intervals)
    loc, u, restarts, t_restart = _restarts(prob, cfg, loc, u, bootstrap, seed, intervals,
                                            say)
    ex, x, phys = loc["ex"], loc["x"], loc["phys"]
    status, message = ex["status"]
    message += loc["suffix"] + u["note"] + loc["restart_note"]
    preds, res = _predictions_and_residuals(model, curves, x, ex["r"] if ex["finite"] else None)
    notes = _quality(model, curves, loc["th"], phys, u["sig"], ex, dof, has_errors, status,
                     u["scaling"], loc["regul"], preds) + u["notes"]
    t_verdict = time.perf_counter() - t1 - t_restart
    _announce(notes, throw, status, message)
    return _result(u, ex, params=dict(phys), theta=loc["th"], predictions=tuple(preds),
                   residuals=tuple(res), history=_host(loc["hist"]),
                   grad_history=_host(loc["ghist"]), dof=int(dof), status=status,
                   steps=int(loc["steps"]), names=names, optimizer=optimizer, message=message,
                   quality=tuple(notes),
                   timing=(("start", t_start), ("solve", t1 - t0 - t_start + t_restart),
                           ("verdict", t_verdict)),
                   regularisation=loc["regul"], starts=int(starts), restarts=int(restarts),
                   model=model)



def _local(prob, cfg, weight, x0, say, regularise=None) -> dict:
    """The local solve from the flat start ``x0`` with the penalty weight ``weight``: the
    engine, the examination of its end point and, where it asks for it
    (:func:`_needs_regularisation`; ``regularise`` overrides ``cfg``'s rule), the GCV
    regularisation. ``prob``: ``(model, curves, lo, hi, names, n_points, dof,
    has_errors)``; ``cfg``: the engine's options. Returns a dict: ``x``, ``ex``, ``weight``,
    ``regul``, ``th``, ``phys``, ``steps``, ``hist``, ``ghist``, ``suffix`` (the engine's
    words for a nonfinite end), ``total0`` (the engine end's loss, before any
    regularisation) and ``restart_note`` (empty)."""
    model, curves, lo, hi, names, n_points, dof, has_errors = prob
    out = _engine(cfg["optimizer"], model, curves, weight, x0, lo, hi, cfg["max_steps"],
                  cfg["learning_rate"], cfg["patience"])
    say(f"fit: {out.reason} ({out.steps} steps)")
    steps, hist, ghist = out.steps, list(out.history), list(out.grad_history)
    ex = _examine(model, curves, weight, out.x, lo, hi, names, n_points, dof, has_errors,
                  cfg["gtol"], cfg["xtol"], out.hit_max, out.saturated)
    x, total0 = out.x, ex["total"] if ex["finite"] else math.nan
    regul = (("rule", "user" if weight > 0 else "none"), ("smoothness", weight))
    reason = _needs_regularisation(model, ex, cfg["regularise"] if regularise is None
                                   else regularise)
    if reason:
        reg = _regularised(model, curves, cfg["optimizer"], x, lo, hi, names, n_points, dof,
                           has_errors, cfg["gtol"], cfg["xtol"], cfg["max_steps"],
                           cfg["learning_rate"], cfg["patience"])
        steps += reg["steps"]
        if reg["found"]:
            weight, x, ex, regul = _adopt(reg, reason, hist, ghist, say)
    suffix = f" ({out.reason})" if out.nonfinite and ex["status"][0] != "nonfinite" else ""
    th, phys = _theta_and_physical(_f64(x), model=model)
    phys = {k: phys[k] for k in fm.physical_names(model)}  # a jitted dict comes back sorted
    return dict(x=x, ex=ex, weight=weight, regul=regul, th=th, phys=phys, steps=steps,
                hist=hist, ghist=ghist, suffix=suffix, total0=total0, restart_note="")


def _restarts(prob, cfg, loc, u, bootstrap, seed, intervals, say):
    """A fit whose profile refits found a lower point than its end (``u["lower"]``,
    :func:`profile.shape_intervals`) ended in a local minimum: its local solve restarts
    from that point, with the same penalty weight, at most :data:`MAX_RESTARTS` times; a
    restart whose end is lower is taken (its uncertainties and intervals recomputed; a fit
    not yet regularised may be regularised from there). Returns ``(loc, u, restarts,
    seconds)``; the taken restarts are said in ``loc["restart_note"]`` (the message)."""
    model, curves, lo, hi, names = prob[:5]
    t, restarts, said = time.perf_counter(), 0, []
    while restarts < MAX_RESTARTS:
        start, origin = ((u.get("lower"), "a lower point a profile refit found")
                         if u.get("lower") is not None else
                         (u.get("basin"), "another basin of its profile over the range"))
        if start is None:
            break
        restarts += 1
        first = dict(loc["regul"]).get("rule") != "gcv"
        new = _local(prob, cfg, loc["weight"], np.asarray(start, float), say,
                     regularise=None if first else "none")
        if not (new["ex"]["finite"] and new["total0"] < loc["ex"]["total"]):
            break
        said.append(f"from {origin}: loss {loc['ex']['total']:.6g} -> {new['total0']:.6g}")
        say(f"fit: restarted {said[-1]}")
        new.update(steps=loc["steps"] + new["steps"], hist=loc["hist"] + new["hist"],
                   ghist=loc["ghist"] + new["ghist"])
        loc = new
        u = _final_uncertainties(model, curves, loc["weight"], loc["x"], lo, hi, loc["phys"],
                                 loc["ex"], cfg["optimizer"], cfg["max_steps"],
                                 cfg["learning_rate"], cfg["patience"], bootstrap, seed,
                                 len(names), intervals)
    if said:
        loc = dict(loc, restart_note=f"; restarted {len(said)}x ({'; '.join(said)})")
    return loc, u, restarts, time.perf_counter() - t

def _result(u: dict, ex: dict, **fields) -> FitResult:
    """The :class:`FitResult` of ``fields`` and the end point's uncertainties ``u``
    (:func:`_final_uncertainties`) and examination ``ex`` (:func:`_examine`)."""
    return FitResult(uncertainty=u["sig"], covariance=_f64(u["C"]),
                     chi2=_f64(ex["chi2"]), loss=_f64(ex["total"]),
                     singular_values=_f64(u["sv"]), interval=u["interval"],
                     scaled=u["scaling"] != "none", uncertainty_scaling=u["scaling"],
                     effective_parameters=float(u["p_eff"]), at_bound=ex["bound"],
                     scaled_gradient=float(u["sgrad"]), gn_step_sigma=float(u["gn"]),
                     interval_method=u["method"], interval_open=u["open"],
                     quadratic_check=u["check"], **fields)


def _resolved(model, curves, params0):
    """The model with its nuisances decided by the data (:func:`models.resolve_nuisance`)
    and ``params0`` restricted to its keys (a start made by ``init_params`` of the
    unresolved model carries a shift that point values do not fit)."""
    if not isinstance(model, fm.FitModel) or not model.auto_nuisance:
        return model, params0
    if not all(isinstance(c, fm.MeasuredCurve) for c in curves):
        return model, params0  # check_curves says what is wrong
    resolved = fm.resolve_nuisance(model, curves)
    if params0 is not None:
        keep = set(fm.init_params(resolved))
        params0 = {k: v for k, v in dict(params0).items()
                   if k in keep or k not in set(fm.init_params(model))}
    return resolved, params0


def _host(values) -> jax.Array:
    """A float64 array of a list of numbers, placed without a compiled conversion (a list
    of a new length would compile one: a second fit must compile nothing)."""
    return jax.device_put(np.asarray(values, np.float64))


def _announce(notes, throw: bool, status: str, message: str) -> None:
    """The quality notes as :class:`FitQualityWarning` s (attributed to the caller of
    :func:`fit`); with ``throw``, an :class:`UnconvergedError` unless converged."""
    for note in notes:
        warnings.warn(note, FitQualityWarning, stacklevel=3)
    if throw and status != "converged":
        raise UnconvergedError(f"fit: {status}: {message}")


def _problem(model, curves, params0):
    """The fit's parameters: their names, bounds (flat), start, the number of points and
    the degrees of freedom (a ValueError when there are fewer points than parameters)."""
    names = fm.param_names(fm.init_params(model))
    lo_d, hi_d = fb.theta_bounds(model, curves)
    lo, hi = _host_flat(lo_d), _host_flat(hi_d)
    th0 = _start(model, params0, lo, hi, names)
    n_points = sum(c.n for c in curves)
    dof = n_points - len(names)
    if dof <= 0:
        raise ValueError(f"{n_points} data point(s) for {len(names)} fitted parameter(s) "
                         f"({', '.join(names)}): a fit needs more points than "
                         f"parameters; add data or fit fewer nuisance parameters "
                         f"(nuisance=() / --nuisance none)")
    return names, lo, hi, th0, n_points, dof


def _bootstrap_uncertainty(model, curves, weight, x, lo, hi, phys, optimizer, max_steps,
                           learning_rate, patience, bootstrap, seed, P: int):
    """``(covariance, standard deviations, note)`` from refits of resampled realisations
    (``bootstrap`` resamples; None: 50 when a curve has realisations, else none), or None
    when there is no bootstrap or fewer than two resamples ended finite."""
    n_boot = (50 if any(c.realisations is not None for c in curves) else 0) \
        if bootstrap is None else int(bootstrap)
    if n_boot <= 0:
        return None
    samples, failed = _bootstrap(model, curves, weight, x, lo, hi, optimizer, max_steps,
                                 learning_rate, patience, n_boot, seed)
    if len(samples) < 2:
        return None
    C = np.cov(np.asarray(samples).T).reshape(P, P)
    ph = np.asarray([np.asarray(_physical_flat(model, jnp.asarray(b))) for b in samples])
    sig = dict(_host_unflat(phys, ph.std(0, ddof=1)))
    note = (f"; uncertainties from a bootstrap over the realisations ({len(samples)} "
            f"resamples")
    note += f", {failed} not finite)" if failed else ")"
    return C, sig, note


def _regularised(model, curves, optimizer, x, lo, hi, names, n_points, dof, has_errors,
                 gtol, xtol, max_steps, learning_rate, patience) -> dict:
    """The layers fit refitted over the smoothness grid (:data:`regularise.GRID`, each fit
    started from the last finite one) and the weight generalised cross-validation picks
    among the fits that end inside the range; a pick at an end of the grid extends it once
    beyond that end (:func:`regularise.extension`). Returns ``found`` (False: no fit ended
    inside the range), ``weight``, ``x``, ``ex`` (its examination), ``score``, ``grid``
    (weight, chi2, effective parameters per weight, largest first), ``edge`` (``"low"`` |
    ``"high"`` when the pick is still at an end of the extended grid, else ``""``),
    ``extended`` (the side extended, or ``""``), ``steps`` and the histories."""
    inner = lambda v: np.clip(v, lo + 1e-6 * (hi - lo), hi - 1e-6 * (hi - lo))  # noqa: E731
    steps = 0

    def sweep(weights, xw):
        nonlocal steps
        rows = []
        for lam in weights:
            o = _engine(optimizer, model, curves, float(lam), xw, lo, hi, max_steps,
                        learning_rate, patience)
            e = _examine(model, curves, float(lam), o.x, lo, hi, names, n_points, dof,
                         has_errors, gtol, xtol, o.hit_max, o.saturated)
            steps += o.steps
            p_eff = e["la"].effective_parameters if e["la"] is not None else np.nan
            rows.append((float(lam), e["chi2"], p_eff, e["finite"] and not e["bound"], o, e))
            if e["finite"]:
                xw = inner(o.x)
        return rows

    def pick(rows):
        scores = fr.gcv_scores(n_points, [r_[1] for r_ in rows], [r_[2] for r_ in rows])
        scores = np.where([r_[3] for r_ in rows], scores, np.inf)
        return (int(np.argmin(scores)), scores) if np.isfinite(scores).any() else (-1, scores)

    rows = sweep(fr.GRID, inner(x))
    k, scores = pick(rows)
    extended = fr.edge(k, len(rows)) if k >= 0 else ""
    if extended == "low":  # onwards from the weakest penalty's solution
        last = next((r_[4].x for r_ in rows[::-1] if r_[5]["finite"]), x)
        rows = rows + sweep(fr.extension(fr.GRID, "low"), inner(last))
    elif extended == "high":  # upwards from the strongest penalty's solution
        rows = sweep(fr.extension(fr.GRID, "high"), inner(rows[0][4].x))[::-1] + rows
    if extended:
        k, scores = pick(rows)
    out = {"found": k >= 0, "steps": steps, "extended": extended}
    if out["found"]:
        lam, _, _, _, o, e = rows[k]
        out.update(weight=lam, x=o.x, ex=e, score=float(scores[k]),
                   history=list(o.history), grad_history=list(o.grad_history),
                   grid=tuple((r_[0], r_[1], r_[2]) for r_ in rows),
                   edge=fr.edge(k, len(rows)))
    return out


def _uncertainties(model, x, phys, ex, P: int):
    """The covariance of the fitted parameters from the Jacobian at the solution (scaled
    by ``ex["scale"]``), the physical parameters' standard deviations (infinite where an
    unresolved direction reaches them), the singular values, the effective number of
    parameters, the scaled gradient and the Gauss-Newton step (NaN without a Jacobian)."""
    if ex["la"] is not None:
        C = ex["la"].covariance * ex["scale"]
        Jp = np.asarray(_physical_jac(_f64(x), model=model))
        sig_flat = np.sqrt(np.clip(np.diag(Jp @ C @ Jp.T), 0.0, None))
        inf = np.isinf(ex["la"].sigma)
        if inf.any():
            sig_flat = np.where(np.any(np.abs(Jp[:, inf]) > 0, axis=1), np.inf, sig_flat)
        sig = _host_unflat(phys, sig_flat)
        la = ex["la"]
        return (C, sig, la.singular_values, la.effective_parameters, la.scaled_gradient,
                la.gn_step_sigma)
    sig = jax.tree.map(lambda a: _f64(np.full(np.shape(a), np.nan)), phys)
    return (np.full((P, P), np.nan), sig, np.full(P, np.nan), math.nan, math.nan, math.nan)


def _predictions_and_residuals(model, curves, x, r=None):
    """The model's prediction of each curve at the solution and its whitened residuals.
    ``r``: the stacked residuals at ``x`` that the verdict computed (:func:`_examine`, data
    rows first: ``whiten(c, prediction - data)``), when finite: the predictions are read off
    them (data + error r, or data + L r with a covariance C = L L^T), so that the forward
    model is not compiled once more for the end point."""
    if r is not None and np.all(np.isfinite(r)):
        preds, res, k = [], [], 0
        for c in curves:
            rc = np.asarray(r[k:k + c.n], float)
            k += c.n
            d = np.asarray(c.stress, float)
            if c.covariance is None:
                preds.append(d + np.asarray(c.error, float) * rc)
            else:
                preds.append(d + np.linalg.cholesky(np.asarray(c.covariance, float)) @ rc)
            res.append(-rc)
        return preds, res
    preds_all = _predictions(jnp.asarray(x), curves, model=_static(model))
    preds, res = [], []
    for c, p in zip(curves, preds_all, strict=True):
        p = np.asarray(p)
        preds.append(p)
        res.append(np.asarray(whiten(c, jnp.asarray(np.asarray(c.stress) - p))))
    return preds, res


def _bootstrap(model, curves, weight, x, lo, hi, optimizer, max_steps, learning_rate,
               patience, n, seed):
    """Flat optima of ``n`` refits (from ``x``, no scan) to curves whose realisations are
    resampled with replacement (weights kept); returns (finite optima, number not finite)."""
    rng = np.random.default_rng(seed)
    xs, failed = [], 0
    inner = np.clip(x, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    for _ in range(n):
        cs = []
        for c in curves:
            if c.realisations is None:
                cs.append(c)
                continue
            R = np.asarray(c.realisations)
            pick = R[rng.integers(0, R.shape[0], R.shape[0])]
            cs.append(dataclasses.replace(c, stress=pick.mean(0), realisations=pick))
        o = _engine(optimizer, model, tuple(cs), weight, inner, lo, hi, max_steps,
                    learning_rate, patience)
        if o.nonfinite or not np.all(np.isfinite(o.x)):
            failed += 1
        else:
            xs.append(np.asarray(o.x))
    return xs, failed


def _say(msg: str) -> None:
    import sys

    print(msg, file=sys.stderr)


def _quality(model, curves, th, phys, sig, ex, dof, has_errors, status, scaling,
             regularisation=(), preds=None):
    """The notes of a finished fit (each also a :class:`FitQualityWarning`). ``preds``: the
    model's predictions of the curves at ``th`` where they are known."""
    notes = []
    gcv_note = _gcv_edge_note(dict(regularisation))
    if gcv_note:
        notes.append(gcv_note)
    chi2, p = ex["chi2"], ex["p"]
    if has_errors and dof > 0 and math.isfinite(chi2) and p < POOR_FIT_P:
        ratio = chi2 / dof
        how = ("uncertainties from the bootstrap over the realisations" if
               scaling == "bootstrap" else
               f"uncertainties scaled by sqrt(chi2/dof) = {math.sqrt(ratio):.3g}")
        notes.append(f"chi2/dof = {ratio:.3g} is far above 1 (probability {p:.1e} for dof "
                     f"{dof}): the model does not describe the data within their errors; "
                     f"{how}")
    if has_errors and dof > 0 and math.isfinite(chi2):
        from scipy.special import chdtr  # chi2 cdf (scipy.stats imports in ~0.3-2 s)

        low = float(chdtr(dof, chi2))
        if low < POOR_FIT_P:
            notes.append(f"chi2/dof = {chi2 / dof:.3g} is far below 1 (probability {low:.1e} "
                         f"for dof {dof}): the error bars are larger than the scatter "
                         f"(overestimated, or correlated points: give a covariance or the "
                         f"realisations); the uncertainties are then too large")
    if "amplitude" in model.nuisance:
        a, s = float(phys["amplitude"]), float(sig["amplitude"])
        if not abs(a) > 2.0 * s:
            notes.append(f"amplitude = {a:.3g} +- {s:.2g} is consistent with 0: the data show "
                         f"no significant response, so the elastic parameters are not "
                         f"determined by them")
    for n in ex["bound"]:
        key = "k_ratio" if "k_ratio" in n else ("layer_factors" if "factors" in n else
                                                n.replace("log_", ""))
        v = np.atleast_1d(np.asarray(phys[key], float))
        notes.append(f"{n} ended on the bound of its range ({key} = "
                     f"{np.array2string(v, precision=4)}, range "
                     f"{fb.range_text(key, curves)}): the data push it out of the physical "
                     f"range (noise, or a model that cannot describe them); the value is a "
                     f"bound, not an estimate")
    if ex["unresolved"]:
        names = ", ".join(ex["unresolved"])
        notes.append(f"{names} not resolved by the data ({fv.unresolved_rule(names)}): "
                     f"{fv.unresolved_fix(names)}")
    if status == "converged":
        note = _discreteness(model, th, curves, preds)
        if note:
            notes.append(note)
    return notes


def _gcv_edge_note(reg: dict) -> str:
    """The note of a GCV weight at an end of its (once extended) grid, or ``""``."""
    side = reg.get("edge", "")
    if reg.get("rule") != "gcv" or not side:
        return ""
    grid = [g[0] for g in reg.get("grid", ())]
    span = f"grid {max(grid):.3g} .. {min(grid):.3g}" if grid else "its grid"
    ext = " (extended once)" if reg.get("extended") == side else ""
    lam = reg["smoothness"]
    if side == "low":
        return (f"GCV chose smoothness {lam:.3g}, the weakest penalty of its {span}{ext}: "
                f"its minimum may lie at a weaker one, towards the unregularised fit that "
                f"the data do not resolve; the weight is the grid's limit, not the rule's "
                f"optimum (give a smoothness, or fit fewer layer groups)")
    return (f"GCV chose smoothness {lam:.3g}, the strongest penalty of its {span}{ext}: the "
            f"data prefer a homogeneous stack (all layer factors alike); they do not resolve "
            f"the groups (fit fewer layer groups)")


#: thickest slab (d) whose continuum fit is checked against the lattice (discreteness is a
#: surface and near-field effect: it fades with depth, and thick lattices cost seconds)
_DISCRETE_H = 30.0


def _discreteness(model, th, curves, cont=None) -> str:
    """The continuum forward's model error: at the fitted parameters, the triangular lattice
    of the same K2/K1 (anisotropy) or the same layer factors (layers: the lattice's bond
    layers in the groups of :func:`~jaxlattice.fitting.models.layer_groups`) and thickness
    against the continuum, in units of the data's errors. When the two differ by more than
    the noise (chi2 between them above the points' number) the continuum's parameters are
    effective values, not a lattice's spring constants: say so
    (:func:`~jaxlattice.fitting.verdict.model_error_note`). 2D only: in 3D the continuum
    slabs (hcp for the anisotropy, an isotropic base for the layers) are not a cubic
    lattice's, so there is no like-for-like lattice to compare with."""
    if model.forward != "continuum" or model.kind not in ("anisotropy", "layers") or any(
            c.dim != 2 or c.h > _DISCRETE_H for c in curves):
        return ""
    lattice = dataclasses.replace(model, forward="lattice", nuisance=tuple(
        n for n in model.nuisance if n != "thickness_offset"))
    th_l = {k: v for k, v in th.items() if k != "thickness_offset"}
    flat = lambda t: _f64(_host_flat(t))
    cs = tuple(curves)
    try:  # jitted, both (eagerly each operation of the two forwards compiled on its own)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if cont is None:
                cont = _predictions(flat(th), cs, model=_static(model))
            latt = _predictions(flat(th_l), cs, model=_static(lattice))
    except (ValueError, UnconvergedError):  # no lattice for these curves: nothing to compare
        return ""
    # an unconverged lattice solve is NaN under jit: then there is nothing to compare either
    diff = [np.asarray(a) - np.asarray(b) for a, b in zip(cont, latt, strict=True)]
    d2 = float(sum(np.sum((d / np.asarray(c.error)) ** 2) for d, c in zip(diff, curves,
                                                                           strict=True)))
    n = sum(c.n for c in curves)
    if not d2 > n:
        return ""
    return fv.model_error_note(model.kind, [c.h for c in curves], d2, n)


def profile_rise(result: FitResult, curves, name: str, values) -> np.ndarray:
    r"""The profile likelihood of a fit in one shape parameter, at physical values.

    ``rise(v) = (min_{x: p(x) = v} L(x) - L(x_hat)) / s`` ``(n,)``: the other parameters
    refitted (inside their ranges) with the shape parameter ``name`` (``models.shape_names``
    of ``result.model``: ``"k_ratio"``, ``"layer_factors[g]"``, ``"nu"``) held at each of
    ``values`` (its physical units), L the fit's loss (chi2 plus its penalty), x_hat its end
    point and s the scale of its uncertainties (1, or chi2/dof where they are scaled). 1 at
    the ends of ``result.interval``; ``sqrt(rise)`` is the profile's pull of a value, and
    ``rise < 4`` puts it inside the 2-sigma (95 %) profile interval. ``curves``: the curves
    that were fitted. NaN where a refit is not finite.
    """
    model, curves = result.model, fm.check_curves(result.model, tuple(curves))
    names = fm.shape_names(model)
    if name not in names:
        raise ValueError(f"name must be one of {', '.join(names)}; got {name!r}")
    weight = float(dict(result.regularisation).get("smoothness", model.smoothness))
    _, lo, hi, _, n_points, dof = _problem(model, curves, result.theta)
    x = _host_flat(result.theta)
    key = _static(model)
    rj = fp.memo(lambda f: tuple(map(np.asarray, _stacked_and_jac(
        _f64(f), curves, _f64(weight), model=key))))
    r, J = rj(x)
    scale = _scale(float(np.sum(r[:n_points] ** 2)), dof, all(c.has_error for c in curves))
    C = fv.linear_algebra(J, r, n_data=n_points).covariance * scale
    A = np.asarray(_log_shape_jac(_f64(x), model=model))
    k = names.index(name)
    v = np.atleast_1d(np.asarray(values, float))
    phi = fp.shape_coordinate(model, name, v)
    return (fp.profile_loss(rj, x, C, A[k], lo, hi, phi) - rj.loss(x)) / scale


def gauss_newton(th: dict, model: fm.FitModel, curves, *, scale: float = 1.0):
    """Gauss-Newton covariance of the flat unconstrained parameters and of the physical ones
    at ``th``: ``(C_theta (P, P), phys dict, sigma dict)``; ``scale`` multiplies C.
    Undetermined directions get infinite sigma."""
    curves = tuple(curves)
    flat = _f64(_host_flat(th))
    r, J = _stacked_and_jac(flat, curves, _f64(model.smoothness),
                            model=_static(model))
    la = fv.linear_algebra(np.asarray(J), np.asarray(r), n_data=sum(c.n for c in curves))
    C = la.covariance * scale
    Jp = np.asarray(_physical_jac(flat, model=model))
    sig = np.sqrt(np.clip(np.diag(Jp @ C @ Jp.T), 0.0, None))
    inf = np.isinf(la.sigma)
    if inf.any():
        sig = np.where(np.any(np.abs(Jp[:, inf]) > 0, axis=1), np.inf, sig)
    phys = fm.physical(model, th)
    return C, phys, _host_unflat(phys, sig)
