"""Fits recover known anisotropy K2/K1 from synthetic curves.

Data are generated independently of the fitting code: lattice curves with the core solver
(``jl.solve`` + ``jl.floor_profile``), continuum curves with ``jaxlattice.continuum``; noise
is Gaussian with standard deviation 1 % of each curve's peak (seeded). The fits start from
K2/K1 = 1. Criteria: K2/K1 within 2 % and within 3 sigma of the truth, chi2/dof near 1, and
the Gauss-Newton sigma agrees with the scatter of fits over noise realisations.
"""

import numpy as np
import pytest

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.fitting import data, fit, models

NOISE = 0.01


def continuum_curves(k_ratio, hs, n, seed, noise=NOISE):
    rng = np.random.default_rng(seed)
    out = []
    for h in hs:
        x = np.linspace(-2.5 * h, 2.5 * h, n)
        p = np.asarray(jc.anisotropic_floor_profile(x, h, k_ratio, w=1.0))
        sd = noise * p.max()
        out.append(data.make_curve(x, p + rng.normal(0.0, sd, n), h=h, error=sd, w=1.0))
    return out


def lattice_curves(springs, rows_list, width, n, seed, noise=NOISE):
    rng = np.random.default_rng(seed)
    out = []
    for rows in rows_list:
        sc = jl.load_scene({"lattice": {"width": width, "layers": rows}, "springs": springs,
                            "solver": {"method": "linear"}})
        eq = jl.solve(sc)
        x = np.linspace(-(width // 2 - 1), width // 2 - 1, n)
        p = np.asarray(jl.floor_profile(eq, x, w=1.0))
        sd = noise * p.max()
        out.append(data.make_curve(x, p + rng.normal(0.0, sd, n), h=eq.height,
                                   error=NOISE * p.max(), w=1.0))
    return out


@pytest.fixture(scope="module")
def continuum_fit():
    curves = continuum_curves(2.5, (4.0, 6.0, 8.0), 161, seed=1)
    model = models.make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
    res = fit(curves, model, optimizer="lbfgs", max_steps=200, progress=False)
    return curves, model, res


def test_continuum_joint_fit_recovers_k_ratio(continuum_fit):
    curves, model, res = continuum_fit
    r, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    print(f"continuum K2/K1 = {r:.5f} +- {s:.5f} (true 2.5), chi2/dof {res.chi2_dof:.3f}, "
          f"{res.steps} steps")
    assert res.status == "converged"
    assert abs(r / 2.5 - 1) < 0.02
    assert abs(r - 2.5) < 3 * s
    assert s / 2.5 < 0.0067          # 2 % is > 3 sigma: the test can resolve the target
    assert abs(res.chi2_dof - 1) < 4 * np.sqrt(2 / res.dof)  # noise model = error bars
    assert abs(float(res.params["amplitude"]) - 1) < 3 * float(res.uncertainty["amplitude"])
    assert abs(float(res.params["shift"])) < 3 * float(res.uncertainty["shift"])
    # loss history: one value per engine iteration, ending at the optimum (the log scan
    # before the local solve already starts it close: no 10x drop is required any more)
    h = np.asarray(res.history)
    assert 1 <= h.size <= res.steps and h[0] >= h[-1]
    assert np.isclose(h.min(), float(res.loss), rtol=1e-9)
    # fixed nuisance parameter: at its value, zero uncertainty
    assert float(res.params["thickness_offset"]) == 0.0
    assert float(res.uncertainty["thickness_offset"]) == 0.0
    # residuals are (data - fit) / error and their squares sum to chi2
    chi2 = sum(float(np.sum(np.asarray(r_) ** 2)) for r_ in res.residuals)
    assert np.isclose(chi2, float(res.chi2), rtol=1e-9)
    r0 = (np.asarray(curves[0].stress) - np.asarray(res.predictions[0])) / curves[0].error
    np.testing.assert_allclose(res.residuals[0], r0, rtol=1e-12)


def test_gauss_newton_sigma_matches_scatter(continuum_fit):
    """sigma(K2/K1) from J^T J against the spread of fits over 12 noise realisations (same
    compiled step; an independent, Monte Carlo estimate)."""
    _, model, res = continuum_fit
    vals = []
    for seed in range(100, 112):
        r = fit(continuum_curves(2.5, (4.0, 6.0, 8.0), 161, seed=seed), model,
                progress=False)
        assert r.status == "converged"
        vals.append(float(r.params["k_ratio"]))
    sd = float(np.std(vals, ddof=1))
    s = float(res.uncertainty["k_ratio"])
    print(f"GN sigma {s:.5f}, Monte Carlo sd {sd:.5f} over {len(vals)} fits, mean "
          f"{np.mean(vals):.5f}")
    # the sd of 12 samples has a relative sampling error of ~21 %: allow a factor 1.7
    assert s / 1.7 < sd < s * 1.7
    assert abs(np.mean(vals) - 2.5) < 3 * s / np.sqrt(len(vals)) + 1e-3


def test_adam_reaches_the_lbfgs_optimum(continuum_fit):
    curves, model, res = continuum_fit
    r = fit(curves, model, optimizer="adam", learning_rate=0.05, max_steps=1500,
            progress=False)
    print(f"adam: K2/K1 = {float(r.params['k_ratio']):.5f} in {r.steps} steps ({r.status}); "
          f"lbfgs {float(res.params['k_ratio']):.5f} in {res.steps}")
    assert np.isfinite(float(r.loss))
    assert abs(float(r.params["k_ratio"]) - float(res.params["k_ratio"])) < 0.1 * float(
        res.uncertainty["k_ratio"])
    assert float(r.loss) < float(res.loss) + 0.01


def test_lattice_fit_recovers_k_ratio_from_lattice_data():
    """Lattice data (core solver, K2/K1 = 2.5, three thicknesses on a 21-wide lattice) fitted
    with the lattice forward (implicit gradients) from K2/K1 = 1."""
    curves = lattice_curves({"k_oblique": 2.5}, (5, 7, 9), 21, 121, seed=2)
    tmpl = jl.load_scene({"lattice": {"width": 21, "layers": 5},
                          "solver": {"method": "linear"}})
    model = models.make_model("anisotropy", "lattice", scene=tmpl,
                              nuisance=("amplitude", "shift"))
    res = fit(curves, model, params0=models.init_params(model, k_ratio=1.0, shift=0.3),
              progress=False)
    r, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    print(f"lattice K2/K1 = {r:.5f} +- {s:.5f} (true 2.5), chi2/dof {res.chi2_dof:.3f}, "
          f"{res.steps} steps, timing {dict(res.timing)}")
    assert res.status == "converged"
    assert abs(r / 2.5 - 1) < 0.02
    assert abs(r - 2.5) < 3 * s
    assert abs(res.chi2_dof - 1) < 4 * np.sqrt(2 / res.dof)
    assert abs(float(res.params["shift"])) < 3 * float(res.uncertainty["shift"])
    # the lattice of each curve is the template with the curve's number of rows
    for c in curves:
        sc, h_l = models.lattice_scene(model, c)
        assert sc.lattice.width == 21 and np.isclose(h_l, c.h)


def test_noise_free_lattice_fit_is_exact():
    """Noise-free lattice data: the lattice forward returns the true K2/K1 to 1e-6 (the
    optimiser and the implicit gradients are exact, not just within the noise)."""
    curves = lattice_curves({"k_oblique": 2.5}, (5, 7, 9), 21, 121, seed=3, noise=0.0)
    tmpl = jl.load_scene({"lattice": {"width": 21, "layers": 5},
                          "solver": {"method": "linear"}})
    # the same model and shapes as above: the compiled step is reused
    m_l = models.make_model("anisotropy", "lattice", scene=tmpl,
                            nuisance=("amplitude", "shift"))
    r_l = fit(curves, m_l, params0=models.init_params(m_l, k_ratio=1.0, shift=0.3),
              progress=False)
    p = r_l.params
    print(f"noise-free lattice fit K2/K1 = {float(p['k_ratio']):.9f}, amplitude "
          f"{float(p['amplitude']):.9f}, shift {float(p['shift']):.2e}")
    assert abs(float(p["k_ratio"]) - 2.5) < 1e-6 * 2.5
    assert abs(float(p["amplitude"]) - 1.0) < 1e-6
    assert abs(float(p["shift"])) < 1e-6
    assert float(r_l.chi2) < 1e-8


def test_bad_fit_arguments_raise():
    c = data.make_curve(np.linspace(-5, 5, 11), np.ones(11), h=3.0)
    m = models.make_model("anisotropy", "continuum")
    with pytest.raises(ValueError, match="optimizer"):
        fit([c], m, optimizer="sgd")
    with pytest.raises(ValueError, match="max_steps"):
        fit([c], m, max_steps=0)
    with pytest.raises(ValueError, match="params0"):
        fit([c], m, params0={"log_k_ratio": 0.0})
    with pytest.raises(ValueError, match="model must be one of"):
        models.make_model("elastic", "continuum")
    with pytest.raises(ValueError, match="forward must be one of"):
        models.make_model("anisotropy", "fem")
    with pytest.raises(ValueError, match="thickness_offset applies to the continuum"):
        models.make_model("anisotropy", "lattice", nuisance=("thickness_offset",))
    with pytest.raises(ValueError, match="unknown nuisance"):
        models.make_model("anisotropy", "continuum", nuisance=("scale",))
    with pytest.raises(ValueError, match="n_groups"):
        models.make_model("layers", "continuum", n_groups=0)
    with pytest.raises(ValueError, match="smoothness"):
        models.make_model("layers", "continuum", smoothness=-1.0)
