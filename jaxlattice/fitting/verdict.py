r"""What a finished fit is: the status test, the same for every engine, and the linear
algebra of the Jacobian at the solution.

With r ``(M,)`` the stacked residuals (normalised data residuals, then the smoothness
penalty's), J = dr/dx ``(M, P)`` at the returned flat parameters x, J_d its data rows, L its
penalty rows, and g = J^T r:

* **scaled gradient** ``max_i |g_i| / (||J_i|| max(||r||, 1))``: the cosine between r and
  each column of J (invariant to the units of each parameter; MINPACK's gtol), with ||r||
  floored at 1 -- the residuals are in units of the data's errors, so an exact fit (r ~
  round-off) is measured against one standard deviation, not against its round-off.
* **Gauss-Newton step** ``delta = -(J^T J)^+ g`` and its size in standard deviations,
  ``max_i |delta_i| / sigma_i``: the step one more iteration would take.
* **converged** = scaled gradient <= ``gtol`` and Gauss-Newton step <= ``xtol`` sigma.
* **covariance** ``C = (J^T J)^+`` (with a penalty: its posterior covariance, the penalty
  as a Gaussian prior), eigen-directions below ``RCOND`` of the largest dropped.
* **singular values** of J_d (the data are whitened by their errors: 1/s_k is the standard
  deviation of the parameter combination along the k-th right singular vector).
* **effective number of parameters** ``tr(J_d (J^T J)^+ J_d^T)``: the rank without penalty,
  fewer with one.
* **resolved**: a shape coordinate (log K2/K1, log layer factors, log C33/C11, log
  C55/C11) is resolved when its sigma is below :data:`RESOLVED_SIGMA` (a factor e at one
  sigma); the coordinates that are not ratios, :data:`LINEAR_SHAPES`, when their sigma is
  below ``RESOLVED_SIGMA`` times their scale: the Poisson ratio nu below
  ``NU_SIGMA_SCALE`` = 0.25 (a sixth of its range), the transverse model's coupling
  C13/sqrt(C11 C33) below ``COUPLING_SIGMA_SCALE`` = 0.25 (an eighth of its range, a
  quarter of the way from uncoupled axes to the positive-definite limit); a fit with an
  unresolved one, or a numerically rank-deficient J (column-scaled condition above
  1/RCOND), is ``not_identifiable``.

* **at a bound**: a coordinate within ``bounds.AT_BOUND_RTOL`` of the box width of a face
  (trf and the projected optax engines stop on the face itself), or -- lm, whose smooth map
  of the box only approaches a face -- a coordinate on a saturated end of the map
  (``engines.saturated``: slope below ``engines.LM_SATURATION`` of its largest) that the
  data push outwards (:func:`pushing_out`: the Gauss-Newton step delta takes it beyond
  that face).

Status, first that applies: ``nonfinite`` (r or J not finite), ``at_bound`` (a coordinate
at a bound, above), ``not_identifiable``, ``converged``, ``max_steps`` (the engine hit
its limit), ``stalled`` (the engine stopped elsewhere).

Example
-------
>>> import numpy as np
>>> J = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]]); r = np.array([0.1, -0.1, 0.0])
>>> la = linear_algebra(J, J @ np.linalg.lstsq(J, -r, rcond=None)[0] + r, n_data=3)
>>> bool(la.scaled_gradient < 1e-12), round(la.effective_parameters, 6)
(True, 2.0)
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["STATUSES", "LinearAlgebra", "linear_algebra", "status_of", "RCOND",
           "RESOLVED_SIGMA", "NU_SIGMA_SCALE", "COUPLING_SIGMA_SCALE", "LINEAR_SHAPES", "GTOL",
           "XTOL", "pushing_out",
           "model_error_note", "verdict_of", "note_heads", "EXIT_GOOD", "EXIT_NOT_GOOD"]

STATUSES = ("converged", "stalled", "max_steps", "at_bound", "not_identifiable", "nonfinite")
#: eigenvalues of J^T J below RCOND^2 x the largest are not determined (pseudo-inverse)
RCOND = 1e-10
#: a shape coordinate (log scale) with sigma above this is not resolved by the data
RESOLVED_SIGMA = 1.0
#: the Poisson ratio's resolution is measured in units of this (nu is not a ratio: its
#: sigma over 0.25 is the "log scale" sigma the rule above compares)
NU_SIGMA_SCALE = 0.25
#: the same for the coupling C13 / sqrt(C11 C33) of the transverse model (in (-1, 1): the
#: bound of positive definiteness; 0 for uncoupled axes)
COUPLING_SIGMA_SCALE = 0.25
#: the shape parameters fitted on their value, not their log: name -> the scale their sigma
#: is measured in (the resolution rule and the shape coordinate phi = value / scale)
LINEAR_SHAPES = {"nu": NU_SIGMA_SCALE, "c13_coupling": COUPLING_SIGMA_SCALE}
#: default tolerances of the convergence test
GTOL, XTOL = 1e-6, 1e-3
#: exit statuses of ``jaxlattice fit`` (1 is bad input, 130 Ctrl-C: the CLI's own)
EXIT_GOOD, EXIT_NOT_GOOD = 0, 2


@dataclasses.dataclass(frozen=True)
class LinearAlgebra:
    """Quantities of the Jacobian at a point (module docstring); arrays are numpy."""

    covariance: np.ndarray
    sigma: np.ndarray
    scaled_gradient: float
    gn_step_sigma: float
    singular_values: np.ndarray
    effective_parameters: float
    rank_deficient: bool


def linear_algebra(J, r, *, n_data: int) -> LinearAlgebra:
    """:class:`LinearAlgebra` of the stacked Jacobian ``J`` ``(M, P)`` and residuals ``r``
    ``(M,)``, whose first ``n_data`` rows are the data's."""
    J, r = np.asarray(J, float), np.asarray(r, float)
    P = J.shape[1]
    A = J.T @ J
    evals, evecs = np.linalg.eigh(A)
    top = max(float(evals.max(initial=0.0)), 1e-300)
    ok = evals > RCOND**2 * top
    inv = np.where(ok, 1.0 / np.where(ok, evals, 1.0), 0.0)
    C = (evecs * inv) @ evecs.T
    sigma = np.sqrt(np.clip(np.diag(C), 0.0, None))
    if not ok.all():  # directions the data do not determine: infinite sigma along them
        null = evecs[:, ~ok]
        sigma = np.where(np.any(np.abs(null) > 1e-9, axis=1), np.inf, sigma)
    g = J.T @ r
    cn = np.linalg.norm(J, axis=0)
    rn = max(float(np.linalg.norm(r)), 1.0)
    sg = float(np.max(np.abs(g) / np.maximum(cn * rn, 1e-300), initial=0.0))
    delta = -C @ g
    with np.errstate(divide="ignore", invalid="ignore"):
        gn = float(np.max(np.where(sigma > 0, np.abs(delta) / sigma, 0.0), initial=0.0))
    Jd = J[:n_data]
    sv = np.linalg.svd(Jd, compute_uv=False) if Jd.size else np.zeros(0)
    p_eff = float(np.trace(Jd @ C @ Jd.T)) if P else 0.0
    Js = J / np.maximum(cn, 1e-300)
    s = np.linalg.svd(Js, compute_uv=False) if P else np.ones(1)
    deficient = bool(P and (cn.min() == 0.0 or s.min() < RCOND * s.max()))
    return LinearAlgebra(covariance=C, sigma=sigma, scaled_gradient=sg, gn_step_sigma=gn,
                         singular_values=sv, effective_parameters=p_eff,
                         rank_deficient=deficient)


