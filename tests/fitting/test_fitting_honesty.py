"""Fits tell the truth about model error: the exact model fits exact (point-value) data to
chi2/dof ~ 1 and recovers its parameter; pure noise and a model that cannot describe the
data are flagged (FitQualityWarning, result.quality) with uncertainties that are not
meaningless."""

import warnings

import numpy as np
import pytest
from problems import _fixed, _point_load, reference_linear_response

import jaxlattice as jl
from jaxlattice.fitting import FitQualityWarning, data, fit, models
from jaxlattice.network import OBLIQUE


def _point_value_curve(k_ratio, width=41, layers=20, noise=0.01, seed=7):
    """Raw floor reactions of a triangular lattice (an independent sparse solve, not the
    library's), per site spacing d, with Gaussian noise of ``noise`` x the peak: point values
    (w = 0), as a simulation measures them."""
    lat = jl.triangular(width, layers)
    k = np.where(lat.family == OBLIQUE, k_ratio, 1.0)
    _, R = reference_linear_response(lat, k, _fixed(lat), _point_load(lat))
    floor = lat.row == 0
    x = lat.positions[floor, 0] - lat.positions[lat.load_index, 0]
    s = R[floor, 1]  # reaction per site spacing d = 1
    sd = noise * s.max()
    rng = np.random.default_rng(seed)
    return data.make_curve(x, s + rng.normal(0.0, sd, len(s)), h=lat.height, error=sd, w=0.0)


def test_lattice_forward_fits_point_values_exactly():
    curve = _point_value_curve(1.7)
    scene = jl.load_scene({"lattice": {"width": 41, "layers": 20}})
    model = models.make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude",))
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)  # a good fit raises none
        res = fit([curve], model, progress=False)
    r, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    assert res.status == "converged" and res.good and res.quality == ()
    assert abs(r - 1.7) < 3 * s and s < 0.05
    assert abs(res.chi2_dof - 1) < 4 * np.sqrt(2 / res.dof)
    assert res.uncertainty_scaling == "none"


def test_smoothed_lattice_against_point_values_is_flagged():
    """The earlier default (the lattice's reactions smeared with w = 1 d against point
    values): biased, chi2/dof far above 1 -- now flagged, its uncertainty scaled."""
    curve = _point_value_curve(1.7)
    scene = jl.load_scene({"lattice": {"width": 41, "layers": 20}})
    model = models.make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude",),
                              lattice_w=1.0)
    with pytest.warns(FitQualityWarning, match="chi2/dof"):
        res = fit([curve], model, progress=False)
    assert not res.good and res.uncertainty_scaling == "sqrt(chi2/dof)"
    assert res.chi2_dof > 3


def test_pure_noise_is_flagged():
    x = np.linspace(-12.0, 12.0, 41)
    rng = np.random.default_rng(0)
    curve = data.make_curve(x, rng.normal(0.0, 1.0, 41), h=6.0, error=0.01, w=1.0)
    model = models.make_model("anisotropy", "continuum")
    with pytest.warns(FitQualityWarning):
        res = fit([curve], model, progress=False)
    assert not res.good and len(res.quality) >= 1
    s = np.asarray(res.uncertainty["k_ratio"], float)
    assert np.isnan(s) or s > 1e-3 * float(res.params["k_ratio"])  # not a meaningless 1e-19
    assert "WARNING" in res.summary()


def test_continuum_forward_on_lattice_data_is_flagged_or_within_scaled_errors():
    """Lattice-made data (K2/K1 = 2.2, 1 % noise) fitted with the continuum forward: the
    continuum describes the shape (chi2/dof ~ 1) with a biased K2/K1 (~2.44, 11 sigma off).
    The fit says so: the lattice with the fitted K2/K1 differs from the continuum by more
    than the noise ("model error")."""
    curves = data.load_curves("synthetic_wide")
    model = models.make_model("anisotropy", "continuum")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fit(curves, model, progress=False)
    r, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    flagged = [str(w.message) for w in caught if issubclass(w.category, FitQualityWarning)]
    assert not res.good and any("model error" in q for q in res.quality)
    assert any("forward = 'lattice'" in m for m in flagged)
    assert abs(r - 2.2) > 4 * s  # the bias the warning is about


def test_too_few_points_refused():
    x = np.array([0.0])
    curve = data.make_curve(x, np.array([0.1]), h=6.0, error=0.01, w=1.0)
    with pytest.raises(ValueError, match="more points than parameters"):
        fit([curve], models.make_model("anisotropy", "continuum"), progress=False)


def test_overestimated_errors_are_flagged():
    """Error bars ten times the noise: chi2/dof ~ 0.01, said (the uncertainties are too
    large), so the fit is not called good."""
    import jaxlattice.continuum as jc

    x = np.linspace(-12.0, 12.0, 41)
    p = np.asarray(jc.anisotropic_floor_profile(x, 6.0, 2.0, w=1.0))
    rng = np.random.default_rng(9)
    c = data.make_curve(x, p + rng.normal(0, 0.01 * p.max(), x.size), h=6.0,
                        error=0.1 * p.max(), w=1.0)
    with pytest.warns(FitQualityWarning, match="far below 1"):
        res = fit([c], models.make_model("anisotropy", "continuum"))
    assert res.chi2_dof < 0.1 and not res.good


def test_one_layer_group_fits_only_the_nuisances():
    """One group on a rigid floor: the profile does not depend on the factor, so it is not
    a fitted parameter (geometric mean 1), and the homogeneous slab converges."""
    import jaxlattice.continuum as jc

    x = np.linspace(-10.0, 10.0, 41)
    p = np.asarray(jc.floor_profile(x, 4.0, jc.triangular_moduli(1.0, 1.0), "rough", w=1.0))
    rng = np.random.default_rng(2)
    c = data.make_curve(x, 1.3 * p + rng.normal(0, 0.01 * p.max(), x.size), h=4.0,
                        error=0.01 * p.max(), w=1.0)
    res = fit([c], models.make_model("layers", "continuum", n_groups=1))
    assert res.status == "converged" and res.names == ("log_amplitude", "shift")
    assert float(res.params["layer_factors"][0]) == 1.0
    assert abs(float(res.params["amplitude"]) - 1.3) < 3 * float(res.uncertainty["amplitude"])
    assert "(fixed)" in res.summary().splitlines()[0]
