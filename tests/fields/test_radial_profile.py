"""radial_profile: the floor reactions binned in annuli per unit area, against a direct sum
written here, with periodic minimum images and one row per load."""

import numpy as np

from jaxlattice.fields import annuli, radial_profile


def _grid(n=12):
    g = np.arange(n) + 0.5
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


def test_against_a_direct_sum_with_minimum_images():
    xy = _grid()
    rng = np.random.default_rng(0)
    R = rng.random(len(xy))
    c = np.array([[0.7, 11.2], [6.0, 6.0]])
    r = np.arange(0.0, 6.0, 1.0)
    out = np.asarray(radial_profile(xy, np.stack([R, R]), r, 1.0, center=c, period=(12.0, 12.0)))
    for k, ck in enumerate(c):
        d = xy - ck
        d -= 12.0 * np.round(d / 12.0)
        rho = np.hypot(d[:, 0], d[:, 1])
        r1, r2 = np.maximum(r - 0.5, 0.0), r + 0.5
        ref = [R[(rho >= a) & (rho < b)].sum() / (np.pi * (b * b - a * a))
               for a, b in zip(r1, r2, strict=True)]
        assert np.allclose(out[k], ref, atol=1e-14)


def test_annuli_that_tile_the_floor_carry_the_total_force():
    xy = _grid(20)
    R = np.random.default_rng(1).random(len(xy))
    r = np.arange(0.0, 40.0, 1.0)  # out to beyond every site
    s = np.asarray(radial_profile(xy, R, r, 1.0, center=(10.0, 10.0)))
    r1, r2 = (np.asarray(a) for a in annuli(r, 1.0))
    assert np.isclose(np.sum(s * np.pi * (r2 ** 2 - r1 ** 2)), R.sum(), rtol=1e-12)


def test_a_bad_cell_is_refused_by_name():
    import pytest

    xy = _grid(4)
    for bad in [(0.0, 1.0), (1.0,), (1.0, float("nan"))]:
        with pytest.raises(ValueError, match=r"radial_profile: cell must be None or \(ax, ay\)"):
            radial_profile(xy, np.ones(len(xy)), np.array([0.5]), 1.0, cell=bad)
