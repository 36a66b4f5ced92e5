"""Profile-likelihood intervals and the quadratic check (``fitting.profile``, issue 26),
against independent references: a brute-force profile (a grid over K2/K1, the amplitude
refitted by scipy at each point on the continuum profile itself), the loss evaluated by
``fitting.loss`` one Gauss-Newton sigma either side, and the Gauss-Newton sigma where the
likelihood is quadratic. Continuum forward, 2D, float64: seconds each."""

import argparse
import json
import math

import jax
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from matrix_data import continuum_curve
from scipy.optimize import least_squares

import jaxlattice.continuum as jc
from jaxlattice.app.fit_cli import run_fit
from jaxlattice.fitting import data, fit, loss, make_model
from jaxlattice.fitting.fit import profile_rise
from jaxlattice.fitting.profile import QUADRATIC_RTOL


def _curve(k_ratio, noise, h=4.0, n=21, seed=7):
    """One smoothed 2D continuum curve (w = 1 d) with noise ``noise`` x its peak."""
    x = np.linspace(-2.5 * h, 2.5 * h, n)
    s = np.asarray(jc.anisotropic_floor_profile(x, h, k_ratio, w=1.0))
    sd = noise * float(s.max())
    rng = np.random.default_rng(seed)
    return data.make_curve(x, s + rng.normal(0.0, sd, n), h=h, error=sd, w=1.0)


def _brute_profile(curve, ks):
    """chi2 minimised over the amplitude A (scipy least_squares on log A) at each K2/K1 of
    ``ks``: the model ``A * anisotropic_floor_profile(x, h, k, w)``, written out here."""
    x, y, e = (np.asarray(a, float) for a in (curve.x, curve.stress, curve.error))
    shape = jax.jit(lambda k: jc.anisotropic_floor_profile(x, curve.h, k, w=curve.w))
    out = []
    for k in ks:
        p = np.asarray(shape(k))
        r = least_squares(lambda la, p=p: (np.exp(la[0]) * p - y) / e, [0.0], xtol=1e-14,
                          ftol=1e-14, gtol=1e-14)
        out.append(float(r.fun @ r.fun))
    return np.asarray(out)


def _crossings(ks, chi2, level):
    """The K2/K1 where the gridded ``chi2`` crosses ``level`` below and above its minimum
    (linear interpolation in log k between grid points); None where it does not."""
    t = np.log(ks)
    i0 = int(np.argmin(chi2))
    out = []
    for idx in (range(i0, 0, -1), range(i0, len(ks) - 1)):
        hit = None
        for i in idx:
            j = i - 1 if idx.step == -1 else i + 1
            if (chi2[i] - level) * (chi2[j] - level) <= 0:
                u = (level - chi2[i]) / (chi2[j] - chi2[i])
                hit = math.exp(t[i] + u * (t[j] - t[i]))
                break
        out.append(hit)
    return out


def _model():
    return make_model("anisotropy", "continuum", nuisance=("amplitude",))


def test_profile_interval_equals_a_brute_force_profile():
    """K2/K1 = 0.3 from one noisy thin curve: an asymmetric likelihood (the check fires).
    The interval's ends equal the crossings of chi2_min + 1 of a brute-force profile to
    1e-3 relative; the uncertainty is the interval's half-width."""
    c = _curve(0.3, 0.02)
    res = fit([c], _model(), intervals="profile")
    assert res.status == "converged" and res.uncertainty_scaling == "none"
    lo, hi = np.asarray(res.interval["k_ratio"])
    k_hat = float(res.params["k_ratio"])
    ks = np.exp(np.linspace(math.log(k_hat) - 1.5, math.log(k_hat) + 1.2, 541))
    chi2 = _brute_profile(c, ks)
    assert chi2.min() == pytest.approx(float(res.chi2), abs=1e-6)  # the same minimum
    ref_lo, ref_hi = _crossings(ks, chi2, float(res.chi2) + 1.0)
    print(f"K2/K1 = {k_hat:.5f}: profile interval [{lo:.6f}, {hi:.6f}], brute force "
          f"[{ref_lo:.6f}, {ref_hi:.6f}]; Gauss-Newton check {res.quadratic_check}")
    assert lo == pytest.approx(ref_lo, rel=1e-3) and hi == pytest.approx(ref_hi, rel=1e-3)
    assert float(res.uncertainty["k_ratio"]) == pytest.approx(0.5 * (hi - lo), rel=1e-12)
    assert res.interval_method == ("k_ratio",) and res.interval_open == ()
    assert np.isnan(np.asarray(res.interval["amplitude"])).all()
    # the public profile: 1 at the interval's ends, and the brute force's rise inside
    rise = profile_rise(res, [c], "k_ratio", [lo, hi, 0.25, 0.4])
    ref = _brute_profile(c, [0.25, 0.4]) - float(res.chi2)
    assert rise[:2] == pytest.approx([1.0, 1.0], abs=2e-3)
    assert rise[2:] == pytest.approx(ref, rel=1e-4, abs=1e-6)


