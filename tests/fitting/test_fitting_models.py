"""Forward models of the fitting package against direct calls of the core and the continuum
module (no fitting): parameter transforms, nuisance parameters, lattice rescaling, 3D."""

import math
import warnings

import numpy as np
import pytest

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.fitting import data, models


def test_lattice_prediction_is_the_smeared_lattice_profile_with_nuisance():
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 6},
                           "solver": {"method": "linear"}})
    eq = jl.solve(scene, {"k_oblique": 1.7})
    x = np.linspace(-8, 8, 33)
    c = data.make_curve(x, np.zeros_like(x), h=eq.height, w=1.5)
    m = models.make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude", "shift"))
    th = models.init_params(m, k_ratio=1.7, amplitude=1.3, shift=0.4)
    ref = 1.3 * np.asarray(jl.floor_profile(eq, x - 0.4, w=1.5))
    np.testing.assert_allclose(models.predict(m, th, c), ref, rtol=1e-10, atol=1e-14)


def test_lattice_rescaled_to_a_non_lattice_height():
    """h not a lattice height: the nearest lattice (h_L) is used and the profile rescaled,
    sigma(x) = s sigma_L(x s), s = h_L / h (2D)."""
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 6},
                           "solver": {"method": "linear"}})
    eq = jl.solve(scene)
    h = 1.04 * eq.height
    x = np.linspace(-6, 6, 13)
    c = data.make_curve(x, np.zeros_like(x), h=h, w=1.0)
    m = models.make_model("anisotropy", "lattice", scene=scene, nuisance=())
    with pytest.warns(UserWarning, match="not a lattice height"):
        models.check_curves(m, [c])
    s = eq.height / h
    ref = s * np.asarray(jl.floor_profile(eq, x * s, w=1.0 * s))
    np.testing.assert_allclose(models.predict(m, models.init_params(m), c), ref, rtol=1e-10)
    sc, h_l = models.lattice_scene(m, c)
    assert sc.lattice.layers == 6 and math.isclose(h_l, eq.height)


def test_default_lattice_width_and_linear_solver():
    m = models.make_model("anisotropy", "lattice")
    c = data.make_curve([0.0], [0.0], h=10 * math.sqrt(3) / 2)   # 11 rows
    sc, h_l = models.lattice_scene(m, c)
    assert sc.lattice.layers == 11 and sc.lattice.width == 2 * math.ceil(4 * h_l) + 1
    assert sc.solver.method == "linear" and sc.boundary.floor == "rough"
    m2 = models.make_model("anisotropy", "lattice", scene="paper-fig1")   # lbfgs in the file
    assert models.lattice_scene(m2, c)[0].solver.method == "linear"


def test_continuum_prediction_with_offset_and_shift():
    x = np.linspace(-10, 10, 21)
    c = data.make_curve(x, np.zeros_like(x), h=5.0, w=0.8)
    m = models.make_model("anisotropy", "continuum",
                          nuisance=("amplitude", "thickness_offset", "shift"))
    th = models.init_params(m, k_ratio=2.2, amplitude=0.9, thickness_offset=0.3, shift=-0.2)
    ref = 0.9 * np.asarray(jc.anisotropic_floor_profile(x + 0.2, 5.3, 2.2, w=0.8))
    np.testing.assert_allclose(models.predict(m, th, c), ref, rtol=1e-10, atol=1e-14)
    fixed = models.make_model("anisotropy", "continuum", nuisance=(),
                              fixed={"thickness_offset": 0.27})
    th = models.init_params(fixed, k_ratio=2.2)
    assert set(th) == {"log_k_ratio"}
    ref = np.asarray(jc.anisotropic_floor_profile(x, 5.27, 2.2, w=0.8))
    np.testing.assert_allclose(models.predict(fixed, th, c), ref, rtol=1e-10, atol=1e-14)


def test_predict_many_batches_curves_of_different_lengths_and_bins():
    """Curves of one kind (w, bin, dim) but of different lengths go through one padded vmap;
    each still equals its own closed-form profile, and a binned curve beside a smoothed one
    of the same length keeps its bin average (the batch key includes the bin)."""
    m = models.make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
    th = models.init_params(m, k_ratio=1.6, amplitude=1.1, shift=0.3)
    xa, xb = np.linspace(-6, 6, 13), np.linspace(-11, 11, 45)
    curves = [data.make_curve(xa, np.zeros_like(xa), h=3.0, w=1.0),
              data.make_curve(xb, np.zeros_like(xb), h=7.5, w=1.0),
              data.make_curve(xa, np.zeros_like(xa), h=3.0, w=0.0, bin=1.0),
              data.make_curve(xa, np.zeros_like(xa), h=3.0, w=0.0)]
    got = models.predict_many(m, th, curves)
    assert [g.shape for g in got] == [(13,), (45,), (13,), (13,)]
    for c, g in zip(curves, got, strict=True):
        np.testing.assert_allclose(g, models.predict(m, th, c), rtol=1e-12, atol=1e-15)
    ref = [1.1 * np.asarray(jc.anisotropic_floor_profile(x - 0.3, h, 1.6, w=1.0))
           for x, h in ((xa, 3.0), (xb, 7.5))]
    np.testing.assert_allclose(got[0], ref[0], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-10, atol=1e-14)
    t, wq = np.polynomial.legendre.leggauss(8)  # the bin mean, written out
    X = (xa - 0.3)[:, None] + 0.5 * t[None, :]
    pts = np.asarray(jc.anisotropic_floor_profile(X.ravel(), 3.0, 1.6)).reshape(X.shape)
    np.testing.assert_allclose(got[2], 1.1 * (pts * 0.5 * wq).sum(-1), rtol=1e-10, atol=1e-14)
    assert np.max(np.abs(got[2] - got[3])) > 1e-4  # binned differs from the point values


