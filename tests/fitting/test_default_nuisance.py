"""The nuisance defaults follow the data kind in Python as on the command line (issue 26's
headline failure was the shift on point values): ``make_model`` without ``nuisance``
leaves them to the data, and ``fit`` applies ``models.default_nuisance`` -- the one rule,
the same function ``jaxlattice fit`` calls."""

import warnings

import numpy as np
import pytest
from matrix_data import continuum_curve, lattice_curve

import jaxlattice as jl
from jaxlattice.app import fit_cli
from jaxlattice.fitting import data, fit, init_params, make_model, models


def _fit(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit(*args, **kwargs)


SCENE = jl.load_scene({"lattice": {"width": 21, "layers": 5}, "solver": {"method": "linear"}})


@pytest.fixture(scope="module")
def point_curve():
    """Floor reactions per site of a K2/K1 = 1.7 lattice, 21 x 10 (an independent sparse
    solve, 1 % noise): point values, w = 0."""
    return lattice_curve("point", 2, 21, 10, 7, k_ratio=1.7)


def test_point_values_fitted_with_defaults_get_the_amplitude_only(point_curve):
    m = make_model("anisotropy", "lattice", scene=SCENE)  # no nuisance: the data decide
    assert m.auto_nuisance and point_curve.kind == "point"
    res = _fit([point_curve], m)
    assert res.model.nuisance == ("amplitude",) and not res.model.auto_nuisance
    assert "shift" not in res.names and set(res.names) == {"log_amplitude", "log_k_ratio"}
    assert float(res.params["shift"]) == 0.0 and float(res.uncertainty["shift"]) == 0.0
    k, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    assert res.status == "converged", res.message
    assert abs(k - 1.7) < 2 * s and s < 0.2
    assert 0.5 <= res.chi2_dof <= 2.0
    # the model as made predicts the fit from the fit's theta (the shift at its fixed 0)
    np.testing.assert_allclose(models.predict(m, res.theta, point_curve), res.predictions[0],
                               rtol=1e-10, atol=1e-14)
    # the same fit as with the rule spelled out
    explicit = _fit([point_curve], make_model("anisotropy", "lattice", scene=SCENE,
                                              nuisance=models.default_nuisance([point_curve])))
    assert explicit.model == res.model
    assert float(explicit.params["k_ratio"]) == pytest.approx(k, rel=1e-10)


def test_a_start_made_for_the_unresolved_model_is_accepted(point_curve):
    """``init_params`` of the model as made carries a shift; point values fit none: the
    start is restricted to the fitted keys."""
    m = make_model("anisotropy", "lattice", scene=SCENE)
    th0 = init_params(m, k_ratio=0.5)
    assert "shift" in th0
    res = _fit([point_curve], m, th0, scan=False)
    assert res.status == "converged" and "shift" not in res.theta
    assert float(res.params["k_ratio"]) == pytest.approx(1.7, rel=0.1)


def test_one_rule_for_every_data_kind():
    """Smoothed 2D: amplitude and shift; point values, binned and 3D: the amplitude;
    a fixed amplitude is not fitted; given nuisances are kept as given."""
    x = np.linspace(-4.0, 4.0, 9)
    kinds = {"smoothed": data.make_curve(x, np.ones(9), h=4.0, w=1.0),
             "point": data.make_curve(x, np.ones(9), h=4.0),
             "binned": data.make_curve(x, np.ones(9), h=4.0, bin=1.0),
             "3D": data.make_curve(np.abs(x), np.ones(9), h=4.0, w=1.0, dim=3)}
    expect = {"smoothed": ("amplitude", "shift"), "point": ("amplitude",),
              "binned": ("amplitude",), "3D": ("amplitude",)}
    m = make_model("anisotropy", "continuum")
    for kind, c in kinds.items():
        assert models.default_nuisance([c]) == expect[kind], kind
        assert models.resolve_nuisance(m, [c]).nuisance == expect[kind], kind
    assert models.resolve_nuisance(m, list(kinds.values())).nuisance == ("amplitude",)
    fixed = make_model("anisotropy", "continuum", fixed={"amplitude": 2.0})
    assert fixed.nuisance == ("shift",)
    assert models.resolve_nuisance(fixed, [kinds["point"]]).nuisance == ()
    given = make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
    assert not given.auto_nuisance
    assert models.resolve_nuisance(given, [kinds["point"]]) is given


def test_fit_and_the_cli_use_the_same_function(monkeypatch):
    """One definition: the command line calls ``models.default_nuisance`` and so does
    ``fit`` (through ``resolve_nuisance``): replacing it changes both."""
    assert fit_cli.fm.default_nuisance is models.default_nuisance
    c = continuum_curve("smoothed", 2, 4.0, 21, 1, k_ratio=2.0)
    monkeypatch.setattr(models, "default_nuisance", lambda curves=(): ())
    res = _fit([c], make_model("anisotropy", "continuum"))
    assert res.model.nuisance == () and res.names == ("log_k_ratio",)
    assert fit_cli.fm.default_nuisance([c]) == ()


def test_3d_curves_fit_with_the_defaults():
    """3D curves of the radius with ``make_model`` defaults: no shift to drop by hand."""
    c = continuum_curve("smoothed", 3, 4.0, 15, 2, factors=[2.0, 0.5])
    res = _fit([c], make_model("layers", "continuum", n_groups=2))
    assert res.model.nuisance == ("amplitude",)
    assert res.status == "converged", res.message
    f = np.asarray(res.params["layer_factors"])
    assert f[0] > f[1]  # the stiffer bottom group found