def test_auto_profiles_where_the_check_fires_and_says_so():
    """The same data with the default ``intervals="auto"``: the check fires (a loss rise
    at +-1 sigma, measured here by ``fitting.loss`` itself, far from 1), the interval is
    the profile's, and the message says so; a closed interval is no quality note."""
    c = _curve(0.3, 0.02)
    res = fit([c], _model())
    (name, minus, plus), = res.quadratic_check
    # the check's numbers, independently: the loss at theta_hat +- C[:, i] / sqrt(C[i, i])
    x, C = np.asarray(ravel_pytree(res.theta)[0]), np.asarray(res.covariance)
    unravel = ravel_pytree(res.theta)[1]
    i = res.names.index("log_k_ratio")
    d = C[:, i] / math.sqrt(C[i, i])
    ref = [float(loss(unravel(x + s * d), res.model, [c])) - float(res.loss) for s in (-1, 1)]
    assert (minus, plus) == pytest.approx(ref, rel=1e-9)
    assert name == "k_ratio" and max(abs(minus - 1), abs(plus - 1)) > QUADRATIC_RTOL
    assert res.interval_method == ("k_ratio",)
    assert "likelihood not quadratic in k_ratio" in res.message
    assert res.quality == () and res.good
    lo, hi = np.asarray(res.interval["k_ratio"])
    assert lo < float(res.params["k_ratio"]) < hi
    assert f"profile interval [{lo:.4g}, {hi:.4g}]" in res.summary()


def test_quadratic_case_check_silent_and_profile_equals_gauss_newton():
    """2D anisotropy, two smoothed curves, 1 % noise (the fit matrix's data): the check
    does not fire, no interval with "auto"; with "profile" the half-width is the
    Gauss-Newton sigma within 10 %."""
    curves = [continuum_curve("smoothed", 2, h, 31, 100 + i, k_ratio=2.0)
              for i, h in enumerate((4.0, 6.0))]
    m = make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
    auto = fit(curves, m)
    (_, minus, plus), = auto.quadratic_check
    print(f"rises {minus:.4f}, {plus:.4f}")
    assert abs(minus - 1) < QUADRATIC_RTOL and abs(plus - 1) < QUADRATIC_RTOL
    assert auto.interval_method == () and auto.status == "converged"
    assert all(np.isnan(np.asarray(v)).all() for v in auto.interval.values())
    prof = fit(curves, m, intervals="profile")
    lo, hi = np.asarray(prof.interval["k_ratio"])
    gn = float(auto.uncertainty["k_ratio"])
    print(f"K2/K1 {float(prof.params['k_ratio']):.4f}: half-width {0.5 * (hi - lo):.5f}, "
          f"Gauss-Newton sigma {gn:.5f}")
    assert 0.5 * (hi - lo) == pytest.approx(gn, rel=0.1)
    assert float(prof.uncertainty["k_ratio"]) == pytest.approx(0.5 * (hi - lo))
    none = fit(curves, m, intervals="none")
    assert none.interval_method == () and none.quadratic_check == auto.quadratic_check
    with pytest.raises(ValueError, match="intervals"):
        fit(curves, m, intervals="sometimes")