def pushing_out(x, step, lo, hi) -> np.ndarray:
    """Mask ``(P,)`` of the coordinates that the Gauss-Newton step ``step`` (``delta`` of
    the module docstring, ``-(J^T J)^+ J^T r`` at ``x``) takes out of the box through the
    face nearer to them: the local quadratic model of the loss has its minimum beyond that
    bound. (An interior optimum near a face, where lm merely stopped short, is not pushed:
    its step ends inside.)

    >>> lo, hi = np.zeros(2), np.ones(2)
    >>> pushing_out(np.array([0.01, 0.99]), np.array([-0.5, 0.2]), lo, hi).tolist()
    [True, True]
    >>> pushing_out(np.array([0.01, 0.99]), np.array([-0.005, -0.2]), lo, hi).tolist()
    [False, False]
    """
    x, step, lo, hi = (np.asarray(a, float) for a in (x, step, lo, hi))
    end = x + step
    lower = x < 0.5 * (lo + hi)
    return np.where(lower, end < lo, end > hi)


def unresolved_rule(names: str) -> str:
    """The resolution rule the names (comma-separated shape names) were held to, in words.

    >>> unresolved_rule("nu")
    'sigma of nu above 0.25'
    >>> unresolved_rule("c13_coupling, c55_ratio")
    'sigma of c13_coupling above 0.25; of the log of the others above 1'
    """
    parts = [n.strip() for n in names.split(",")]
    linear = [n for n in parts if n in LINEAR_SHAPES]
    rules = [f"sigma of {n} above {RESOLVED_SIGMA * LINEAR_SHAPES[n]:g}" for n in linear]
    if len(linear) < len(parts):
        rules.append(f"of the log of the others above {RESOLVED_SIGMA:g}" if linear else
                     f"sigma of its log above {RESOLVED_SIGMA:g}")
    return "; ".join(rules)


