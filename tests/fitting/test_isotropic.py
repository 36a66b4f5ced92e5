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