def test_open_end_is_the_bound_and_noted():
    """K2/K1 = 0.1 under 10 % noise: the profile stays within 1 of the minimum down to the
    range's bound (1e-3): that end is the bound, open, and the brute force agrees that the
    profile is below the threshold there; the upper end is the brute force's crossing."""
    c = _curve(0.1, 0.1, n=15)
    res = fit([c], _model(), intervals="profile")
    lo, hi = np.asarray(res.interval["k_ratio"])
    assert res.interval_open == (("k_ratio", "lo"),)
    assert lo == pytest.approx(1e-3, rel=1e-9)
    ks = np.exp(np.linspace(math.log(1e-3), math.log(2.0), 601))
    chi2 = _brute_profile(c, ks)
    level = float(res.loss) + 1.0
    assert chi2.min() == pytest.approx(float(res.loss), abs=1e-6)
    assert np.all(chi2[ks <= float(res.params["k_ratio"])] < level)  # no lower crossing
    assert hi == pytest.approx(_crossings(ks, chi2, level)[1], rel=1e-3)
    if res.status == "converged":  # an end on the range is a quality note
        assert any("not bounded by the data below" in q for q in res.quality)


def _args(**kw):
    base = dict(data=None, scene=None, model="anisotropy", forward="continuum", out=None,
                optimizer="trf", n_layers=4, smoothness=0.0, max_steps=200,
                nuisance="amplitude")
    base.update(kw)
    return argparse.Namespace(**base)


def test_cli_fit_json_has_the_intervals(tmp_path, capsys):
    """``jaxlattice fit`` on the non-quadratic curve: fit.json's ``interval`` has the keys
    of ``params`` (``[lo, hi]`` for K2/K1, as ``fit`` gives it; null for the others), the
    check's rises and the profiled names; the terminal shows the interval; exit 0."""
    c = _curve(0.3, 0.02)
    path = tmp_path / "curve.csv"
    data.write_curves(path, [c], source="synthetic: test_profile_intervals K2/K1 = 0.3")
    rc = run_fit(_args(data=str(path), out=str(tmp_path / "out")))
    text = capsys.readouterr().out
    js = json.loads((tmp_path / "out" / "fit.json").read_text())
    ref = fit(data.load_curves(path), _model())
    assert rc == 0 and js["verdict"] == "good"
    assert set(js["interval"]) == set(js["params"])
    assert js["interval"]["k_ratio"] == pytest.approx(np.asarray(ref.interval["k_ratio"]),
                                                      rel=1e-9)
    assert js["interval"]["amplitude"] is None and js["interval"]["shift"] is None
    assert js["interval_method"] == ["k_ratio"] and js["interval_open"] == []
    assert js["quadratic_check"]["k_ratio"] == pytest.approx(list(ref.quadratic_check[0][1:]))
    lo, hi = js["interval"]["k_ratio"]
    assert js["uncertainty"]["k_ratio"] == pytest.approx(0.5 * (hi - lo))
    assert f"(profile interval [{lo:.4g}, {hi:.4g}])" in text
    assert "likelihood not quadratic in k_ratio" in js["message"]


def test_shape_intervals_open_end_note_and_lower_minimum():
    """``profile.shape_intervals`` on residuals written out here (one coordinate phi = log
    K2/K1): r = 5 phi below 0, 0.9 tanh(5 phi) above -- a loss that never reaches 1 above
    the minimum: the check fires, the upper end is the bound, open, and a converged fit
    gets the note. Two coordinates, the second started 2 from its minimum: a profile refit
    finds the lower loss, and says so."""
    from jaxlattice.fitting import profile as fp

    m = _model()
    lo, hi = np.array([math.log(1e-3)]), np.array([math.log(1e3)])

    def rj(x):
        p = float(x[0])
        r = 5.0 * p if p < 0 else 0.9 * math.tanh(5.0 * p)
        d = 5.0 if p < 0 else 4.5 / math.cosh(5.0 * p) ** 2
        return np.array([r]), np.array([[d]])

    x, C = np.zeros(1), np.array([[1 / 4.5**2]])
    phys = {"k_ratio": np.asarray(1.0)}
    out = fp.shape_intervals(m, rj, x, C, np.eye(1), [True], lo, hi, phys,
                             {"k_ratio": np.asarray(0.2)}, {"k_ratio": np.full(2, np.nan)},
                             scale=1.0, loss_min=0.0, status="converged")
    assert out["lower"] is None
    (_, minus, plus), = out["check"]
    assert minus == pytest.approx((5 / 4.5) ** 2) and plus == pytest.approx(
        0.81 * math.tanh(5 / 4.5) ** 2)
    assert out["method"] == ("k_ratio",) and out["open"] == (("k_ratio", "hi"),)
    k_lo, k_hi = out["interval"]["k_ratio"]
    assert k_lo == pytest.approx(math.exp(-0.2), rel=1e-4) and k_hi == pytest.approx(1e3)
    assert float(out["sig"]["k_ratio"]) == pytest.approx(0.5 * (1e3 - math.exp(-0.2)))
    assert any("not bounded by the data above" in n for n in out["notes"])
    assert "(open above: the bound of the range)" in out["message"]

    def rj2(x):  # phi = x[0]; the second coordinate's minimum is at 1
        return np.array([3.0 * x[0], x[1] - 1.0]), np.diag([3.0, 1.0])

    lo2, hi2 = np.full(2, -5.0), np.full(2, 5.0)
    out = fp.shape_intervals(m, rj2, np.array([0.0, 3.0]), np.diag([1 / 9, 1.0]),
                             np.array([[1.0, 0.0]]), [True], lo2, hi2, phys,
                             {"k_ratio": np.asarray(0.2)}, {"k_ratio": np.full(2, np.nan)},
                             scale=1.0, loss_min=4.0, status="converged", intervals="profile")
    assert any(n.startswith("a lower minimum") for n in out["notes"])
    # the lower point itself, for the fit's restart: the lowest profile point, the first
    # profile steps at phi = -+1/3 (one sigma) with the second coordinate refitted to its
    # minimum 1, the loss 1 there against the start's 4; none in the first case
    np.testing.assert_allclose(np.abs(out["lower"]), [1 / 3, 1.0], rtol=1e-6)


