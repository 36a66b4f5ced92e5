"""``jaxlattice fit``: fit a model to a measured-curve CSV, write fit.json and a figure.

Called by ``jaxlattice/cli.py`` as ``run_fit(args)``. Outputs in ``args.out``:

* ``fit.json``: ``params`` (``k_ratio`` = K2/K1 for the anisotropy model, ``layer_factors``
  (bottom group first) for the layers model, ``nu`` for the isotropic model,
  ``c33_ratio``, ``c13_ratio``, ``c55_ratio`` (C33/C11, C13/C11, C55/C11) and
  ``c13_coupling`` (C13/sqrt(C11 C33)) for the transverse model, and the nuisance
  parameters ``amplitude``,
  ``thickness_offset`` (d), ``shift`` (d)), ``uncertainty`` (one standard deviation, same
  keys; 0 for parameters held fixed), ``loss``, ``chi2``, ``dof``, ``chi2_dof``,
  ``status`` (converged | stalled | max_steps | at_bound | not_identifiable | nonfinite),
  ``message``, ``steps``, ``optimizer``, ``singular_values`` (of the data Jacobian, largest
  first), ``effective_parameters``, ``uncertainty_scaling`` (none | sqrt(chi2/dof) |
  bootstrap; ``uncertainty_scaled_by_chi2_dof`` is the same as a bool), ``regularisation``
  (rule gcv | none | user, smoothness), ``at_bound``, ``interval`` (the 68 %
  profile-likelihood interval of each entry of ``params``, same keys: ``[lo, hi]``, a list
  of them for ``layer_factors``, null where not computed; ``FitResult.interval``),
  ``interval_method`` (the shape parameters profiled: their ``uncertainty`` is the
  interval's half-width), ``interval_open`` (``[name, "lo" | "hi"]``: ends on the range's
  bound), ``quadratic_check`` (``{name: [rise at -1 sigma, rise at +1 sigma]}``: the loss's
  rise one Gauss-Newton sigma either side, 1 if quadratic), ``quality`` (the list of notes, as
  ``FitResult.quality``; empty for a good fit), ``good``, ``history``
  (``loss`` and ``grad_norm`` per step), ``covariance`` (flat unconstrained parameters,
  with ``names``), ``data`` and ``fit`` (per curve: h, x, stress, error; fitted stress and
  normalised residuals (data - fit)/error; whitened by the covariance when the data have
  one), ``model``, ``scene`` and ``timing`` (start, solve, verdict). Internal
  units: lengths in lattice spacings d, stress per unit applied force (1/d, 2D).
* ``fit.png`` and ``fit.pdf``: data (error bars) and fit in the scaled form h sigma_zz / F
  against (x - x_load)/h, and the normalised residuals.

The three are written as one set (:func:`jaxlattice._files.output_set`, as ``jaxlattice
run`` writes its files): into a temporary folder next to ``args.out``, moved in place when
all are written; an earlier fit's files there (:func:`fit_files`) are replaced together, and
an error or Ctrl-C before the move leaves the folder as it was.

Nuisance parameters fitted by default, per data kind
(:func:`jaxlattice.fitting.models.default_nuisance`): amplitude and shift for smoothed 2D
curves, the amplitude alone for point values, binned and 3D curves. An ``args.nuisance``
attribute (comma-separated names, or "none"), when present, overrides this (e.g.
``amplitude,shift,thickness_offset`` for the continuum with several thicknesses).

The exit code (:func:`jaxlattice.fitting.verdict.verdict_of`) is 0 only for a good fit:
converged and without a quality note; 2 for a fit that converged but is flagged (a quality
note: chi2/dof improbably far from 1, a model error of the continuum against the lattice, a
parameter on a bound or unresolved, no significant amplitude, a GCV weight at the end of
its grid) and for any other status (the outputs are still written, as one set; the status
stays the optimizer's); 1 on bad input. The last line before ``wrote ...`` says which
(``verdict: good | flagged | not converged``, and the notes' heads), and so do fit.json's
``verdict``, ``flagged`` and ``exit_code``.

:func:`configure_parser` adds the ``fit`` options (with their defaults in ``--help``) to an
argparse parser.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._files import atomic_open, check_output_dir, output_set
from ..fitting import models as fm
from ..fitting import verdict as fv
from ..fitting.data import dimensionless, load_curves
from ..fitting.fit import (
    INTERVALS,
    OPTIMIZERS,
    REGULARISATION_RULES,
    FitQualityWarning,
    FitResult,
    fit,
)
from ..scene import scene_to_dict

__all__ = ["run_fit", "result_to_json", "plot_fit", "configure_parser", "fit_files",
           "verdict_line"]


class _DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in ``--help``, except for a flag (an option that takes no
    value), whose ``(default: True)`` would read backwards: its help says what it turns
    off or on."""

    def _get_help_string(self, action):
        if action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


