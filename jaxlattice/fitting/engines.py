r"""The local solvers behind :func:`jaxlattice.fitting.fit` (the ``optimizer=`` seam).

Each engine minimises ``|r(x)|^2`` over the box ``lo <= x <= hi`` of the flat unconstrained
parameters (:mod:`~jaxlattice.fitting.bounds`) from ``x0`` and returns an
:class:`EngineOutcome`; none of them decides whether the fit converged -- that is
:mod:`~jaxlattice.fitting.verdict`'s test at the returned point, the same for every engine.

* ``"trf"`` (default): ``scipy.optimize.least_squares(method="trf", bounds=(lo, hi),
  x_scale="jac")``, trust-region reflective, with the residuals and their exact Jacobian
  (forward mode through the equilibrium: one tangent solve per parameter) from one jitted
  call per point. ``steps`` = residual evaluations (``max_nfev``).
* ``"lm"``: ``optimistix.LevenbergMarquardt`` on ``x = lo + (hi - lo) sigmoid(z)`` (the box as
  a smooth map: LM has no bounds); the whole solve is one jitted JAX loop. The map only
  approaches a face: a coordinate the data push out of the box creeps towards it while
  the map's slope ``(hi - lo) sigmoid'(z)`` vanishes. A coordinate whose slope is below
  :data:`LM_SATURATION` x its largest value ``(hi - lo) / 4`` (``4 s (1 - s) <
  LM_SATURATION``, s = sigmoid(z): within about ``LM_SATURATION / 4`` of the box width of a
  face; for log K2/K1 in [log 1e-3, log 1e3], K2/K1 beyond about 966 or below 1.035e-3) is
  *saturated* (``EngineOutcome.saturated``); the verdict calls it ``at_bound`` when the
  Gauss-Newton step from there leaves the box through that face
  (:func:`~jaxlattice.fitting.verdict.pushing_out`: the data push it out), as trf, which
  stops on the face itself, does.
* ``"lbfgs"`` / ``"adam"``: optax on the loss, one jitted step at a time, each step projected
  on the box; they stop when the gradient is small or the loss stops improving (``ftol``,
  ``patience``), and the verdict then says whether that is convergence.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np

__all__ = ["ENGINES", "EngineOutcome", "trf", "lm", "optax_loop", "LM_SATURATION",
           "saturated"]

ENGINES = ("trf", "lm", "lbfgs", "adam")
#: lm: a coordinate whose map slope ``4 sigmoid(z) (1 - sigmoid(z))`` (1 at the centre of
#: the box) is below this is saturated on a face of the box (module docstring)
LM_SATURATION = 1e-2


@dataclasses.dataclass(frozen=True)
class EngineOutcome:
    """What an engine returns: the final flat parameters ``x`` ``(P,)``, ``steps`` (residual
    or loss evaluations), ``hit_max`` (stopped by the step limit), ``reason`` (the engine's
    own words), ``history`` / ``grad_history`` (loss and gradient norm per iteration),
    ``last_step`` (max-norm of the last accepted step, NaN if unknown), ``nonfinite``, and
    ``saturated``: lm's mask ``(P,)`` of coordinates on a saturated end of its map
    (:func:`saturated`; empty for the engines with true bounds)."""

    x: np.ndarray
    steps: int
    hit_max: bool
    reason: str
    history: tuple = ()
    grad_history: tuple = ()
    last_step: float = math.nan
    nonfinite: bool = False
    saturated: tuple = ()


def saturated(z, threshold: float = LM_SATURATION) -> np.ndarray:
    """Mask ``(P,)`` of the coordinates of lm's map ``x = lo + (hi - lo) sigmoid(z)`` whose
    slope, relative to its largest, ``4 sigmoid(z) (1 - sigmoid(z))``, is below
    ``threshold``: the map is saturated there and the coordinate sits on a face.

    >>> saturated(np.array([0.0, 3.0, -6.0, 8.0])).tolist()
    [False, False, True, True]
    """
    a = np.exp(-np.abs(np.asarray(z, float)))
    return 4.0 * a / (1.0 + a) ** 2 < threshold


def trf(rj, x0, lo, hi, *, max_steps: int, tol: float = 1e-12) -> EngineOutcome:
    """Trust-region reflective least squares (scipy) with exact Jacobians.

    ``rj(x) -> (r (M,), J (M, P))`` numpy; ``tol`` is scipy's ftol = xtol (gtol = tol / 100).
    """
    from scipy.optimize import least_squares

    cache: dict = {}

    def both(x):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = rj(np.asarray(x, float))
        return cache[key]

    hist, ghist, xs = [], [], []

    def callback(intermediate_result):
        r, J = both(intermediate_result.x)
        hist.append(float(r @ r))
        ghist.append(float(np.linalg.norm(2.0 * J.T @ r)))
        xs.append(np.array(intermediate_result.x))

    x0 = np.clip(np.asarray(x0, float), lo, hi)
    inner = (lo < x0) & (x0 < hi)
    x0 = np.where(inner, x0, np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)))
    r0 = both(x0)[0]
    if not np.all(np.isfinite(r0)):
        return EngineOutcome(x=x0, steps=1, hit_max=False, nonfinite=True,
                             reason="the residuals are not finite at the start (for the "
                                    "lattice: an unconverged equilibrium)")
    kw = {"callback": callback} if _has_callback() else {}  # scipy >= 1.16: the history
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1],
                            bounds=(lo, hi), method="trf", x_scale="jac", ftol=tol, xtol=tol,
                            gtol=tol * 1e-2, max_nfev=max_steps, **kw)
    if not hist:  # no callback: the end point only
        callback(res)
    last = float(np.max(np.abs(xs[-1] - xs[-2]))) if len(xs) >= 2 else (
        float(np.max(np.abs(res.x - x0))) if xs else math.nan)
    return EngineOutcome(x=np.asarray(res.x, float), steps=int(res.nfev),
                         hit_max=res.status == 0, reason=f"scipy trf: {res.message}",
                         history=tuple(hist), grad_history=tuple(ghist), last_step=last)


@functools.lru_cache(maxsize=1)
def _has_callback() -> bool:
    import inspect

    from scipy.optimize import least_squares

    return "callback" in inspect.signature(least_squares).parameters


def _logit(p):
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return np.log(p) - np.log1p(-p)


def lm(fn, args, x0, lo, hi, *, max_steps: int, tol: float = 1e-10) -> EngineOutcome:
    """Levenberg-Marquardt (optimistix) on the box through ``x = lo + (hi - lo) sigmoid(z)``.

    ``fn(x, args) -> r`` is JAX-traceable (pass the same function object for a cached
    compilation; data travel in ``args``). ``tol``: optimistix's rtol = atol.
    """
    import jax.numpy as jnp
    import optimistix as optx

    lo_j, hi_j = jnp.asarray(lo), jnp.asarray(hi)
    z0 = jnp.asarray(_logit((np.asarray(x0, float) - lo) / (hi - lo)))
    sol = _lm_solve(fn, z0, (args, lo_j, hi_j), max_steps, tol)
    z = np.asarray(sol.value)
    x = np.asarray(lo + (hi - lo) * (1.0 / (1.0 + np.exp(-z))))
    steps = int(sol.stats["num_steps"])
    ok = bool(sol.result == optx.RESULTS.successful)
    # optimistix says nonlinear_max_steps_reached (least_squares) or max_steps_reached
    hit_max = not ok and (bool(sol.result == optx.RESULTS.nonlinear_max_steps_reached)
                          or bool(sol.result == optx.RESULTS.max_steps_reached)
                          or steps >= int(max_steps))
    reason = "optimistix LM: " + ("converged (rtol/atol)" if ok else
                                  "max_steps reached" if hit_max else "stopped")
    return EngineOutcome(x=x, steps=steps, hit_max=hit_max, reason=reason,
                         nonfinite=not np.all(np.isfinite(x)),
                         saturated=tuple(bool(b) for b in saturated(z)))


def _lm_solve(fn, z0, args, max_steps, tol):
    return _lm_runner(fn, int(max_steps), float(tol))(z0, args)


@functools.lru_cache(maxsize=32)
def _lm_runner(fn, max_steps: int, tol: float):
    """The jitted optimistix solve for ``fn`` (compiled once per function and limits)."""
    import equinox as eqx
    import jax
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=tol, atol=tol)

    def mapped(z, a):
        data, lo, hi = a
        return fn(lo + (hi - lo) * jax.nn.sigmoid(z), data)

    @eqx.filter_jit
    def run(z0, a):
        return optx.least_squares(mapped, solver, z0, args=a, max_steps=max_steps,
                                  throw=False)

    return run


def optax_loop(step, init_state, x0, lo, hi, *, max_steps: int, gtol: float = 1e-9,
               ftol: float = 1e-12, patience: int = 5) -> EngineOutcome:
    """Projected optax iterations: ``step(x, state) -> (x_new, state, loss, grad)`` (jitted
    by the caller); after each step x is clipped to the box. Stops when the gradient norm
    is below ``gtol (1 + loss)``, when the loss has not improved by ``ftol (1 + loss)`` for
    ``patience`` steps, or at ``max_steps``; keeps the best point."""
    x = np.clip(np.asarray(x0, float), lo, hi)
    state = init_state(x)
    hist, ghist = [], []
    best = (math.inf, x)
    flat = 0
    last = math.nan
    reason, hit_max = f"stopped at max_steps = {max_steps}", True
    for k in range(max_steps):
        new, state, value, grad = step(x, state)
        value, g = float(value), np.asarray(grad)
        gn = float(np.linalg.norm(g))
        if not (math.isfinite(value) and math.isfinite(gn)):
            return EngineOutcome(x=best[1], steps=k + 1, hit_max=False, nonfinite=True,
                                 reason=f"the loss became non-finite at step {k}",
                                 history=tuple(hist), grad_history=tuple(ghist))
        hist.append(value)
        ghist.append(gn)
        improved = value < best[0] - ftol * (1.0 + abs(value))
        if value < best[0]:
            best = (value, x)
        flat = 0 if improved else flat + 1
        if gn <= gtol * (1.0 + abs(value)):
            reason, hit_max = f"gradient norm {gn:.2e} <= gtol (1 + loss)", False
            break
        if k > 0 and flat >= patience:
            reason, hit_max = f"no progress for {patience} steps", False
            break
        new = np.clip(np.asarray(new, float), lo, hi)
        last = float(np.max(np.abs(new - x)))
        x = new
    return EngineOutcome(x=np.asarray(best[1]), steps=len(hist), hit_max=hit_max,
                         reason=f"optax: {reason}", history=tuple(hist),
                         grad_history=tuple(ghist), last_step=last)