def unresolved_fix(names: str) -> str:
    """What to do about unresolved shape parameters."""
    if "layer_factors" in names:
        return "fit fewer layer groups, give a smoothness or add data"
    more = "add data (more thicknesses, more points, or curves with smaller errors)"
    if "c13_coupling" in names:
        return (f"tie C13 = C55 (the Cauchy relation of central-force networks without "
                f"prestress: make_model('transverse', cauchy=True), jaxlattice fit --cauchy), "
                f"fit the one-parameter anisotropy model, or {more}")
    return more


def model_error_note(kind: str, hs, chi2: float, n: int) -> str:
    """The note of a continuum fit whose lattice counterpart (a triangular lattice with the
    fitted K2/K1, or with the fitted layer factors on its bond layers) differs from the
    continuum by ``chi2`` (in units of the data's errors) over ``n`` points, more than the
    noise, at the thicknesses ``hs`` (d): the continuum's parameters are effective values.

    >>> model_error_note("layers", [4.0, 6.0], 222.0, 62)[:48]
    'model error: at these thicknesses (h = 4, 6 d) a'
    """
    where = f"at these thicknesses (h = {', '.join(f'{h:.3g}' for h in hs)} d)"
    if kind == "layers":
        return (f"model error: {where} a triangular lattice with the fitted layer factors "
                f"differs from the layered continuum by chi2 = {chi2:.3g} over {n} points "
                f"(more than the noise): the continuum's layer factors are effective values, "
                f"biased against the spring constants of a lattice's layers; fit with "
                f"forward = 'lattice' for the lattice's constants")
    return (f"model error: {where} a triangular lattice with the "
            f"fitted K2/K1 differs from the continuum by chi2 = {chi2:.3g} over {n} points (more "
            f"than the noise): the continuum's K2/K1 is an effective value, biased against a "
            f"lattice's spring ratio; fit with forward = 'lattice' for the lattice's constants")


def verdict_of(status: str, quality) -> tuple[str, int]:
    """``(verdict, exit status)`` of a finished fit: ``("good", 0)`` for a converged fit
    with no quality note (``FitResult.good``); ``("flagged", 2)`` for a converged fit with
    notes (the model does not describe the data, a model error, a parameter on a bound or
    unresolved, ...: never a plain converged); ``("not converged", 2)`` for any other
    status. The status itself stays the optimizer's.

    >>> verdict_of("converged", ()), verdict_of("converged", ("model error: ...",))
    (('good', 0), ('flagged', 2))
    >>> verdict_of("max_steps", ())
    ('not converged', 2)
    """
    if status != "converged":
        return "not converged", EXIT_NOT_GOOD
    return ("flagged", EXIT_NOT_GOOD) if quality else ("good", EXIT_GOOD)


def note_heads(quality) -> list[str]:
    """The head of each quality note (its text before the first ``": "``), for a one-line
    summary of why a fit is flagged.

    >>> note_heads(["model error: at these thicknesses ...", "k_ratio not resolved"])
    ['model error', 'k_ratio not resolved']
    """
    return [q.split(": ", 1)[0] for q in quality]


def status_of(*, finite: bool, bound_names, unresolved, la: LinearAlgebra, hit_max: bool,
              gtol: float = GTOL, xtol: float = XTOL) -> tuple[str, str]:
    """(status, message) by the rules of the module docstring."""
    if not finite:
        return "nonfinite", ("the residuals or their Jacobian are not finite at the end (for "
                             "the lattice: an unconverged equilibrium)")
    if bound_names:
        return "at_bound", (f"{', '.join(bound_names)} ended on the bound of its range "
                            f"(fitting.bounds.RANGES; lm: on a saturated end of its map of "
                            f"the range): the data push it out of the physical range; the "
                            f"value is a bound, not an estimate")
    if la.rank_deficient or unresolved:
        what = ", ".join(unresolved) if unresolved else "a combination of the parameters"
        return "not_identifiable", (f"the data do not determine {what} ({unresolved_rule(what)}"
                                    f"; Jacobian rank-deficient otherwise); "
                                    f"{unresolved_fix(what)}")
    test = (f"scaled gradient {la.scaled_gradient:.1e} (tol {gtol:g}), Gauss-Newton step "
            f"{la.gn_step_sigma:.1e} sigma (tol {xtol:g})")
    if la.scaled_gradient <= gtol and la.gn_step_sigma <= xtol:
        return "converged", f"first-order optimal: {test}"
    if hit_max:
        return "max_steps", f"stopped by max_steps before optimality: {test}; raise max_steps"
    return "stalled", f"the engine stopped short of optimality: {test}"


def finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a))) for a in arrays)

