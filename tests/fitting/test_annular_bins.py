"""3D binned curves: annuli of width b around each radius (from 0 for r < b/2), force per
annulus area. The bins' areas are exact, a uniform force density integrates to the total
force, and the lattice forward model's binned prediction at the truth is the independent
binning of an independent cubic lattice solve (tests/fitting/matrix_data.py)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from matrix_data import BIN, lattice_curve, lattice_reactions

from jaxlattice.fitting import _interp, init_params, make_model, predict


def test_annulus_areas_are_exact_and_a_uniform_density_integrates_to_the_total():
    b = 2.0
    r = np.arange(0.0, 10.0, b) + b / 2  # bins tiling the disk of radius 10
    r1, r2 = (np.asarray(a) for a in _interp.annuli(r, b))
    np.testing.assert_allclose(np.pi * (r2**2 - r1**2), np.pi * ((r + b / 2) ** 2 -
                                                                np.maximum(r - b / 2, 0) ** 2))
    assert float(np.sum(np.pi * (r2**2 - r1**2))) == pytest.approx(np.pi * 100.0)
    # a unit force per unit area on a fine grid of floor sites: every bin holds 1
    g = np.arange(-10.0, 10.0, 0.02) + 0.01
    X, Y = np.meshgrid(g, g)
    xy = np.stack([X.ravel(), Y.ravel()], 1)
    R = np.full(len(xy), 0.02**2)
    means = np.asarray(_interp.annulus_means(r, xy, R, b))
    np.testing.assert_allclose(means, 1.0, rtol=2e-3)
    inside = np.hypot(xy[:, 0], xy[:, 1]) < 10.0
    assert float(np.sum(means * np.pi * (r2**2 - r1**2))) == pytest.approx(R[inside].sum(),
                                                                           rel=2e-3)
    # the continuum's area-weighted mean of a constant and of p(q) = q
    one = _interp.annulus_average(lambda q: jnp.ones_like(q), r, b)
    np.testing.assert_allclose(np.asarray(one), 1.0, rtol=1e-14)
    lin = _interp.annulus_average(lambda q: q, r, b)
    exact = (2.0 / 3.0) * (r2**3 - r1**3) / (r2**2 - r1**2)
    np.testing.assert_allclose(np.asarray(lin), exact, rtol=1e-12)


def test_lattice_binned_3d_prediction_is_the_independent_binning():
    import jaxlattice as jl

    width, layers, k = 9, 5, 1.5
    curve = lattice_curve("binned", 3, width, layers, seed=0, k_ratio=k)
    pos, R = lattice_reactions(3, width, layers, k_ratio=k)
    rho = np.hypot(pos[:, 0], pos[:, 1])
    r1, r2 = np.maximum(curve.x - BIN / 2, 0.0), curve.x + BIN / 2
    ref = np.array([R[(rho >= a) & (rho < b)].sum() / (math.pi * (b * b - a * a))
                    for a, b in zip(r1, r2, strict=True)])
    scene = jl.load_scene({"lattice": {"kind": "cubic", "width": width, "layers": 5},
                           "solver": {"method": "linear"}})
    model = make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude",))
    got = np.asarray(predict(model, init_params(model, k_ratio=k), curve))
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