def test_layer_factor_normalisation_and_compliant_floor():
    m = models.make_model("layers", "continuum", n_groups=3)
    th = models.init_params(m, layer_factors=[2.0, 4.0, 8.0])
    f = np.asarray(models.physical(m, th)["layer_factors"])
    np.testing.assert_allclose(f, np.array([2.0, 4.0, 8.0]) / 4.0)   # geometric mean 1
    assert th["log_factors"].shape == (2,)
    # the normalisation is harmless on a rigid floor: the profile depends on ratios only
    x = np.linspace(-6, 6, 13)
    c = data.make_curve(x, np.zeros_like(x), h=4.0, w=1.0)
    lay = jc.layers_from_factors(4.0, jc.triangular_moduli(1.0, 1.0), [2.0, 4.0, 8.0])
    np.testing.assert_allclose(models.predict(m, th, c),
                               jc.layered_floor_profile(x, lay, "rough", w=1.0), rtol=1e-9)
    sc = jl.load_scene({"lattice": {"width": 11, "layers": 6},
                        "boundary": {"floor": "compliant", "floor_stiffness": 2.0}})
    mc = models.make_model("layers", "lattice", scene=sc, n_groups=3)
    assert not mc.normalised
    thc = models.init_params(mc, layer_factors=[2.0, 4.0, 8.0])
    np.testing.assert_allclose(models.physical(mc, thc)["layer_factors"], [2.0, 4.0, 8.0])
    with pytest.raises(ValueError, match="continuum forward supports"):
        models.make_model("layers", "continuum", scene=sc)


def test_3d_continuum_layers_prediction():
    r = np.linspace(0.0, 8.0, 9)
    c = data.make_curve(r, np.zeros_like(r), h=4.0, w=1.0, dim=3)
    m = models.make_model("layers", "continuum", n_groups=2, nuisance=("amplitude",))
    th = models.init_params(m, layer_factors=[3.0, 1.0])
    lay = jc.layers_from_factors(4.0, jc.isotropic(nu=0.25), [3.0, 1.0])
    ref = jc.layered_floor_profile(r, lay, "rough", dim=3, w=1.0)
    np.testing.assert_allclose(models.predict(m, th, c), ref, rtol=1e-9)
    with pytest.raises(ValueError, match="shift is not defined"):
        models.check_curves(models.make_model("layers", "continuum", n_groups=2,
                                              nuisance=("amplitude", "shift")), [c])
    # without nuisance the data decide: no shift for 3D curves
    auto = models.make_model("layers", "continuum", n_groups=2)
    models.check_curves(auto, [c])
    assert models.resolve_nuisance(auto, [c]).nuisance == ("amplitude",)
    # 3D anisotropy: the hcp lattice's transversely isotropic slab
    ma = models.make_model("anisotropy", "continuum", nuisance=())
    models.check_curves(ma, [c])
    ref = jc.floor_profile(r, 4.0, jc.hcp_moduli(1.0, 2.0), "rough", dim=3, w=1.0)
    np.testing.assert_allclose(models.predict(ma, models.init_params(ma, k_ratio=2.0), c), ref,
                               rtol=1e-9)


def test_cubic_lattice_prediction_matches_core():
    sc = jl.load_scene({"lattice": {"kind": "cubic", "width": 7, "layers": 4},
                        "solver": {"method": "linear"}})
    eq = jl.solve(sc, {"k_diagonal": 1.5})
    r = np.linspace(0.0, 3.0, 7)
    c = data.make_curve(r, np.zeros_like(r), h=eq.height, w=1.0, dim=3)
    m = models.make_model("anisotropy", "lattice", scene=sc, nuisance=())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        models.check_curves(m, [c])
    ref = jl.floor_profile(eq, np.stack([r, np.zeros_like(r)], -1), w=1.0)
    np.testing.assert_allclose(models.predict(m, models.init_params(m, k_ratio=1.5), c), ref,
                               rtol=1e-10)


def test_nonlinear_scene_per_unit_force_and_unconverged_status():
    """Full (nonlinear) springs with a small load: the prediction is per unit force (the
    reactions divided by the load, 1e-3); an equilibrium that cannot converge in the allowed
    steps makes the fit stop with status 'nonfinite' (the NaN flag of floor_reaction_z)."""
    from jaxlattice.fitting import fit

    base = {"lattice": {"width": 11, "layers": 4}, "springs": {"linear": False},
            "load": {"force": 1e-3}}
    sc = jl.load_scene(base)
    eq = jl.solve(sc)
    x = np.linspace(-4, 4, 9)
    c = data.make_curve(x, np.zeros_like(x), h=eq.height, error=0.01, w=1.0)
    m = models.make_model("anisotropy", "lattice", scene=sc, nuisance=())
    ref = np.asarray(jl.floor_profile(eq, x, w=1.0)) / 1e-3
    np.testing.assert_allclose(models.predict(m, models.init_params(m), c), ref, rtol=1e-6)
    short = jl.load_scene({**base, "solver": {"max_steps": 1}})
    r = fit([c], models.make_model("anisotropy", "lattice", scene=short, nuisance=()),
            progress=False)
    assert r.status == "nonfinite" and "unconverged" in r.message
    assert float(r.params["k_ratio"]) == 1.0     # the start is returned
