"""The isotropic model: the Poisson ratio of a continuum slab on a rough floor, 2D and 3D,
recovered from noisy curves of the closed-form slab (data made here with a known nu), its
range, its refusals, and through the command line on a 3D radial curve."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice.continuum as jc
from jaxlattice.app.cli import main
from jaxlattice.fitting import bounds, data, fit, models


def _curves(nu, dim, seed, noise=0.01):
    rng = np.random.default_rng(seed)
    out = []
    for h in (4.0, 8.0):
        x = np.linspace(0.0 if dim == 3 else -2.5 * h, 2.5 * h, 41)
        y = np.asarray(jc.floor_profile(jnp.asarray(x), h, jc.isotropic(nu=nu), "rough",
                                        dim=dim, w=1.0))
        err = (noise * np.abs(y).max() if noise else 1e-4) * np.ones_like(y)
        y = y + (err * rng.standard_normal(len(x)) if noise else 0.0)
        out.append(data.make_curve(x, y, h=h, w=1.0, error=err, dim=dim))
    return out


@pytest.mark.parametrize("dim, nu", [(2, 0.1), (3, 0.1), (3, 0.4)])
def test_recovers_the_poisson_ratio(dim, nu):
    curves = _curves(nu, dim, seed=dim)
    m = models.make_model("isotropic", "continuum", nuisance=models.default_nuisance(curves))
    r = fit(curves, m, progress=False)
    assert r.status == "converged"
    s = float(r.uncertainty["nu"])
    assert 0 < s < 0.1
    assert abs(float(r.params["nu"]) - nu) < 3 * s
    assert 0.3 < r.chi2_dof < 2.0


def test_noise_free_is_exact():
    curves = _curves(-0.3, 2, seed=0, noise=0.0)
    m = models.make_model("isotropic", "continuum", nuisance=())
    r = fit(curves, m, progress=False)
    assert abs(float(r.params["nu"]) + 0.3) < 1e-6


def test_range_and_refusals():
    m = models.make_model("isotropic", "continuum", nuisance=())
    lo, hi = bounds.theta_bounds(m, ())
    assert (float(lo["nu"]), float(hi["nu"])) == bounds.RANGES["nu"]
    with pytest.raises(ValueError, match="continuum"):
        models.make_model("isotropic", "lattice")
    with pytest.raises(ValueError, match="-1 < nu < 1/2"):
        models.init_params(m, nu=0.5)
    with pytest.raises(ValueError, match="layers model only"):
        models.make_model("isotropic", "continuum", n_groups=3)


def test_cli_fits_nu_on_a_3d_radial_curve(tmp_path):
    path = data.write_curves(tmp_path / "r.csv", _curves(0.2, 3, seed=5),
                             source="synthetic: isotropic 3D slab, nu = 0.2")
    out = tmp_path / "out"
    assert main(["fit", str(path), "--model", "isotropic", "--out", str(out)]) == 0
    js = json.loads((out / "fit.json").read_text())
    assert js["status"] == "converged"
    assert abs(js["params"]["nu"] - 0.2) < 3 * js["uncertainty"]["nu"]


def test_hcp_moduli_are_the_born_sums_of_the_hcp_lattice():
    """The closed form against born_moduli of the hcp bonds (6 per particle: 3 in the
    layer, 3 to the layer above), and transversely isotropic: C11 = C22, C66 = (C11 -
    C12) / 2, no coupling between the axes."""
    k1, k2 = 1.3, 0.7
    a = np.deg2rad([0.0, 60.0, 120.0])
    inplane = np.stack([np.cos(a), np.sin(a), np.zeros(3)], 1)
    b = np.deg2rad([30.0, 150.0, 270.0])
    up = np.stack([np.cos(b) / np.sqrt(3), np.sin(b) / np.sqrt(3), np.full(3, np.sqrt(2 / 3))],
                  1)
    C = np.asarray(jc.born_moduli(np.vstack([inplane, up]), np.r_[np.full(3, k1),
                                                                    np.full(3, k2)],
                                  1 / np.sqrt(2)))
    m = jc.hcp_moduli(k1, k2)
    assert np.allclose([C[0, 0, 0, 0], C[2, 2, 2, 2], C[0, 0, 2, 2], C[0, 2, 0, 2]],
                       [m.C11, m.C33, m.C13, m.C55], atol=1e-12)
    assert np.isclose(C[1, 1, 1, 1], C[0, 0, 0, 0])
    assert np.isclose(C[0, 1, 0, 1], 0.5 * (C[0, 0, 0, 0] - C[0, 0, 1, 1]))
    assert np.isclose(C[0, 0, 0, 2], 0.0, atol=1e-12)


def test_3d_anisotropy_recovers_the_hcp_ratio():
    rng = np.random.default_rng(9)
    curves = []
    for h in (4.0, 8.0):
        x = np.linspace(0.0, 2.5 * h, 41)
        y = np.asarray(jc.floor_profile(jnp.asarray(x), h, jc.hcp_moduli(1.0, 0.5), "rough",
                                        dim=3, w=1.0))
        err = 0.01 * np.abs(y).max() * np.ones_like(y)
        curves.append(data.make_curve(x, y + err * rng.standard_normal(len(x)), h=h, w=1.0,
                                      error=err, dim=3))
    m = models.make_model("anisotropy", "continuum", nuisance=("amplitude",))
    r = fit(curves, m, progress=False)
    assert r.status == "converged"
    s = float(r.uncertainty["k_ratio"])
    assert abs(float(r.params["k_ratio"]) - 0.5) < 3 * s and s < 0.2
