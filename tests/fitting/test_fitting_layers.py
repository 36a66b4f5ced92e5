"""Fits recover known layer multipliers.

Continuum data come from ``continuum.layered_floor_profile`` with explicit top-first layers
(not through the fitting code); lattice data from the core solver with per-row
``layer_factors`` written out in the test. Noise: 1 % of each curve's peak. On a rigid floor
only ratios of the factors matter: the fit reports them with geometric mean 1, so the truth
is normalised the same way.
"""

import numpy as np
import pytest

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.fitting import data, fit, models

NOISE = 0.01
BASE = jc.triangular_moduli(1.0, 1.0)


def geo_normalised(f):
    f = np.asarray(f, float)
    return f / np.exp(np.mean(np.log(f)))


def layered_continuum_curves(bottom_top, hs, n, seed):
    rng = np.random.default_rng(seed)
    fb, ft = bottom_top
    out = []
    for h in hs:
        top = jc.Moduli(BASE.C11 * ft, BASE.C33 * ft, BASE.C13 * ft, BASE.C55 * ft)
        bot = jc.Moduli(BASE.C11 * fb, BASE.C33 * fb, BASE.C13 * fb, BASE.C55 * fb)
        x = np.linspace(-2.5 * h, 2.5 * h, n)
        p = np.asarray(jc.layered_floor_profile(x, [(h / 2, top), (h / 2, bot)], "rough",
                                                w=1.0))
        sd = NOISE * p.max()
        out.append(data.make_curve(x, p + rng.normal(0, sd, n), h=h, error=sd, w=1.0))
    return out


@pytest.fixture(scope="module")
def layered_data():
    return layered_continuum_curves((3.0, 1.0), (4.0, 6.0, 8.0), 81, seed=5)


def test_continuum_layers_recovered_within_10_percent(layered_data):
    true = geo_normalised([3.0, 1.0])          # bottom group 3x stiffer
    model = models.make_model("layers", "continuum", n_groups=2,
                              nuisance=("amplitude", "shift"))
    res = fit(layered_data, model, progress=False)
    f = np.asarray(res.params["layer_factors"])
    s = np.asarray(res.uncertainty["layer_factors"])
    print(f"continuum layers {f} +- {s} (true {true}), chi2/dof {res.chi2_dof:.3f}")
    assert res.status == "converged"
    assert np.isclose(np.prod(f), 1.0)                       # geometric mean 1
    assert np.all(np.abs(f / true - 1) < 0.10)
    assert np.all(np.abs(f - true) < 3 * s)
    assert abs(res.chi2_dof - 1) < 4 * np.sqrt(2 / res.dof)


def test_lattice_layers_recovered_within_10_percent():
    """Lattice rows 8 and 10 (21 wide): bonds of layer r (lower row r) in the lower group
    when their mid height (r + 1/2)/(rows - 1) < 1/2, factors 2.5 (lower) and 1 (upper)."""
    rng = np.random.default_rng(6)
    curves = []
    for rows in (8, 10):
        lf = [2.5 if (r + 0.5) / (rows - 1) < 0.5 else 1.0 for r in range(rows)]
        eq = jl.solve({"lattice": {"width": 21, "layers": rows},
                       "springs": {"layer_factors": lf}, "solver": {"method": "linear"}})
        x = np.linspace(-9.0, 9.0, 121)
        p = np.asarray(jl.floor_profile(eq, x, w=1.0))
        sd = NOISE * p.max()
        curves.append(data.make_curve(x, p + rng.normal(0, sd, x.size), h=eq.height,
                                      error=sd, w=1.0))
    tmpl = jl.load_scene({"lattice": {"width": 21, "layers": 8},
                          "solver": {"method": "linear"}})
    model = models.make_model("layers", "lattice", scene=tmpl, n_groups=2,
                              nuisance=("amplitude",))
    res = fit(curves, model, progress=False)
    true = geo_normalised([2.5, 1.0])
    f = np.asarray(res.params["layer_factors"])
    s = np.asarray(res.uncertainty["layer_factors"])
    print(f"lattice layers {f} +- {s} (true {true}), chi2/dof {res.chi2_dof:.3f}")
    assert res.status == "converged"
    assert np.all(np.abs(f / true - 1) < 0.10)
    assert np.all(np.abs(f - true) < 3 * s)
    np.testing.assert_array_equal(models.layer_groups(8, 2), [0, 0, 0, 1, 1, 1, 1, 1])


def test_smoothness_penalty_pulls_factors_together(layered_data):
    """A very large smoothness weight forces equal factors (a homogeneous slab); a tiny one
    leaves the fit free to see the stiff bottom. The weight is a traced argument: these fits
    reuse the compiled step of the test above."""
    kw = dict(n_groups=2, nuisance=("amplitude", "shift"))
    stiff = models.make_model("layers", "continuum", smoothness=1e8, **kw)
    free = models.make_model("layers", "continuum", smoothness=1e-6, **kw)
    r_s = fit(layered_data, stiff, progress=False)
    r_f = fit(layered_data, free, progress=False)
    fs, ff = np.asarray(r_s.params["layer_factors"]), np.asarray(r_f.params["layer_factors"])
    print(f"smooth {fs} loss {float(r_s.loss):.1f}; free {ff} chi2 {float(r_f.chi2):.1f}; "
          f"steps {r_s.steps}, {r_f.steps}; timing {dict(r_s.timing)}")
    assert r_s.converged and r_f.converged
    assert np.ptp(np.log(fs)) < 1e-3
    assert ff[0] > 1.5 * ff[1]                   # the free fit sees the stiff bottom
    assert float(r_s.chi2) > float(r_f.chi2)     # the penalty costs data fit
    # the penalty enters the loss: loss = chi2 + smoothness * sum(diff(log f)^2)
    pen = 1e8 * np.sum(np.diff(np.log(fs)) ** 2)
    assert np.isclose(float(r_s.loss), float(r_s.chi2) + pen, rtol=1e-6)


def test_layer_group_errors():
    with pytest.raises(ValueError, match="layer groups need at least"):
        models.layer_groups(4, 4)
    m = models.make_model("layers", "continuum", n_groups=2)
    with pytest.raises(ValueError, match="one value per group"):
        models.init_params(m, layer_factors=[1.0, 2.0, 3.0])
