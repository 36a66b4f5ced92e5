"""Statuses that mean what they say (issue 26), required EXACTLY for constructed cases:
the rules of ``verdict.status_of`` on hand-made Jacobians, ``at_bound`` from every engine
(lm too: its smooth map of the box only approaches a face), ``not_identifiable``,
``stalled`` and ``max_steps``; and the headline failure -- an L-BFGS fit whose loss rises
on its first steps and never comes back below its start is not called converged: only
the first-order test, recomputed here from an independent Jacobian, makes a fit
converged."""

import doctest
import importlib
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree
from matrix_data import lattice_curve

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.fitting import data, engines, init_params, make_model, residuals
from jaxlattice.fitting import fit as fit_fn
from jaxlattice.fitting import verdict as fv

FIT = sys.modules["jaxlattice.fitting.fit"]  # the module (the package exports the function)


def _fit(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the notes are checked where they matter
        return fit_fn(*args, **kwargs)


def _first_order(res, curves):
    """(scaled gradient, Gauss-Newton step in sigma) at the result, from a Jacobian made
    here (``jax.jacfwd`` of the public ``residuals``), not the engine's."""
    flat, unravel = ravel_pytree(res.theta)
    r = np.asarray(residuals(unravel(flat), res.model, curves))
    J = np.asarray(jax.jacfwd(lambda f: residuals(unravel(f), res.model, curves))(flat))
    g = J.T @ r
    sg = np.max(np.abs(g) / (np.linalg.norm(J, axis=0) * max(np.linalg.norm(r), 1.0)))
    C = np.linalg.pinv(J.T @ J)
    gn = np.max(np.abs(C @ g) / np.sqrt(np.diag(C)))
    return float(sg), float(gn)


# -- verdict.status_of on hand-made inputs ------------------------------------------------------

J_FULL = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])


def _la(J, r):
    return fv.linear_algebra(np.asarray(J, float), np.asarray(r, float), n_data=len(r))


def _optimal_r(J):
    """Residuals orthogonal to the columns of J (a least-squares optimum), norm ~ 1."""
    r = np.array([1.0, -0.5, 0.3])
    return r - J @ np.linalg.lstsq(J, r, rcond=None)[0]


def _la_made(sg, gn, deficient=False):
    return fv.LinearAlgebra(covariance=np.eye(2), sigma=np.ones(2), scaled_gradient=sg,
                            gn_step_sigma=gn, singular_values=np.ones(2),
                            effective_parameters=2.0, rank_deficient=deficient)


def test_status_of_converged_only_at_first_order_optimality():
    la = _la(J_FULL, _optimal_r(J_FULL))
    assert la.scaled_gradient < 1e-12 and la.gn_step_sigma < 1e-12
    st, msg = fv.status_of(finite=True, bound_names=(), unresolved=(), la=la, hit_max=False)
    assert st == "converged" and "first-order optimal" in msg
    # at the optimum, hitting the step limit does not matter
    assert fv.status_of(finite=True, bound_names=(), unresolved=(), la=la,
                        hit_max=True)[0] == "converged"
    # off the optimum: max_steps when the engine hit its limit, else stalled
    la_off = _la(J_FULL, _optimal_r(J_FULL) + J_FULL @ np.array([0.3, -0.2]))
    assert la_off.scaled_gradient > 1e-3
    assert fv.status_of(finite=True, bound_names=(), unresolved=(), la=la_off,
                        hit_max=True)[0] == "max_steps"
    st, msg = fv.status_of(finite=True, bound_names=(), unresolved=(), la=la_off,
                           hit_max=False)
    assert st == "stalled" and "short of optimality" in msg


def test_status_of_needs_both_tests():
    """Both the scaled gradient (gtol) and the Gauss-Newton step (xtol sigma)."""
    kw = dict(finite=True, bound_names=(), unresolved=(), hit_max=False)
    assert fv.status_of(la=_la_made(1e-7, 1e-4), **kw)[0] == "converged"
    assert fv.status_of(la=_la_made(2e-6, 1e-4), **kw)[0] == "stalled"  # gradient
    assert fv.status_of(la=_la_made(1e-7, 2e-3), **kw)[0] == "stalled"  # step
    assert fv.status_of(la=_la_made(2e-6, 1e-4), gtol=1e-5, **kw)[0] == "converged"
    assert fv.status_of(la=_la_made(1e-7, 2e-3), xtol=1e-2, **kw)[0] == "converged"
    assert (fv.GTOL, fv.XTOL) == (1e-6, 1e-3)


def test_status_of_precedence():
    """nonfinite > at_bound > not_identifiable > converged."""
    good = _la_made(0.0, 0.0)
    deficient = _la_made(0.0, 0.0, deficient=True)
    assert fv.status_of(finite=False, bound_names=("log_k_ratio",), unresolved=("k_ratio",),
                        la=None, hit_max=True)[0] == "nonfinite"
    st, msg = fv.status_of(finite=True, bound_names=("log_k_ratio",), unresolved=("k_ratio",),
                           la=deficient, hit_max=False)
    assert st == "at_bound" and "log_k_ratio" in msg and "not an estimate" in msg
    st, msg = fv.status_of(finite=True, bound_names=(), unresolved=("k_ratio",), la=good,
                           hit_max=False)
    assert st == "not_identifiable" and "k_ratio" in msg
    st, msg = fv.status_of(finite=True, bound_names=(), unresolved=(), la=deficient,
                           hit_max=False)
    assert st == "not_identifiable" and "a combination of the parameters" in msg