def configure_parser(f: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``jaxlattice fit`` arguments to ``f`` (a parser or subparser), with every
    default shown by ``--help``; returns ``f``."""
    f.formatter_class = _DefaultsHelpFormatter
    f.add_argument("data", help="measured curve (CSV; the format: docs/fitting.md)")
    f.add_argument("--scene", default=None,
                   help="scene file or built-in name for the lattice forward model (its "
                   "constants are the start)")
    f.add_argument("--model", choices=list(fm.KINDS), default="anisotropy",
                   help="what is fitted: K2/K1 (anisotropy), one modulus factor per layer "
                   "group (layers), the Poisson ratio of an isotropic slab (isotropic, "
                   "continuum forward; 2D or 3D), or C33/C11, C13/C11, C55/C11 of a "
                   "transversely isotropic slab (transverse, continuum forward; 2D or 3D)")
    f.add_argument("--cauchy", action="store_true",
                   help="transverse model: tie C13 = C55 (the Cauchy relation of "
                   "central-force networks without prestress) and fit two ratios, C33/C11 "
                   "and C55/C11 (by default all three are fitted)")
    f.add_argument("--forward", choices=list(fm.FORWARDS), default="continuum",
                   help="forward model of the floor profile")
    f.add_argument("--out", default="out", help="output folder")
    f.add_argument("--optimizer", choices=list(OPTIMIZERS), default=OPTIMIZERS[0],
                   help="trf: scipy trust-region reflective with bounds; lm: optimistix "
                   "Levenberg-Marquardt; lbfgs, adam: optax")
    f.add_argument("--n-layers", type=int, default=4, help="layer groups (layers model)")
    f.add_argument("--smoothness", type=float, default=0.0,
                   help="weight of the smoothness penalty on log layer factors (0: chosen by "
                   "--regularise when the data do not resolve the groups)")
    f.add_argument("--regularise", choices=list(REGULARISATION_RULES), default="gcv",
                   help="rule for the smoothness of an unresolved layers fit")
    f.add_argument("--max-steps", type=int, default=200,
                   help="engine step limit (trf: residual evaluations)")
    f.add_argument("--intervals", choices=list(INTERVALS), default=INTERVALS[0],
                   help="profile-likelihood intervals of the shape parameters: auto where "
                   "the likelihood is not quadratic (the loss's rise at +-1 Gauss-Newton "
                   "sigma), profile for all, none")
    f.add_argument("--no-scan", dest="scan", action="store_false",
                   help="skip the coarse log scan of the shape parameters (by default the "
                   "scan runs and the local solve starts from its best point) and start "
                   "from the scene's constants")
    f.add_argument("--nuisance", default=None,
                   help="nuisance parameters to fit, comma-separated (amplitude, shift, "
                   "thickness_offset) or 'none'; default per data kind: amplitude,shift for "
                   "smoothed 2D curves, amplitude for point values, binned and 3D curves")
    return f


def _parse_nuisance(value) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    value = [v for v in value if v != "none"]
    return tuple(value)


def _finite(v):
    """JSON-safe: non-finite floats become None (JSON has no NaN/inf)."""
    if isinstance(v, float):
        return v if np.isfinite(v) else None
    if isinstance(v, list):
        return [_finite(a) for a in v]
    if isinstance(v, dict):
        return {k: _finite(a) for k, a in v.items()}
    return v


def _tolist(a):
    a = np.asarray(a)
    return a.tolist() if a.ndim else float(a)


def _intervals(result: FitResult) -> dict:
    """``interval`` of fit.json: per parameter ``[lo, hi]`` (a list of them for an array
    parameter), None where not computed."""
    out = {}
    for k, v in (result.interval or {}).items():
        a = np.asarray(v, float)
        rows = [None if not np.isfinite(r).all() else [float(r[0]), float(r[1])]
                for r in a.reshape(-1, 2)]
        out[k] = rows if a.ndim > 1 else rows[0]
    return out


def result_to_json(result: FitResult, model: fm.FitModel, curves, *, data_path: str = "",
                   dense=None) -> dict:
    """The fit.json payload (plain Python types)."""
    out = {
        "params": {k: _tolist(v) for k, v in result.params.items()},
        "uncertainty": {k: _tolist(v) for k, v in result.uncertainty.items()},
        "loss": float(result.loss),
        "chi2": float(result.chi2),
        "dof": result.dof,
        "chi2_dof": result.chi2_dof,
        "status": result.status,
        "message": result.message,
        "steps": result.steps,
        "optimizer": result.optimizer,
        "uncertainty_scaled_by_chi2_dof": result.uncertainty_scaling == "sqrt(chi2/dof)",
        "uncertainty_scaling": result.uncertainty_scaling,
        "singular_values": _tolist(result.singular_values),
        "effective_parameters": result.effective_parameters,
        "regularisation": dict(result.regularisation),
        "at_bound": list(result.at_bound),
        "interval": _intervals(result),
        "interval_method": list(result.interval_method),
        "interval_open": [list(e) for e in result.interval_open],
        "quadratic_check": {n: [a, b] for n, a, b in result.quadratic_check},
        "convergence_test": {"scaled_gradient": result.scaled_gradient,
                             "gauss_newton_step_sigma": result.gn_step_sigma},
        "starts": result.starts,
        "restarts": result.restarts,
        "quality": list(result.quality),
        "good": result.good,
        "verdict": fv.verdict_of(result.status, result.quality)[0],
        "flagged": bool(result.quality),
        "exit_code": fv.verdict_of(result.status, result.quality)[1],
        "warnings": list(result.quality),
        "fixed": [n for n in result.params if n in ("amplitude", "thickness_offset", "shift")
                  and n not in model.nuisance],
        "history": {"loss": _tolist(result.history), "grad_norm": _tolist(result.grad_history)},
        "covariance": {"names": list(result.names), "matrix": _tolist(result.covariance)},
        "model": {"kind": model.kind, "forward": model.forward, "n_groups": model.n_groups,
                  "smoothness": model.smoothness, "nuisance": list(model.nuisance),
                  "fixed": dict(model.fixed), "floor": model.floor,
                  "lattice_w": model.lattice_w, "lattice_bins": model.lattice_bins,
                  "cauchy": model.cauchy},
        "scene": scene_to_dict(model.scene) if model.scene is not None else None,
        "units": {"x": "d (lattice spacings)", "stress": "compressive floor stress per unit "
                  "applied force (1/d in 2D, 1/d^2 in 3D)"},
        "data_file": data_path,
        "metadata": dict(curves[0].meta) if curves else {},
        "data": [], "fit": [],
        "timing": dict(result.timing),
    }
    if model.forward == "lattice":
        out["lattice"] = []
    for i, c in enumerate(curves):
        out["data"].append({"h": c.h, "w": c.w, "bin": c.bin, "kind": c.kind, "dim": c.dim,
                            "x": _tolist(c.x), "stress": _tolist(c.stress),
                            "error": _tolist(c.error) if c.has_error else None,
                            "covariance": c.covariance is not None,
                            "realisations": None if c.realisations is None
                            else int(np.shape(c.realisations)[0])})
        entry = {"h": c.h, "x": _tolist(c.x), "stress": _tolist(result.predictions[i]),
                 "residual": _tolist(result.residuals[i])}
        if dense is not None:
            entry["x_dense"] = _tolist(dense[i][0])
            entry["stress_dense"] = _tolist(dense[i][1])
        out["fit"].append(entry)
        if model.forward == "lattice":
            sc, h_l = fm.lattice_scene(model, c)
            out["lattice"].append({"h": c.h, "width": sc.lattice.width,
                                   "layers": sc.lattice.layers, "h_lattice": h_l})
    return out


def _label(result: FitResult, model: fm.FitModel) -> str:
    p, u = result.params, result.uncertainty
    if model.kind == "anisotropy":
        s = rf"$K_2/K_1 = {float(p['k_ratio']):.4g} \pm {float(u['k_ratio']):.2g}$"
    elif model.kind == "isotropic":
        s = rf"$\nu = {float(p['nu']):.3g} \pm {float(u['nu']):.2g}$"
    elif model.kind == "transverse":
        s = ", ".join(rf"$C_{{{k[1:3]}}}/C_{{11}} = {float(p[k]):.3g} \pm {float(u[k]):.2g}$"
                      for k in ("c33_ratio", "c13_ratio", "c55_ratio"))
    else:
        f = np.atleast_1d(np.asarray(p["layer_factors"]))
        e = np.atleast_1d(np.asarray(u["layer_factors"]))
        s = "factors (bottom first): " + ", ".join(f"{a:.3g}±{b:.2g}"
                                                   for a, b in zip(f, e, strict=True))
    if "thickness_offset" in model.nuisance:
        s += rf", $\delta h = {float(p['thickness_offset']):.3g} \pm " \
             rf"{float(u['thickness_offset']):.2g}\,d$"
    return s + rf", $\chi^2/\mathrm{{dof}} = {result.chi2_dof:.3g}$"


def dense_predictions(result: FitResult, model: fm.FitModel, curves, n: int = 400):
    """(x, fitted stress) on a fine grid over each curve's range, for plotting."""
    xs = [np.linspace(float(np.min(c.x)), float(np.max(c.x)), n) for c in curves]
    ys = _dense(result.theta, tuple(curves), tuple(map(jnp.asarray, xs)), model=model)
    return [(x, np.asarray(y)) for x, y in zip(xs, ys, strict=True)]


@functools.partial(jax.jit, static_argnames=("model",))
def _dense(th, curves, xs, *, model):
    return tuple(fm.predict_many(model, th, curves, xs))


def plot_fit(result: FitResult, model: fm.FitModel, curves, path_base: str, *, dense=None,
             title: str = "") -> list[str]:
    """Figure of data (error bars), fit and normalised residuals; writes PNG and PDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dense = dense_predictions(result, model, curves) if dense is None else dense
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, c in enumerate(curves):
        col = colors[i % len(colors)]
        d = dimensionless(c)
        p = c.dim - 1
        ax.errorbar(d.xi, d.P, yerr=d.dP if c.has_error else None, fmt="o", ms=3, lw=0.8,
                    color=col, alpha=0.75, label=f"data, $h = {c.h:.3g}\\,d$")
        xd, yd = dense[i]
        ax.plot(xd / c.h, yd * c.h**p, "-", color=col, lw=1.6,
                label=f"fit, $h = {c.h:.3g}\\,d$")
        axr.plot(d.xi, result.residuals[i], "o", ms=3, color=col)
    axr.axhline(0.0, color="k", lw=0.8)
    if any(c.has_error for c in curves):
        for y in (-2, 2):
            axr.axhline(y, color="0.6", lw=0.6, ls="--")
        axr.set_ylabel(r"(data $-$ fit)/error")
    else:
        axr.set_ylabel(r"data $-$ fit")
    dim = curves[0].dim
    ax.set_ylabel(r"$h\,\sigma_{zz}/F$" if dim == 2 else r"$h^2\,\sigma_{zz}/F$")
    axr.set_xlabel(r"$(x - x_\mathrm{load})/h$" if dim == 2 else r"$r/h$")
    ax.set_title(title or f"{model.kind} model, {model.forward} forward\n"
                 + _label(result, model), fontsize=9)
    ax.legend(fontsize=7, ncol=2, frameon=False)
    ax.grid(alpha=0.25)
    axr.grid(alpha=0.25)
    fig.tight_layout()
    paths = [path_base + ".png", path_base + ".pdf"]
    fig.savefig(paths[0], dpi=200)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def run_fit(args) -> int:
    """Run ``jaxlattice fit`` from parsed arguments (see module docstring).

    ``args`` attributes: ``data`` (CSV path or shipped name), ``scene`` (path / built-in
    name / None), ``model`` ("anisotropy" | "layers" | "isotropic" | "transverse"),
    ``forward`` ("lattice" | "continuum"), ``out`` (folder), ``optimizer`` (trf | lm |
    lbfgs | adam), ``n_layers`` (layer groups), ``smoothness`` (>= 0), ``max_steps`` (>=
    1); optional ``nuisance``, ``scan`` (default True), ``regularise`` (default "gcv"),
    ``intervals`` (default "auto"), ``cauchy`` (default False; transverse model only).
    The outputs are written as one set (module docstring): a Ctrl-C or an error before the
    end leaves ``args.out`` as it was.
    Returns 0 (converged, no quality note) or 2 (converged but flagged by a quality note,
    or any other status; outputs written: :func:`~jaxlattice.fitting.verdict.verdict_of`).
    Bad input raises ``ValueError`` (the CLI prints it and exits with 1). The quality notes
    are printed once, in the summary (not also as Python warnings), and one ``verdict:``
    line says what the exit status says.
    """
    curves = load_curves(args.data)
    check_output_dir(args.out)  # before the fit: a bad --out fails fast
    nuisance = _parse_nuisance(getattr(args, "nuisance", None))
    if nuisance is None:
        nuisance = fm.default_nuisance(curves)
    model = fm.make_model(args.model, args.forward, scene=args.scene,
                          n_groups=args.n_layers if args.model == "layers" else None,
                          smoothness=float(args.smoothness or 0.0), nuisance=nuisance,
                          cauchy=bool(getattr(args, "cauchy", False)))
    progress = bool(getattr(args, "progress", True)) and sys.stderr.isatty()
    with warnings.catch_warnings():  # the summary prints them: once
        warnings.simplefilter("ignore", FitQualityWarning)
        result = fit(curves, model, optimizer=args.optimizer, max_steps=int(args.max_steps),
                     progress=progress, scan=bool(getattr(args, "scan", True)),
                     regularise=getattr(args, "regularise", "gcv"),
                     intervals=getattr(args, "intervals", INTERVALS[0]))
    dense = dense_predictions(result, model, curves)
    payload = result_to_json(result, model, curves, data_path=str(args.data), dense=dense)
    with output_set(args.out, fit_files()) as tmp:  # fit.json and the figures: one set
        with atomic_open(os.path.join(tmp, "fit.json")) as fh:
            json.dump(_finite(payload), fh, indent=1)
        figs = plot_fit(result, model, curves, os.path.join(tmp, "fit"), dense=dense)
        print(result.summary())
    print(verdict_line(result))
    names = ["fit.json", *(os.path.basename(f) for f in figs)]
    print(f"wrote {', '.join(os.path.join(args.out, n) for n in names)}")
    return fv.verdict_of(result.status, result.quality)[1]


def verdict_line(result: FitResult) -> str:
    """The terminal's one line of what the exit status says: ``verdict: good``, or
    ``verdict: flagged`` / ``not converged`` with the status and the heads of the notes
    (:func:`~jaxlattice.fitting.verdict.note_heads`; each note in full is a WARNING line
    above)."""
    verdict, code = fv.verdict_of(result.status, result.quality)
    if verdict == "good":
        return f"verdict: good (converged, no quality note; exit status {code})"
    heads = fv.note_heads(result.quality)
    why = (f"{len(heads)} quality note(s) above: {'; '.join(heads)}" if heads else
           "no quality note")
    if verdict == "flagged":
        return f"verdict: flagged (exit status {code}): converged, but {why}"
    return f"verdict: not converged (exit status {code}): status {result.status}; {why}"


def fit_files() -> tuple[str, ...]:
    """The names of the files ``jaxlattice fit`` writes: an earlier fit's files of these
    names in ``--out`` are replaced as a set by a new fit's (other files are left alone)."""
    return ("fit.json", "fit.png", "fit.pdf")