def test_a_fit_ended_in_a_local_minimum_restarts_from_the_lower_point_its_profile_found():
    """The 2D DEM disordered statistics (shipped), the continuum anisotropy model with
    amplitude and shift, started at K2/K1 = 0.002 without the scan: the local solve ends on
    the bound K2/K1 = 0.001, a local minimum; the profile of log K2/K1 (its check fires
    there) passes into the basin of K2/K1 ~ 2 and finds a lower loss; the fit restarts from
    that point and ends converged there, with a loss below that of the same fit without
    intervals (which cannot restart: it stays on the bound, at_bound), and no lower-minimum
    note is left. Then the heights below 10 d, with the scan: restarted from the other
    basin that the profile scanned over the whole range finds."""
    import warnings

    from jaxlattice.fitting import init_params

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the headers' provenance keys the parser reports
        curves = data.load_curves("dem/stats/disordered")
        m = make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
        start = init_params(m, k_ratio=0.002)
        stuck = fit(curves, m, start, scan=False, bootstrap=0, intervals="none")
        res = fit(curves, m, start, scan=False, bootstrap=0)
    assert stuck.status == "at_bound" and stuck.restarts == 0
    assert float(stuck.params["k_ratio"]) == pytest.approx(1e-3, rel=1e-6)
    assert res.restarts == 1 and res.status == "converged", res.message
    assert float(res.params["k_ratio"]) > 1.0
    assert float(res.loss) < float(stuck.loss) - 10.0
    assert f"loss {float(stuck.loss):.6g} -> {float(res.loss):.6g}" in res.message
    assert not any(q.startswith("a lower minimum") for q in res.quality)
    assert res.steps > stuck.steps
    assert "from a lower point a profile refit found" in res.message
    # the three heights below 10 d with the scan: it picks the basin at the bound, whose
    # profile interval stays next to it (no lower point); the profile scanned over the
    # range of log K2/K1 finds the other basin, and the restart from it ends at the
    # minimum a start inside it reaches
    low = [c for c in curves if c.h < 10.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scanned = fit(low, m, bootstrap=0)
        inside = fit(low, m, init_params(m, k_ratio=1.0), scan=False, bootstrap=0)
    assert inside.status == "converged" and inside.restarts == 0
    assert scanned.status == "converged" and scanned.restarts == 1, scanned.message
    assert "from another basin of its profile over the range" in scanned.message
    assert float(scanned.params["k_ratio"]) == pytest.approx(float(inside.params["k_ratio"]),
                                                             rel=1e-5)
    assert float(scanned.loss) == pytest.approx(float(inside.loss), rel=1e-9)


def test_profile_module_examples():
    import doctest

    from jaxlattice.fitting import profile as fp

    result = doctest.testmod(fp, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result