def test_rank_deficient_jacobian_is_not_identifiable():
    """Two identical columns: rank 1 of 2, the null direction's sigma infinite."""
    J = np.array([[1.0, 1.0], [2.0, 2.0], [0.5, 0.5]])
    la = _la(J, np.array([0.1, -0.05, 0.0]))
    assert la.rank_deficient and np.all(np.isinf(la.sigma))
    assert la.effective_parameters == pytest.approx(1.0)
    assert fv.status_of(finite=True, bound_names=(), unresolved=(), la=la,
                        hit_max=False)[0] == "not_identifiable"
    assert not _la(J_FULL, _optimal_r(J_FULL)).rank_deficient


def test_lm_saturation_and_pushing_out():
    """The lm map's saturation threshold (4 s (1 - s) < LM_SATURATION) and the outward
    Gauss-Newton step that together make lm's at_bound."""
    z_edge = np.log(4.0 / engines.LM_SATURATION)  # 4 e^-z ~ threshold for large z
    assert engines.saturated(np.array([z_edge + 0.1, -(z_edge + 0.1)])).all()
    assert not engines.saturated(np.array([z_edge - 0.1, -(z_edge - 0.1), 0.0])).any()
    lo, hi = np.array([-6.9, -6.9]), np.array([6.9, 6.9])
    x = np.array([6.89, -6.89])
    assert fv.pushing_out(x, np.array([1.0, -1.0]), lo, hi).tolist() == [True, True]
    assert fv.pushing_out(x, np.array([-1.0, 1.0]), lo, hi).tolist() == [False, False]
    assert fv.pushing_out(x, np.array([0.005, -0.005]), lo, hi).tolist() == [False, False]


@pytest.mark.parametrize("name", ["jaxlattice.fitting.verdict", "jaxlattice.fitting.engines",
                                  "jaxlattice.fitting.regularise"])
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result


# -- exact statuses of whole fits ---------------------------------------------------------------

X = np.linspace(-15.0, 15.0, 41)
K_ONLY = make_model("anisotropy", "continuum", nuisance=())


def _continuum_curve(k_ratio, rel_error):
    s = np.asarray(jc.anisotropic_floor_profile(X, 6.0, k_ratio, w=1.0))
    return data.make_curve(X, s, h=6.0, error=rel_error * s.max(), w=1.0)


@pytest.mark.parametrize("optimizer", ["trf", "lm", "lbfgs"])
def test_data_beyond_the_range_end_at_bound(optimizer):
    """Noise-free data of K2/K1 = 1e5, outside the range [1e-3, 1e3]: every engine ends on
    the upper bound and says at_bound, never converged."""
    res = _fit([_continuum_curve(1e5, 1e-3)], K_ONLY, optimizer=optimizer)
    assert res.status == "at_bound", res.message
    assert res.at_bound == ("log_k_ratio",)
    assert float(res.params["k_ratio"]) == pytest.approx(1e3, rel=1e-3)
    assert any("bound of its range" in q for q in res.quality)


@pytest.fixture(scope="module")
def pure_noise():
    rng = np.random.default_rng(0)
    x = np.linspace(-4.0, 4.0, 9)
    curves = [data.make_curve(x, rng.normal(0.0, 0.01, x.size), h=3**0.5, error=0.01)]
    tiny = {"lattice": {"width": 9, "layers": 2}, "solver": {"method": "linear"}}
    return curves, make_model("anisotropy", "lattice", scene=tiny, nuisance=("amplitude",))


def test_lm_on_pure_noise_says_at_bound_as_trf_does(pure_noise):
    """Pure noise (issue 26's benchmark case): K2/K1 runs to the top of its range. trf stops
    on the face; lm creeps towards it (983 after 200 steps: its map saturates) and said
    not_identifiable -- now at_bound, like trf."""
    curves, m = pure_noise
    lm = _fit(curves, m, optimizer="lm")
    trf = _fit(curves, m, optimizer="trf")
    assert trf.status == "at_bound" and trf.at_bound == ("log_k_ratio",)
    assert lm.status == "at_bound", lm.message
    assert lm.at_bound == ("log_k_ratio",)
    k = float(lm.params["k_ratio"])
    assert 900.0 < k < 1e3 * (1 - 1e-6)  # short of the face: the saturated map, not rtol
    u, b = float(lm.theta["log_k_ratio"]), np.log(1e3)
    z = np.log((u + b) / (b - u))  # lm's own coordinate: the logit of u's place in the box
    assert engines.saturated(np.array([z]))[0]


