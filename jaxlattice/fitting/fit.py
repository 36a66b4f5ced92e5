r"""Weighted least-squares fits of floor-stress curves, with Gauss-Newton uncertainties.

The loss of parameters theta (unconstrained, see :mod:`~jaxlattice.fitting.models`) over one
or several curves c (different thicknesses h fitted jointly) with points i is

.. math::  L(\theta) = \sum_c \sum_i r_{ci}^2 + \sum_g \rho_g^2, \qquad
           r_{ci} = \frac{\hat\sigma_c(x_{ci};\theta) - \sigma_{ci}}{e_{ci}},

the chi-square of the weighted residuals plus the smoothness penalty residuals rho
(``models.penalty_residuals``). It is minimised with optax's L-BFGS (zoom line search;
the default) or Adam, one jitted step at a time under a tqdm progress bar, with early
stopping. Gradients of the lattice forward come by implicit differentiation
(:func:`jaxlattice.floor_reaction_z`), of the continuum by plain autodiff.

Uncertainties: with J the Jacobian of the stacked residuals (r, rho) with respect to the
flat theta at the optimum (forward mode, one JVP per parameter), the Gauss-Newton
covariance is ``C = (J^T J)^+``, multiplied by chi2/dof when the data have no error column
(the scatter then estimates the noise). Physical parameters get ``J_p C J_p^T`` (delta
method), J_p = d phys / d theta; e.g. sigma(K2/K1) = (K2/K1) sigma(log K2/K1). dof = number
of points minus number of fitted parameters.

Stopping: ``converged`` when the gradient norm falls below ``gtol (1 + L)`` or the loss
improves by less than ``ftol (1 + L)`` for ``patience`` steps in a row; ``max_steps``
otherwise; ``nonfinite`` when the loss becomes NaN/inf (for the lattice: an unconverged
equilibrium, which :func:`jaxlattice.floor_reaction_z` flags as NaN). The result keeps the
best parameters seen.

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

from ..solvers import Status, UnconvergedError
from . import models as fm

__all__ = ["FitResult", "FitQualityWarning", "fit", "residuals", "loss", "gauss_newton",
           "OPTIMIZERS", "PARAMETER_RANGE"]

OPTIMIZERS = ("lbfgs", "adam")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit` (an immutable pytree; strings and counts are static).

    Attributes:
      params: physical fitted values (``k_ratio`` or ``layer_factors``, ``amplitude``,
        ``thickness_offset``, ``shift``; unfitted nuisance parameters at their fixed value).
      uncertainty: one standard deviation of each entry of ``params`` (0 for fixed ones).
      theta: unconstrained optimum (the optimiser's variables).
      covariance: ``(P, P)`` Gauss-Newton covariance of the flat ``theta`` (``names``).
      predictions: per curve ``(n_c,)`` fitted stress per unit force at the data x.
      residuals: per curve ``(n_c,)`` normalised residuals (data - fit) / error.
      chi2: sum of squared normalised residuals (no penalty); loss: chi2 + penalty.
      history: ``(steps,)`` loss at each step; grad_history: ``(steps,)`` gradient norms.
      dof: points minus fitted parameters. status: a :class:`~jaxlattice.solvers.Status`
        name (converged | max_steps | nonfinite).
      steps: optimiser steps taken. names: flat parameter names. optimizer: lbfgs | adam.
      message: how the fit ended. timing: ``(("compile", s), ("fit", s), ("covariance", s))``.
      scaled: whether the covariance was scaled by chi2/dof (no error column).
      quality: warnings that the model does not describe the data (chi2/dof far above 1,
        a parameter at the edge of its range); empty for a good fit. Each is also issued as
        a :class:`FitQualityWarning`.
      uncertainty_scaling: ``"none"``, ``"chi2/dof (no error column)"`` or
        ``"sqrt(chi2/dof)"`` (errors inflated by the Birge ratio of a poor fit).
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
    dof: int = dataclasses.field(metadata=dict(static=True), default=0)
    status: str = dataclasses.field(metadata=dict(static=True), default="")
    steps: int = dataclasses.field(metadata=dict(static=True), default=0)
    names: tuple = dataclasses.field(metadata=dict(static=True), default=())
    optimizer: str = dataclasses.field(metadata=dict(static=True), default="lbfgs")
    message: str = dataclasses.field(metadata=dict(static=True), default="")
    timing: tuple = dataclasses.field(metadata=dict(static=True), default=())
    scaled: bool = dataclasses.field(metadata=dict(static=True), default=False)
    quality: tuple = dataclasses.field(metadata=dict(static=True), default=())
    uncertainty_scaling: str = dataclasses.field(metadata=dict(static=True), default="none")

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
        return self.status == Status.CONVERGED.label

    def summary(self) -> str:
        """Fitted values +- one sigma, chi2/dof and the status, one per line."""
        lines = []
        fitted = fm.fitted_params(self.theta)
        for k, v in self.params.items():
            u = self.uncertainty[k]
            v, u = np.atleast_1d(np.asarray(v)), np.atleast_1d(np.asarray(u))
            if k not in fitted:
                lines.append(f"{k} = {', '.join(f'{a:.5g}' for a in v)} (fixed)")
                continue
            vals = ", ".join(f"{a:.5g} +- {b:.2g}" for a, b in zip(v, u, strict=True))
            lines.append(f"{k} = {vals}")
        lines.append(f"chi2/dof = {self.chi2_dof:.4g} (chi2 {float(self.chi2):.5g}, dof "
                     f"{self.dof}); loss {float(self.loss):.6g}")
        lines.append(f"status: {self.status} ({self.message})")
        if self.uncertainty_scaling != "none":
            lines.append(f"uncertainties scaled by {self.uncertainty_scaling}")
        lines += [f"WARNING: {q}" for q in self.quality]
        return "\n".join(lines)


def residuals(th: dict, model: fm.FitModel, curves) -> jax.Array:
    """Stacked normalised residuals ``(sum n_c,)``: (prediction - data) / error."""
    preds = fm.predict_many(model, th, curves)
    out = [(p - jnp.asarray(c.stress)) / jnp.asarray(c.error)
           for p, c in zip(preds, curves, strict=True)]
    return jnp.concatenate(out)


def loss(th: dict, model: fm.FitModel, curves, weight=None) -> jax.Array:
    """chi2 + smoothness penalty (see module docstring); ``weight`` overrides
    ``model.smoothness`` (may be traced)."""
    r = residuals(th, model, curves)
    p = fm.penalty_residuals(model, th, weight)
    return jnp.sum(r**2) + jnp.sum(p**2)


class FitQualityWarning(UserWarning):
    """The fitted model does not describe the data (see :attr:`FitResult.quality`)."""


#: the physical range of the elastic parameters: a fit that leaves it has not found the
#: moduli (pure noise, a model that cannot describe the data)
PARAMETER_RANGE = (1e-3, 1e3)
#: a chi-square with a smaller probability (given dof) flags a poor fit
POOR_FIT_P = 1e-3


def _quality(chi2, dof, scaled, phys, sig, C, th, model, curves):
    """The honesty rules of a finished fit: (notes, sigma, scaling). A chi-square far above
    its dof (probability below :data:`POOR_FIT_P`) inflates the uncertainties by
    sqrt(chi2/dof); an elastic parameter outside :data:`PARAMETER_RANGE` is flagged and its
    uncertainty set to NaN (not determined)."""
    from scipy.stats import chi2 as chi2_dist

    notes, sig = [], dict(sig)
    scaling = "chi2/dof (no error column)" if scaled else "none"
    if not scaled and dof > 0 and math.isfinite(chi2):
        p = float(chi2_dist.sf(chi2, dof))
        if p < POOR_FIT_P:
            ratio = chi2 / dof
            notes.append(f"chi2/dof = {ratio:.3g} is far above 1 (probability {p:.1e} for "
                         f"dof {dof}): the model does not describe the data within their "
                         f"errors; uncertainties scaled by sqrt(chi2/dof) = "
                         f"{math.sqrt(ratio):.3g}")
            scaling = "sqrt(chi2/dof)"
            sig = {k: v * math.sqrt(ratio) for k, v in sig.items()}
    if "amplitude" in model.nuisance:
        a, s = float(phys["amplitude"]), float(sig["amplitude"])
        if not abs(a) > 2.0 * s:
            notes.append(f"amplitude = {a:.3g} +- {s:.2g} is consistent with 0: the data show "
                         f"no significant response, so the elastic parameters are not "
                         f"determined by them")
    note = _discreteness(model, th, curves)
    if note:
        notes.append(note)
    lo, hi = PARAMETER_RANGE
    for key in ("k_ratio", "layer_factors"):
        if key not in phys:
            continue
        v = np.atleast_1d(np.asarray(phys[key], float))
        out = (v < lo) | (v > hi) | ~np.isfinite(v)
        if out.any():
            notes.append(f"{key} = {np.array2string(v[out], precision=3)} is at the edge of "
                         f"its range [{lo:g}, {hi:g}]: the data do not determine it (noise, "
                         f"or a model that cannot describe them); its uncertainty is not "
                         f"meaningful (NaN)")
            s = np.array(np.broadcast_to(np.asarray(sig[key], float), v.shape))
            s[out] = np.nan
            sig[key] = jnp.asarray(s.reshape(np.shape(phys[key])))
    return notes, sig, scaling


#: thickest slab (d) whose continuum fit is checked against the lattice (discreteness is a
#: surface and near-field effect: it fades with depth, and thick lattices cost seconds)
_DISCRETE_H = 30.0


def _discreteness(model, th, curves) -> str:
    """The continuum forward's model error: at the fitted parameters, the triangular lattice
    of the same K2/K1 and thickness against the continuum, in units of the data's errors.
    When the two differ by more than the noise (chi2 between them above the points' number)
    the continuum's K2/K1 is an effective value, not a lattice's spring ratio: say so."""
    if model.forward != "continuum" or model.kind != "anisotropy" or any(
            c.dim != 2 or c.h > _DISCRETE_H for c in curves):
        return ""
    k = float(fm.physical(model, th)["k_ratio"])
    if not PARAMETER_RANGE[0] <= k <= PARAMETER_RANGE[1]:
        return ""  # flagged as out of range already
    lattice = dataclasses.replace(model, forward="lattice", nuisance=tuple(
        n for n in model.nuisance if n != "thickness_offset"))
    th_l = {k: v for k, v in th.items() if k != "thickness_offset"}
    try:
        diff = [np.asarray(fm.predict(model, th, c)) - np.asarray(fm.predict(lattice, th_l, c))
                for c in curves]
    except (ValueError, UnconvergedError):  # no lattice for these curves: nothing to compare
        return ""
    d2 = float(sum(np.sum((d / np.asarray(c.error)) ** 2) for d, c in zip(diff, curves,
                                                                           strict=True)))
    n = sum(c.n for c in curves)
    if not d2 > n:
        return ""
    hs = ", ".join(f"{c.h:.3g}" for c in curves)
    return (f"model error: at these thicknesses (h = {hs} d) a triangular lattice with the "
            f"fitted K2/K1 differs from the continuum by chi2 = {d2:.3g} over {n} points (more "
            f"than the noise): the continuum's K2/K1 is an effective value, biased against a "
            f"lattice's spring ratio; fit with forward = 'lattice' for the lattice's constants")


def gauss_newton(th: dict, model: fm.FitModel, curves, *, scale: float = 1.0, jac=None):
    """Gauss-Newton covariance of the flat unconstrained parameters and of the physical ones.

    Returns ``(C_theta (P, P), phys dict, sigma dict)``; ``scale`` multiplies C (chi2/dof for
    unweighted data); ``jac`` is the Jacobian of the stacked residuals if already known.
    Degenerate directions (a singular J^T J) get infinite sigma and a warning.
    """
    flat, unravel = ravel_pytree(th)
    if jac is None:
        jac = _finish(th, tuple(curves), jnp.asarray(model.smoothness),
                      model=_static(model))[2]
    J = np.asarray(jac)
    A = J.T @ J
    evals, evecs = np.linalg.eigh(A)
    top = max(float(evals.max(initial=0.0)), 1e-300)
    ok = evals > 1e-12 * top
    inv = np.where(ok, 1.0 / np.where(ok, evals, 1.0), 0.0)
    C = (evecs * inv) @ evecs.T * scale
    degenerate = ~ok
    if np.any(degenerate):
        warnings.warn("the fit does not determine every parameter (singular J^T J); their "
                      "uncertainties are set to inf: fix a nuisance parameter or add data",
                      stacklevel=2)
    pflat, punravel = ravel_pytree(fm.physical(model, th))
    Jp = np.asarray(jax.jacfwd(lambda f: ravel_pytree(fm.physical(model, unravel(f)))[0])(flat))
    Cp = Jp @ C @ Jp.T
    sig = np.sqrt(np.clip(np.diag(Cp), 0.0, None))
    if np.any(degenerate):
        null = evecs[:, degenerate]
        bad = np.any(np.abs(Jp @ null) > 1e-9, axis=1)
        sig = np.where(bad, np.inf, sig)
    return C, punravel(jnp.asarray(pflat)), punravel(jnp.asarray(sig))


# -- jitted pieces: curves are arguments (pytrees whose static fields -- h, w, dim -- key the
# compilation), so fits of new data at the same thicknesses and shapes reuse the compiled code.

def _optimizer(cfg):
    name, lr = cfg
    if name == "lbfgs":
        return optax.lbfgs()
    # Adam with a learning rate halving every 200 steps: a constant rate leaves Adam
    # oscillating about the minimum at an amplitude ~ the rate
    return optax.adam(optax.exponential_decay(lr, transition_steps=200, decay_rate=0.5))


def _static(model: fm.FitModel) -> fm.FitModel:
    """The model as a compile-time key: the smoothness weight travels as a traced argument,
    so a scan over weights compiles once."""
    return dataclasses.replace(model, smoothness=0.0)


@functools.partial(jax.jit, static_argnames=("model", "cfg"))
def _step(th, state, curves, weight, *, model, cfg):
    opt = _optimizer(cfg)
    fun = lambda t: loss(t, model, curves, weight)
    if cfg[0] == "lbfgs":
        value, grad = optax.value_and_grad_from_state(fun)(th, state=state)
        upd, state = opt.update(grad, state, th, value=value, grad=grad, value_fn=fun)
    else:
        value, grad = jax.value_and_grad(fun)(th)
        upd, state = opt.update(grad, state, th)
    return optax.apply_updates(th, upd), state, value, grad


@functools.partial(jax.jit, static_argnames=("model",))
def _finish(th, curves, weight, *, model):
    """Predictions per curve, the stacked residuals (r, rho) and their Jacobian (flat th)."""
    flat, unravel = ravel_pytree(th)

    def stacked(f):
        t = unravel(f)
        return jnp.concatenate([residuals(t, model, curves),
                                fm.penalty_residuals(model, t, weight)])

    preds = tuple(fm.predict_many(model, th, curves))
    return preds, stacked(flat), jax.jacfwd(stacked)(flat)


def fit(curves, model: fm.FitModel, params0: dict | None = None, *, optimizer: str = "lbfgs",
        max_steps: int = 200, learning_rate: float = 0.05, gtol: float = 1e-6,
        ftol: float = 1e-12, patience: int | None = None, progress: bool = True) -> FitResult:
    """Fit ``model`` to ``curves`` (one or several :class:`MeasuredCurve`, fitted jointly).

    Args:
      curves: sequence of curves (e.g. ``data.load_curves(path)``); every curve contributes
        its chi-square with its own thickness h.
      model: a :class:`~jaxlattice.fitting.models.FitModel` (``models.make_model``).
      params0: unconstrained start (``models.init_params``); default all physical values at
        1 (K2/K1 = 1, factors 1, amplitude 1, offset 0, shift 0).
      optimizer: ``"lbfgs"`` (optax.lbfgs with zoom line search) or ``"adam"``.
      max_steps: step limit (>= 1). learning_rate: Adam's initial rate (in units of the log
        params), halved every 200 steps.
      gtol, ftol, patience: stopping rule (module docstring); patience defaults to 5 for
        L-BFGS, 50 for Adam.
      progress: show a tqdm progress bar.

    Returns a :class:`FitResult`.
    """
    curves = fm.check_curves(model, curves)
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}; got {optimizer!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) \
            or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1; got {max_steps!r}")
    if not (learning_rate > 0 and math.isfinite(learning_rate)):
        raise ValueError(f"learning_rate must be > 0; got {learning_rate}")
    patience = (5 if optimizer == "lbfgs" else 50) if patience is None else int(patience)
    th = fm.init_params(model) if params0 is None else jax.tree.map(
        lambda a: jnp.asarray(a, jnp.float64), dict(params0))
    ref = fm.init_params(model)
    if jax.tree_util.tree_structure(th) != jax.tree_util.tree_structure(ref) or any(
            np.shape(a) != np.shape(b) for a, b in zip(jax.tree.leaves(th),
                                                        jax.tree.leaves(ref), strict=True)):
        raise ValueError(f"params0 must have the keys and shapes of models.init_params(model): "
                         f"{ {k: np.shape(v) for k, v in ref.items()} }")
    n_points = sum(c.n for c in curves)
    n_par = ravel_pytree(th)[0].size
    dof = n_points - n_par
    if dof <= 0:
        raise ValueError(f"{n_points} data point(s) for {n_par} fitted parameter(s) "
                         f"({', '.join(fm.param_names(th))}): a fit needs more points than "
                         f"parameters; add data or fit fewer nuisance parameters "
                         f"(nuisance=() / --nuisance none)")

    cfg = (optimizer, float(learning_rate))
    opt = _optimizer(cfg)
    key, weight = _static(model), jnp.asarray(model.smoothness, jnp.float64)
    from tqdm.auto import tqdm

    # strong dtypes everywhere, so that the second step does not compile again
    state = jax.tree.map(lambda a: jnp.asarray(a, dtype=jnp.asarray(a).dtype), opt.init(th))
    hist, ghist = [], []
    best = (math.inf, th)
    status = Status.MAX_STEPS.label
    message = f"stopped after max_steps = {max_steps}; raise --max-steps"
    flat_count = 0
    t0 = time.perf_counter()
    t_compile = 0.0
    bar = tqdm(total=max_steps, disable=not progress, desc=f"fit {model.kind}/{model.forward}",
               leave=False)
    try:
        for k in range(max_steps):
            new, state, value, grad = _step(th, state, curves, weight, model=key, cfg=cfg)
            value = float(value)
            gnorm = float(optax.tree.norm(grad)) if hasattr(optax, "tree") else float(
                optax.global_norm(grad))
            if k == 0:
                t_compile = time.perf_counter() - t0
            elif k == 1:
                per_step = time.perf_counter() - t0 - t_compile
                if per_step * max_steps > 30.0:
                    bar.write(f"fit: {n_points} points, {per_step:.2g} s per step: up to "
                              f"~{per_step * max_steps:.0f} s for max_steps = {max_steps} "
                              f"(bin the data, or lower max_steps, to go faster)")
            if not (math.isfinite(value) and math.isfinite(gnorm)):
                status = Status.NONFINITE.label
                message = (f"the loss or its gradient became non-finite at step {k} (for the "
                           "lattice: an unconverged equilibrium); the best parameters so far "
                           "are returned")
                break
            hist.append(value)
            ghist.append(gnorm)
            if value < best[0]:
                improved = best[0] - value > ftol * (1.0 + abs(value))
                best = (value, th)
            else:
                improved = False
            flat_count = 0 if improved else flat_count + 1
            bar.update(1)
            bar.set_postfix(loss=f"{value:.6g}", grad=f"{gnorm:.2e}")
            if gnorm <= gtol * (1.0 + abs(value)):
                status = Status.CONVERGED.label
                message = f"gradient norm {gnorm:.2e} <= gtol (1 + loss) after {k} steps"
                break
            if k > 0 and flat_count >= patience:
                status = Status.CONVERGED.label
                message = (f"loss improved by < ftol (1 + loss) for {patience} steps "
                           f"(step {k})")
                break
            th = new
    finally:
        bar.close()
    t_fit = time.perf_counter() - t0
    th = best[1]
    steps = len(hist)

    t1 = time.perf_counter()
    preds_all, r_all, J = _finish(th, curves, weight, model=key)
    r_all = np.asarray(r_all)
    chi2 = float(np.sum(r_all[:n_points] ** 2))
    total = float(np.sum(r_all**2))
    scaled = not all(c.has_error for c in curves)
    scale = chi2 / dof if (scaled and dof > 0) else 1.0
    if math.isfinite(total):
        C, phys, sig = gauss_newton(th, model, curves, scale=scale, jac=J)
    else:
        P = ravel_pytree(th)[0].size
        C = np.full((P, P), np.nan)
        phys = fm.physical(model, th)
        sig = jax.tree.map(lambda a: jnp.full_like(a, jnp.nan), phys)
    t_cov = time.perf_counter() - t1
    preds, res = [], []
    for c, p in zip(curves, preds_all, strict=True):
        p = np.asarray(p)
        preds.append(p)
        res.append((np.asarray(c.stress) - p) / np.asarray(c.error))
    fixed = [n for n in fm.NUISANCE if n not in model.nuisance]
    sig = dict(sig)
    for n in fixed:
        sig[n] = jnp.zeros_like(phys[n])
    notes, sig, scaling = _quality(chi2, dof, scaled, phys, sig, C, th, model, curves)
    if scaling == "sqrt(chi2/dof)":
        C = np.asarray(C) * (chi2 / dof)
    for note in notes:
        warnings.warn(note, FitQualityWarning, stacklevel=2)
    return FitResult(params=dict(phys), uncertainty=sig, theta=th, covariance=jnp.asarray(C),
                     predictions=tuple(preds), residuals=tuple(res), chi2=jnp.asarray(chi2),
                     loss=jnp.asarray(total), history=jnp.asarray(hist),
                     grad_history=jnp.asarray(ghist), dof=int(dof), status=status,
                     steps=steps, names=fm.param_names(th), optimizer=optimizer,
                     message=message,
                     timing=(("compile", t_compile), ("fit", t_fit), ("covariance", t_cov)),
                     scaled=scaled, quality=tuple(notes), uncertainty_scaling=scaling)
