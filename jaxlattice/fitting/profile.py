r"""Where the Gauss-Newton sigma is not to be trusted, and the profile-likelihood interval.

The uncertainties of :func:`~jaxlattice.fitting.fit` come from the Gauss-Newton covariance
``C`` at the optimum: exact for a loss quadratic in the parameters. This module checks that
assumption and, where it fails, measures the interval itself.

Notation: ``L(x) = |r(x)|^2`` the fit's loss (chi-square plus any smoothness penalty) of the
flat unconstrained parameters x inside the box ``lo <= x <= hi``, ``x_hat`` its minimum,
``s`` the fit's scale (1, or chi2/dof where the uncertainties are scaled: the covariance is
``s (J^T J)^+``), and ``phi = a . x`` a shape coordinate (log K2/K1, a log layer factor,
log C33/C11 or log C55/C11, or the Poisson ratio or the coupling C13/sqrt(C11 C33) over its
scale, ``verdict.LINEAR_SHAPES``: :func:`~jaxlattice.fitting.models.shape_coordinates`;
each is linear in x, so ``a`` is a constant row).

* **the check** (:func:`quadratic_check`): the Gauss-Newton sigma of phi is
  ``sigma = sqrt(a^T C a)``, and the step of one sigma along which the other coordinates
  follow linearly is ``d = C a / sigma`` (for a flat coordinate i: ``C[:, i] /
  sqrt(C[i, i])``). A quadratic loss rises by exactly ``s`` at ``x_hat +- d``; the check
  evaluates the real loss there and calls phi's likelihood *non-quadratic* when either rise,
  over ``s``, differs from 1 by more than :data:`QUADRATIC_RTOL`. Two loss evaluations per
  coordinate.
* **the profile** of phi, ``L_p(t) = min { L(x) : a . x = t, lo <= x <= hi }``: the other
  coordinates refitted at each fixed value t. Its 68 % interval (one parameter) is where
  ``L_p(t) <= L(x_hat) + delta s`` with ``delta = 1`` (:func:`profile_interval`); for a
  quadratic loss its half-width is the Gauss-Newton sigma. Each end is found by
  :func:`scipy.optimize.brentq` on ``L_p(t) - L(x_hat) - delta s`` after a bracketing
  search outwards from the optimum; each profile point is a refit by the fit's own
  trust-region engine (:func:`~jaxlattice.fitting.engines.trf`, with the box) of the
  residuals with one more row, ``w (a . x - t)``, ``w =`` :data:`CONSTRAINT_WEIGHT` /
  sigma: the solution x* of that problem minimises L on the hyperplane ``a . x = a . x*``,
  which lies within ``~sigma / CONSTRAINT_WEIGHT^2`` of t, so ``L_p`` is exact to that.
  Where L_p stays below the threshold up to the end of phi's reach inside the box (the
  parameter's range, :mod:`~jaxlattice.fitting.bounds`), that side of the interval is the
  bound and is *open*.

Example: a loss quadratic in x (two coordinates, correlated): the check finds a rise of 1
at one sigma, and the profile interval is the Gauss-Newton one, x_hat +- sigma.

>>> import numpy as np
>>> J = np.array([[1.0, 0.5], [0.0, 2.0], [1.0, 1.0]]); y = np.array([0.3, -0.2, 0.1])
>>> rj = lambda x: (J @ x - y, J)
>>> x = np.linalg.lstsq(J, y, rcond=None)[0]; C = np.linalg.inv(J.T @ J)
>>> lo, hi = np.full(2, -10.0), np.full(2, 10.0); a = np.array([1.0, 0.0])
>>> np.round(quadratic_check(rj, x, C, a[None], lo, hi, 1.0), 6).tolist()
[[1.0, 1.0]]
>>> iv = profile_interval(rj, x, C, a, lo, hi, 1.0)
>>> bool(np.allclose([iv.lo, iv.hi], x[0] + np.array([-1, 1]) * np.sqrt(C[0, 0]), atol=1e-6))
True
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import engines as fe
from . import models as fm
from . import verdict as fv

__all__ = ["INTERVALS", "QUADRATIC_RTOL", "DELTA", "CONSTRAINT_WEIGHT", "PROFILE_XTOL",
           "PROFILE_XTOL_ABS", "LOWER_TOL", "SCAN_POINTS", "profile_scan",
           "Interval", "memo", "quadratic_check", "non_quadratic", "profile_interval",
           "profile_loss",
           "shape_intervals", "shape_value", "shape_coordinate"]

#: ``fit(intervals=...)``: ``"auto"`` (default) profiles the shape parameters whose check
#: fires, ``"profile"`` all of them, ``"none"`` none (the check still runs)
INTERVALS = ("auto", "profile", "none")
#: the check fires when the loss's rise at +-1 Gauss-Newton sigma, over the fit's scale,
#: differs from 1 (the quadratic's) by more than this fraction on either side
QUADRATIC_RTOL = 0.25
#: the interval's threshold: the loss rise (times the fit's scale) that bounds it; 1 is a
#: 68 % interval of one parameter (chi-square with one degree of freedom)
DELTA = 1.0
#: the constraint row's weight, in units of 1 / sigma of the profiled coordinate
CONSTRAINT_WEIGHT = 1e4
#: brentq's tolerance on an interval end, in Gauss-Newton sigmas of the coordinate, and at
#: most :data:`PROFILE_XTOL_ABS` in the coordinate itself (for a log coordinate a relative
#: 1e-4 of the physical parameter)
PROFILE_XTOL, PROFILE_XTOL_ABS = 1e-3, 1e-4
#: the trust-region tolerance of a profile point's refit (``engines.trf``'s ``tol``)
REFIT_TOL = 1e-8
#: the looser tolerance of :func:`profile_scan`'s refits: the scan looks for basins (local
#: minima of the profile across the range), which a restart then solves to REFIT_TOL's
SCAN_TOL = 1e-4
#: most outward steps of the bracketing search on one side (each at most 4x the last)
MAX_EXPAND = 16
#: a profile point whose loss is below the fit's minimum by more than this (times the
#: scale) is *a lower minimum*: the fit ended in a local minimum (``shape_intervals``'
#: ``lower``; :func:`~jaxlattice.fitting.fit` restarts its local solve from it)
LOWER_TOL = 1e-2
#: points of :func:`profile_scan`: the profile of a shape coordinate that ended on a face of
#: the box, over the interior of its range (``shape_intervals``, status ``at_bound``)
SCAN_POINTS = 9


@dataclasses.dataclass(frozen=True)
class Interval:
    """A profile interval of one coordinate phi: ``lo``, ``hi`` (phi's units; NaN where a
    refit was not finite), ``open_lo`` / ``open_hi`` (that end is the bound of phi's reach in
    the box: the profile did not reach the threshold), ``evaluations`` (residual and
    Jacobian evaluations of its refits), ``lowest``: the smallest loss a profile point
    found, below the fit's minimum when the fit did not end at the minimum of the loss, and
    ``lowest_x``: that point (flat, ``(P,)``; None where no point was finite)."""

    lo: float
    hi: float
    open_lo: bool
    open_hi: bool
    evaluations: int
    lowest: float
    lowest_x: np.ndarray | None = None


class _Memo:
    """``rj`` with its last few evaluations kept: the engine, the check and the profile ask
    for the same points more than once (a refit's start, its last point)."""

    def __init__(self, rj, keep: int = 8):
        self.rj, self.keep, self.store, self.calls = rj, keep, {}, 0

    def __call__(self, x):
        x = np.asarray(x, float)
        k = x.tobytes()
        if k not in self.store:
            if len(self.store) >= self.keep:
                self.store.pop(next(iter(self.store)))
            self.calls += 1
            r, J = self.rj(x)
            self.store[k] = (np.asarray(r, float), np.asarray(J, float))
        return self.store[k]

    def loss(self, x) -> float:
        r = self(x)[0]
        return float(r @ r) if np.all(np.isfinite(r)) else math.nan


def memo(rj):
    """``rj`` with its last few evaluations kept (an ``rj`` already kept is returned as it
    is): pass one to :func:`quadratic_check` and :func:`profile_interval` both, and the
    profile's first refits start from points the check evaluated."""
    return rj if isinstance(rj, _Memo) else _Memo(rj)


def quadratic_check(rj, x, C, A, lo, hi, scale: float) -> np.ndarray:
    """``(K, 2)``: the loss's rise ``L(x +- d_k) - L(x)`` over ``scale`` at minus and plus
    one Gauss-Newton sigma of each coordinate ``phi_k = A[k] . x`` (``d_k = C A[k] /
    sqrt(A[k]^T C A[k])``; module docstring): 1 for a quadratic loss. NaN where the
    coordinate's sigma is not finite and positive, or the step leaves the box.

    ``rj(x) -> (r (M,), J (M, P))`` gives the fit's stacked residuals (data and penalty
    rows); ``C`` ``(P, P)``: the covariance in the fit's scaling (``scale`` times the
    pseudo-inverse of ``J^T J``)."""
    rj = memo(rj)
    x, C, A = np.asarray(x, float), np.asarray(C, float), np.atleast_2d(np.asarray(A, float))
    base = rj.loss(x)
    out = np.full((A.shape[0], 2), np.nan)
    for k, a in enumerate(A):
        var = float(a @ C @ a)
        if not (math.isfinite(var) and var > 0.0 and math.isfinite(base)):
            continue
        d = C @ a / math.sqrt(var)
        for j, sgn in enumerate((-1.0, 1.0)):
            xs = x + sgn * d
            if np.all((xs >= lo) & (xs <= hi)):
                out[k, j] = (rj.loss(xs) - base) / scale
    return out


def non_quadratic(rises, rtol: float = QUADRATIC_RTOL) -> np.ndarray:
    """Mask ``(K,)`` of the coordinates whose check (``rises`` of :func:`quadratic_check`)
    fires: a finite rise that differs from 1 by more than ``rtol`` on either side.

    >>> non_quadratic(np.array([[1.02, 0.97], [0.3, 1.1], [np.nan, 1.0]])).tolist()
    [False, True, False]
    """
    r = np.asarray(rises, float)
    with np.errstate(invalid="ignore"):
        return np.any(np.isfinite(r) & (np.abs(r - 1.0) > rtol), axis=1)


def _reach(x, a, lo, hi) -> tuple[float, float]:
    """The smallest and largest ``a . y`` over the box (phi's range inside it)."""
    lo_t = float(np.sum(np.minimum(a * lo, a * hi)))
    hi_t = float(np.sum(np.maximum(a * lo, a * hi)))
    return lo_t, hi_t


class _Profile:
    """The profile ``L_p(t)`` of one coordinate (module docstring), its points kept: each
    refit starts from the nearest point found, moved along the covariance's direction."""

    def __init__(self, rj, x, C, a, lo, hi, max_steps, tol=None):
        self.rj, self.a, self.lo, self.hi, self.max_steps = rj, a, lo, hi, max_steps
        self.tol = REFIT_TOL if tol is None else tol
        var = float(a @ C @ a)
        self.sigma = math.sqrt(var)
        self.per_unit = C @ a / var  # dx per unit of phi, the others following linearly
        self.w = CONSTRAINT_WEIGHT / self.sigma
        self.points = {float(a @ x): (np.asarray(x, float), rj.loss(x))}

    def __call__(self, t: float) -> float:
        """``L_p(t)`` (NaN where the refit is not finite)."""
        t = float(t)
        if t in self.points:
            return self.points[t][1]
        x0 = np.clip(self._start(t), self.lo, self.hi)
        a, w, rj = self.a, self.w, self.rj

        def rj_t(y):
            r, J = rj(y)
            return np.append(r, w * (a @ y - t)), np.vstack([J, w * a])

        out = fe.trf(rj_t, x0, self.lo, self.hi, max_steps=self.max_steps, tol=self.tol)
        value = rj.loss(out.x) if not out.nonfinite else math.nan
        self.points[t] = (np.asarray(out.x, float), value)
        return value

    def _start(self, t: float) -> np.ndarray:
        """The refit's start at t: the nearest point found, moved along the secant of the
        valley through it and the next nearest (on a curved valley the covariance's
        direction at the optimum soon leaves its floor), or along the covariance's
        direction while there is one point."""
        near = sorted(self.points, key=lambda s: abs(s - t))[:2]
        x1 = self.points[near[0]][0]
        if len(near) < 2 or near[1] == near[0]:
            return x1 + self.per_unit * (t - near[0])
        x2 = self.points[near[1]][0]
        return x1 + (x1 - x2) / (near[0] - near[1]) * (t - near[0])

    def lowest(self) -> tuple[float, np.ndarray | None]:
        """The smallest finite loss of the points found, and its point (NaN, None: none)."""
        finite = [(v, y) for y, v in self.points.values() if math.isfinite(v)]
        return min(finite, key=lambda p: p[0], default=(math.nan, None))


def profile_loss(rj, x, C, a, lo, hi, values, *, max_steps: int = 50) -> np.ndarray:
    """``L_p(t)`` ``(n,)`` of ``phi = a . x`` at each of ``values`` (phi's units; refits
    as :func:`profile_interval`'s, each started from the nearest point already found; NaN
    where a refit is not finite), ``x`` the fit's minimum."""
    prof = _Profile(memo(rj), np.asarray(x, float), np.asarray(C, float),
                    np.asarray(a, float), np.asarray(lo, float), np.asarray(hi, float),
                    max_steps)
    values = np.atleast_1d(np.asarray(values, float))
    out = np.empty(values.size)
    t_hat = float(np.asarray(a, float) @ np.asarray(x, float))
    for i in np.argsort(np.abs(values - t_hat)):  # outwards: each starts from a neighbour
        out[i] = prof(values[i])
    return out


def _side(prof: _Profile, t_hat: float, target: float, bound: float):
    """The end of the interval between ``t_hat`` and ``bound`` (phi's reach that way):
    ``(t, open)``; ``(bound, True)`` where the profile stays below ``target`` up to it;
    NaN where a refit was not finite."""
    from scipy.optimize import brentq

    span = bound - t_hat
    if abs(span) <= 1e-12 * max(1.0, abs(bound)):
        return bound, True  # the optimum is on the face
    sgn = math.copysign(1.0, span)
    f = lambda t: prof(t) - target  # noqa: E731
    t_in, dist = t_hat, min(prof.sigma, abs(span))
    for _ in range(MAX_EXPAND):
        t_out = t_hat + sgn * dist
        v = f(t_out)
        if not math.isfinite(v):
            return math.nan, False
        if v >= 0.0:
            t = brentq(f, t_in, t_out, xtol=min(PROFILE_XTOL * prof.sigma, PROFILE_XTOL_ABS),
                       maxiter=60)
            return float(t), False
        if dist >= abs(span):
            return bound, True
        rise = prof(t_out) - prof(t_hat)
        grow = math.sqrt((target - prof(t_hat)) / max(rise, 1e-3 * (target - prof(t_hat))))
        t_in, dist = t_out, min(abs(span), dist * min(max(1.1 * grow, 1.25), 4.0))
    return math.nan, False


def profile_scan(rj, x, C, a, lo, hi, *, n: int = SCAN_POINTS, max_steps: int = 50,
                 tol: float = SCAN_TOL):
    """The profile ``L_p(t)`` of ``phi = a . x`` at ``n`` values evenly spaced over the
    interior of phi's reach in the box (its faces left out), refitted outwards from the end
    point ``x``: a look along the whole range of one coordinate for another basin (after a
    fit that ended on a bound, whose profile interval stays next to it), each refit to the
    trust-region tolerance ``tol`` (:data:`SCAN_TOL`). Returns ``(t (n,),
    L_p (n,), points)``, ``points`` the refitted flat points (NaN loss where a refit is not
    finite); empty arrays where phi's Gauss-Newton sigma is not finite and positive."""
    x, C, a = (np.asarray(v, float) for v in (x, C, a))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    var = float(a @ C @ a)
    if not (math.isfinite(var) and var > 0.0):
        return np.zeros(0), np.zeros(0), []
    prof = _Profile(memo(rj), x, C, a, lo, hi, max_steps, tol)
    r_lo, r_hi = _reach(x, a, lo, hi)
    ts = [float(t) for t in np.linspace(r_lo, r_hi, n + 2)[1:-1]]
    t_hat = float(a @ x)
    for t in sorted(ts, key=lambda t: abs(t - t_hat)):  # each from its neighbour
        prof(t)
    return (np.asarray(ts), np.array([prof.points[t][1] for t in ts]),
            [prof.points[t][0] for t in ts])


def _on_face(x, a, lo, hi) -> bool:
    """Whether ``phi = a . x`` is at an end of its reach in the box."""
    r_lo, r_hi = _reach(x, a, lo, hi)
    t, tol = float(a @ x), 1e-9 * max(r_hi - r_lo, 1e-300)
    return abs(t - r_lo) <= tol or abs(t - r_hi) <= tol


def profile_interval(rj, x, C, a, lo, hi, scale: float, *, delta: float = DELTA,
                     max_steps: int = 50) -> Interval:
    """The profile-likelihood interval of ``phi = a . x`` (module docstring): the values t
    where ``min {L(y) : a . y = t, y in the box} = L(x) + delta scale``, x the fit's minimum.

    ``rj(x) -> (r, J)``: the fit's stacked residuals and Jacobian (the loss is ``|r|^2``);
    ``C``: the covariance in the fit's scaling (it sets the first step, sigma, and the
    direction the other coordinates follow); ``lo``, ``hi``: the box; ``max_steps``: the
    trust-region refit's limit per profile point. ``phi``'s Gauss-Newton sigma must be
    finite and positive."""
    rj = memo(rj)
    x, C, a = (np.asarray(v, float) for v in (x, C, a))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    calls0 = rj.calls
    prof = _Profile(rj, x, C, a, lo, hi, max_steps)
    t_hat = float(a @ x)
    target = prof(t_hat) + delta * scale
    r_lo, r_hi = _reach(x, a, lo, hi)
    t_lo, open_lo = _side(prof, t_hat, target, r_lo)
    t_hi, open_hi = _side(prof, t_hat, target, r_hi)
    lowest, lowest_x = prof.lowest()
    return Interval(lo=t_lo, hi=t_hi, open_lo=open_lo, open_hi=open_hi,
                    evaluations=rj.calls - calls0, lowest=lowest, lowest_x=lowest_x)


# -- the shape parameters of a fit ------------------------------------------------------------

def _key(name: str) -> str:
    """The physical parameter of a shape name (``layer_factors[g]`` -> ``layer_factors``)."""
    return name.split("[", 1)[0]


def _name(model, name) -> str:
    return fm.shape_names(model)[0] if name is None else name


def shape_value(model, phi, name: str | None = None) -> np.ndarray:
    """The physical shape parameter ``name`` (one of ``models.shape_names(model)``; default
    the first) of its shape coordinate phi: a ratio (K2/K1, a layer factor, C33/C11,
    C55/C11) ``exp(phi)``; nu or the coupling C13/sqrt(C11 C33) ``phi`` times its scale
    (``verdict.LINEAR_SHAPES``). Increasing in phi.

    >>> from jaxlattice.fitting import models
    >>> t = models.make_model("transverse")
    >>> float(shape_value(t, 2.0, "c13_coupling")), float(shape_value(t, 0.0, "c55_ratio"))
    (0.5, 1.0)
    """
    phi, key = np.asarray(phi, float), _key(_name(model, name))
    return phi * fv.LINEAR_SHAPES[key] if key in fv.LINEAR_SHAPES else np.exp(phi)


def shape_coordinate(model, name: str, value) -> np.ndarray:
    """The inverse of :func:`shape_value`: the shape coordinate phi of physical values of
    the shape parameter ``name``."""
    v, key = np.asarray(value, float), _key(name)
    return v / fv.LINEAR_SHAPES[key] if key in fv.LINEAR_SHAPES else np.log(v)


def _slope(model, phi: float, name: str | None = None) -> float:
    """d(physical) / d(phi) of :func:`shape_value`."""
    key = _key(_name(model, name))
    return fv.LINEAR_SHAPES[key] if key in fv.LINEAR_SHAPES else math.exp(phi)


def shape_intervals(model, rj, x, C, A, resolved, lo, hi, phys, sig, interval, *,
                    scale: float, loss_min: float, status: str, intervals: str = "auto",
                    replace: bool = True) -> dict:
    """The quadratic check of a fit's shape coordinates ``phi = A x`` (``A`` ``(K, P)``, the
    rows of :func:`fitting.fit`'s log shape, in the order of ``models.shape_names``) and
    their profile intervals where asked: ``intervals="auto"`` where the check fires, for a
    fit whose ``status`` is converged or at_bound (a minimum, perhaps on the box);
    ``"profile"``: every coordinate that is ``resolved`` (a finite Gauss-Newton sigma);
    ``"none"``: no interval.

    ``rj``: the fit's residuals and Jacobian (:func:`memo` of them); ``C``: the covariance
    in the fit's scaling ``scale``; ``loss_min``: the loss at ``x``; ``phys``, ``sig``: the
    physical parameters and their uncertainties (dicts), ``interval``: the same keys, NaN
    ``shape + (2,)``. ``replace``: an interval's half-width (physical units) becomes the
    uncertainty. Returns ``sig``, ``interval`` (physical units), ``method`` (the names
    profiled), ``open`` (``(name, "lo" | "hi")``), ``check`` (``(name, rise at -1, rise
    at +1)``), ``message`` (a part for the fit's message, ``""`` when nothing was profiled),
    ``notes`` (quality notes: an interval end that is the range's, not the data's; a
    profile point below the fit's minimum) and ``lower``: the flat point of the lowest
    profile point where it is below ``loss_min`` by more than :data:`LOWER_TOL` times the
    scale (a lower minimum's basin), else None. For a fit ended ``at_bound``, the profile
    of each shape coordinate on a face of the box is also scanned over that coordinate's
    whole range (not with ``intervals="none"``; :func:`profile_scan`, :data:`SCAN_POINTS`
    refits): its interval stays next to the bound, and another basin may lie across the
    range; ``basin``: the point of the
    scan's lowest interior local minimum (a start in another basin, not known to be lower
    until a fit from it ends), else None."""
    rj = memo(rj)
    resolved = np.asarray(resolved, bool)
    rises = np.full((A.shape[0], 2), np.nan)
    rises[resolved] = quadratic_check(rj, x, C, A[resolved], lo, hi, scale)
    fires = non_quadratic(rises)
    names = fm.shape_names(model)
    out = dict(sig=sig, interval=interval, method=(), open=(), message="", notes=[], lower=None,
               basin=None,
               check=tuple((n, float(a), float(b)) for n, (a, b) in zip(names, rises,
                                                                          strict=True)))
    minimum = status in ("converged", "at_bound")
    todo = [k for k in range(len(names)) if resolved[k] and (
        intervals == "profile" or (intervals == "auto" and fires[k] and minimum))]
    lowest, lower, basin = (_bound_scan(rj, x, C, A, resolved, lo, hi) if
                            status == "at_bound" and intervals != "none" else
                            (math.inf, None, None))
    out["basin"] = basin
    if not todo:
        return dict(out, **_lower_minimum(lowest, lower, loss_min, scale))
    # each shape name's physical entry and its index in it (layer_factors[g]: g)
    where = [(_key(n), int(n[len(_key(n)) + 1:-1]) if "[" in n else 0) for n in names]
    iv = {key: np.array(interval[key], float).reshape(-1, 2) for key, _ in where}
    s = {key: np.array(sig[key], float).reshape(-1) for key, _ in where}
    parts, notes, opened = [], [], []
    for k in todo:
        res = profile_interval(rj, x, C, A[k], lo, hi, scale)
        if res.lowest < lowest:
            lowest, lower = res.lowest, res.lowest_x
        key, g = where[k]
        iv[key][g] = shape_value(model, [res.lo, res.hi], names[k])
        if replace and np.isfinite(iv[key][g]).all():
            s[key][g] = 0.5 * (iv[key][g, 1] - iv[key][g, 0])
        ends = [e for e, o in (("lo", res.open_lo), ("hi", res.open_hi)) if o]
        opened += [(names[k], e) for e in ends]
        phi = float(A[k] @ x)
        gn = _slope(model, phi, names[k]) * math.sqrt(max(float(A[k] @ C @ A[k]), 0.0))
        parts.append(_message_part(names[k], iv[key][g], ends, gn,
                                   rises[k] if fires[k] else None))
        if ends and status == "converged":
            notes.append(_open_note(names[k], iv[key][g], ends))
    found = _lower_minimum(lowest, lower, loss_min, scale)
    notes += found.pop("notes")
    interval, sig = dict(interval), dict(sig)
    for key in iv:
        interval[key] = np.reshape(iv[key], np.shape(phys[key]) + (2,))
        sig[key] = np.reshape(s[key], np.shape(phys[key]))
    return dict(out, sig=sig, interval=interval, method=tuple(names[k] for k in todo),
                open=tuple(opened), message="; " + "; ".join(parts), notes=notes, **found)


def _bound_scan(rj, x, C, A, resolved, lo, hi):
    """For a fit ended ``at_bound`` (the caller decides): :func:`profile_scan` of each
    resolved shape coordinate on a face of the box. Returns ``(lowest loss, its point,
    basin)``: ``basin`` the point of the lowest interior local minimum of a scanned profile
    (lower than both its neighbours, not the scan's end points: a basin away from the bound,
    which a restart from it finds the minimum of), or None; ``(inf, None, None)`` where
    nothing was scanned."""
    best, point, basin, basin_loss = math.inf, None, None, math.inf
    for k in np.flatnonzero(np.asarray(resolved, bool)):
        if not _on_face(x, A[k], lo, hi):
            continue
        _, losses, points = profile_scan(rj, x, C, A[k], lo, hi)
        for i, (v, y) in enumerate(zip(losses, points, strict=True)):
            if not math.isfinite(v):
                continue
            if v < best:
                best, point = v, y
            if 0 < i < len(losses) - 1 and v < losses[i - 1] and v < losses[i + 1] \
                    and v < basin_loss:
                basin, basin_loss = y, v
    return best, point, basin


def _lower_minimum(lowest, lower, loss_min: float, scale: float) -> dict:
    """``lower`` (the point) and the quality note where ``lowest`` is below the fit's
    minimum by more than :data:`LOWER_TOL` times the scale; else ``lower`` None."""
    if not lowest < loss_min - LOWER_TOL * scale:
        return dict(lower=None, notes=[])
    return dict(lower=lower, notes=[
        f"a lower minimum: a profile refit found the loss {loss_min - lowest:.3g} below the "
        f"fit's end point: the fit ended in a local minimum (start elsewhere: params0, or "
        f"the scan)"])


def _sides(ends) -> str:
    return " and ".join("below" if e == "lo" else "above" for e in ends)


def _message_part(name, iv, ends, gn, rises) -> str:
    """The fit message's words on one profiled parameter (``rises``: the check's, when it
    fired)."""
    head = name if rises is None else (
        f"likelihood not quadratic in {name} (loss rise {rises[0]:.3g} and {rises[1]:.3g} at "
        f"-1 and +1 Gauss-Newton sigma, 1 if quadratic)")
    where = f" (open {_sides(ends)}: the bound of the range)" if ends else ""
    return (f"{head}: profile interval [{iv[0]:.4g}, {iv[1]:.4g}]{where}, Gauss-Newton sigma "
            f"{gn:.2g}")


def _open_note(name, iv, ends) -> str:
    """The quality note of an interval that ends on the range, not on the data."""
    return (f"{name} not bounded by the data {_sides(ends)}: its profile stays within "
            f"{DELTA:g} (times the scale) of the minimum up to the bound of its range, so its "
            f"interval [{iv[0]:.4g}, {iv[1]:.4g}] ends on the range, not on the data; "
            f"{fv.unresolved_fix(name)}")