def test_lm_stopping_short_of_an_interior_optimum_near_a_face_is_not_at_bound():
    """Noise-free data of K2/K1 = 980, inside the range but on lm's saturated end of the
    map: lm stops short of 980, but its Gauss-Newton step ends inside the box: not
    at_bound."""
    res = _fit([_continuum_curve(980.0, 1e-5)], K_ONLY, optimizer="lm")
    assert res.at_bound == () and res.status != "at_bound", res.message
    assert float(res.params["k_ratio"]) == pytest.approx(980.0, rel=1e-3)


def test_data_that_determine_nothing_are_not_identifiable():
    """Exact data of K2/K1 = 2 with error bars ten times the peak: the fit sits at 2 (chi2
    ~ 0) but sigma(log K2/K1) is far above 1: not_identifiable, exactly."""
    res = _fit([_continuum_curve(2.0, 10.0)], K_ONLY, optimizer="trf")
    assert res.status == "not_identifiable", res.message
    assert res.at_bound == ()
    sig_log = float(res.uncertainty["k_ratio"]) / float(res.params["k_ratio"])
    assert sig_log > fv.RESOLVED_SIGMA
    assert any("not resolved" in q for q in res.quality)


@pytest.mark.parametrize("optimizer", ["trf", "lm"])
def test_two_steps_say_max_steps(optimizer):
    res = _fit([_continuum_curve(2.0, 1e-3)], K_ONLY, init_params(K_ONLY, k_ratio=20.0),
               optimizer=optimizer, max_steps=2, scan=False)
    assert res.status == "max_steps", res.message
    assert float(res.params["k_ratio"]) != pytest.approx(2.0, rel=1e-2)


def test_an_engine_that_cannot_move_says_stalled():
    """Adam with a rate of 1e-15 cannot improve the loss: it stops after ``patience``
    steps without progress, far from the optimum, before max_steps: stalled, exactly."""
    res = _fit([_continuum_curve(2.0, 1e-3)], K_ONLY, init_params(K_ONLY, k_ratio=20.0),
               optimizer="adam", learning_rate=1e-15, patience=3, scan=False)
    assert res.status == "stalled", res.message
    assert res.steps < 200 and float(res.params["k_ratio"]) == pytest.approx(20.0)
    assert res.scaled_gradient > fv.GTOL


# -- the headline failure ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def issue_case():
    """The issue's case, small: point values of a K2/K1 = 1.7 triangular lattice (an
    independent sparse solve, 1 % noise) with the amplitude and the shift fitted, from
    the scene's K2/K1 = 1."""
    curve = lattice_curve("point", 2, 21, 10, 7, k_ratio=1.7)
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 5},
                           "solver": {"method": "linear"}})
    m = make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude", "shift"))
    return [curve], m


_OVERSHOOT_RATE = 0.0123456  # a learning rate of its own: its compiled step is separate


def test_lbfgs_whose_loss_rises_is_not_converged(issue_case, monkeypatch):
    """An L-BFGS whose first steps overshoot (step 5 x the preconditioned gradient, a line
    search of one trial): the loss rises at once and never comes back below its start;
    the engine stops for lack of progress and hands back the start. The earlier patience
    rule called this converged; the start fails the first-order test, so: stalled."""
    curves, m = issue_case
    plain = FIT._optax_opt

    def overshooting(cfg):
        if cfg == ("lbfgs", _OVERSHOOT_RATE):
            return optax.lbfgs(learning_rate=5.0, linesearch=optax.scale_by_zoom_linesearch(
                max_linesearch_steps=1))
        return plain(cfg)

    monkeypatch.setattr(FIT, "_optax_opt", overshooting)
    try:
        res = _fit(curves, m, init_params(m, k_ratio=1.0), optimizer="lbfgs",
                   learning_rate=_OVERSHOOT_RATE, scan=False)
    finally:
        for step in FIT._OPTAX_STEP:  # no overshooting step left behind for other tests
            step.clear_cache()
    h = np.asarray(res.history)
    assert h[1] > 10 * h[0] and h[1:].min() > h[0]  # the loss rose and stayed above
    assert res.status == "stalled", res.message
    assert float(res.params["k_ratio"]) == pytest.approx(1.0)  # the start, handed back
    sg, _ = _first_order(res, curves)
    assert sg > fv.GTOL and res.scaled_gradient == pytest.approx(sg, rel=1e-6)


def test_lbfgs_converged_only_where_the_first_order_test_passes(issue_case):
    """The plain L-BFGS from the same start: converged, and the first-order test holds at
    its answer by a Jacobian made here; K2/K1 recovered."""
    curves, m = issue_case
    res = _fit(curves, m, init_params(m, k_ratio=1.0), optimizer="lbfgs", scan=False)
    sg, gn = _first_order(res, curves)
    assert res.status == "converged", res.message
    assert sg <= fv.GTOL and gn <= fv.XTOL
    k, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    assert abs(k - 1.7) < 3 * s and s < 0.2
    assert jnp.isfinite(res.loss) and float(res.loss) < float(res.history[0])
