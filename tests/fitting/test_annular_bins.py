"""3D binned curves: annuli of width b around each radius (from 0 for r < b/2), force per
annulus area. The bins' areas are exact, a uniform force density integrates to the total
force, and the lattice forward model's binned prediction at the truth is the independent
binning of an independent cubic lattice solve (tests/fitting/matrix_data.py): by default
each site's reaction spread over its floor cell by exact areas, equal to the hard binning
averaged over load positions in a cell; with ``lattice_bins="sites"`` the hard binning."""

import math

import numpy as np
import pytest
from matrix_data import BIN, hard_annuli, lattice_curve, lattice_reactions, offset_averaged_annuli

from jaxlattice.fields import annuli
from jaxlattice.fitting import _interp, init_params, make_model, predict


def test_annulus_areas_are_exact_and_a_uniform_density_integrates_to_the_total():
    b = 2.0
    r = np.arange(0.0, 10.0, b) + b / 2  # bins tiling the disk of radius 10
    r1, r2 = (np.asarray(a) for a in annuli(r, b))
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


def _binned(lattice_bins, width=9, layers=5, k=1.5):
    """(the curve's radii, the independent floor sites and reactions, the forward's
    prediction with ``lattice_bins``) for binned 3D data of a cubic lattice with K2/K1 = k."""
    import jaxlattice as jl

    curve = lattice_curve("binned", 3, width, layers, seed=0, k_ratio=k)
    pos, R = lattice_reactions(3, width, layers, k_ratio=k)
    scene = jl.load_scene({"lattice": {"kind": "cubic", "width": width, "layers": layers},
                           "solver": {"method": "linear"}})
    model = make_model("anisotropy", "lattice", scene=scene, nuisance=("amplitude",),
                       lattice_bins=lattice_bins)
    assert model.lattice_bins == lattice_bins
    return curve.x, pos, R, np.asarray(predict(model, init_params(model, k_ratio=k), curve))


def test_lattice_binned_3d_sites_is_the_independent_hard_binning():
    x, pos, R, got = _binned("sites")
    np.testing.assert_allclose(got, hard_annuli(pos, R, x, BIN), rtol=1e-9, atol=1e-12)


def test_lattice_binned_3d_cell_is_the_average_over_load_positions_in_a_cell():
    # the default: each site's reaction spread over its floor cell (exact areas) equals the
    # hard binning averaged over a 120 x 120 grid of load positions in one cell, written
    # independently in matrix_data (midpoint-rule error ~1e-4 of the peak)
    assert make_model("anisotropy").lattice_bins == "cell"
    x, pos, R, got = _binned("cell")
    ref = offset_averaged_annuli(pos, R, x, BIN)
    np.testing.assert_allclose(got, ref, rtol=0, atol=5e-4 * ref.max())
    hard = hard_annuli(pos, R, x, BIN)
    assert np.abs(hard - ref).max() > 20 * np.abs(got - ref).max()  # the two rules differ


def test_cell_shares_are_exact_areas_and_conserve_the_force():
    # the share of a cell in a disk: the exact area of a unit square inside a circle through
    # its corners' symmetric cases, and Monte Carlo for a general one
    from jaxlattice.fields._profiles import disk_rectangle_area as area

    assert float(area(0.0, 1.0, 0.0, 1.0, 1.0)) == pytest.approx(math.pi / 4, rel=1e-14)
    assert float(area(-2.0, 2.0, -2.0, 2.0, 1.0)) == pytest.approx(math.pi, rel=1e-14)
    assert float(area(-0.5, 0.5, -0.5, 0.5, 5.0)) == pytest.approx(1.0, rel=1e-14)
    assert float(area(0.0, 1.0, 0.0, 1.0, math.sqrt(2.0))) == pytest.approx(1.0, rel=1e-14)
    # half-way: the disk of radius 1 in the strip 0 <= x <= 1: half the disk
    assert float(area(0.0, 1.0, -1.0, 1.0, 1.0)) == pytest.approx(math.pi / 2, rel=1e-14)
    rng = np.random.default_rng(3)
    u, v = rng.uniform(0.2, 0.9, 2_000_000), rng.uniform(-0.3, 0.4, 2_000_000)
    mc = np.mean(u * u + v * v <= 0.64) * 0.49
    assert float(area(0.2, 0.9, -0.3, 0.4, 0.8)) == pytest.approx(mc, abs=4 * 0.49 * 3.5e-4)
    # annuli tiling the floor carry every site's force, cells and all
    g = np.arange(-6.0, 7.0)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    R = rng.random(len(xy))
    r = np.arange(0.0, 12.0, 1.0) + 0.5
    s = np.asarray(_interp.annulus_means(r, xy + 0.3, R, 1.0, cell=(1.0, 1.0)))
    r1, r2 = (np.asarray(a) for a in annuli(r, 1.0))
    assert float(np.sum(s * np.pi * (r2**2 - r1**2))) == pytest.approx(R.sum(), rel=1e-12)
