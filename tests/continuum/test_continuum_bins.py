"""Binned profiles (``bin=``): the mean over each bin computed in the transform (2D: the
factor sinc(q b / 2); 3D: the annulus mean of J0 in closed form) against the point profile
averaged over the bin by a 64-point Gauss-Legendre rule written here: 2D intervals, 3D
annuli (area-weighted, the inner radius clipped at 0), homogeneous, anisotropic and layered
slabs, the 2D side-wall series, and gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice.continuum as jc

T, WQ = np.polynomial.legendre.leggauss(64)


def _reference(point, x, b, dim):
    """The mean of ``point`` (a function of positions) over the bins of width b at x."""
    if dim == 2:
        q = x[:, None] + 0.5 * b * T[None, :]
        return (np.asarray(point(q.ravel())).reshape(q.shape) * 0.5 * WQ).sum(1)
    r1, r2 = np.maximum(x - 0.5 * b, 0.0), x + 0.5 * b
    q = 0.5 * (r1 + r2)[:, None] + 0.5 * (r2 - r1)[:, None] * T[None, :]
    wts = WQ[None, :] * q
    return (np.asarray(point(q.ravel())).reshape(q.shape) * wts).sum(1) / wts.sum(1)


CASES = {
    "isotropic": lambda x, dim, **kw: jc.floor_profile(x, 4.0, jc.isotropic(nu=0.3), "rough",
                                                       dim=dim, **kw),
    "anisotropic-frictionless": lambda x, dim, **kw: jc.floor_profile(
        x, 5.0, jc.hcp_moduli(1.0, 2.0) if dim == 3 else jc.triangular_moduli(1.0, 2.0),
        "frictionless", dim=dim, **kw),
    "layered": lambda x, dim, **kw: jc.layered_floor_profile(
        x, [(1.5, jc.isotropic(nu=0.2)), (2.5, jc.isotropic(nu=0.35))], "rough", dim=dim,
        **kw),
}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("case", list(CASES))
def test_bin_is_the_mean_over_the_bin(case, dim):
    prof = CASES[case]
    b = 1.3
    x = np.linspace(0.0, 9.0, 13) if dim == 3 else np.linspace(-9.0, 9.0, 19)
    got = np.asarray(prof(x, dim, bin=b))
    ref = _reference(lambda q: prof(q, dim), x, b, dim)
    assert np.abs(got - ref).max() < 1e-12 * np.abs(ref).max()
    # and it is not the point profile (the bins matter at this width)
    assert np.abs(got - np.asarray(prof(x, dim))).max() > 1e-4 * np.abs(ref).max()


def test_bin_with_side_walls_2d_and_its_gradient():
    m = jc.isotropic(nu=0.25)
    x = np.linspace(-6.0, 6.0, 9)
    got = np.asarray(jc.floor_profile(x, 4.0, m, "rough", width=20.0, bin=1.0))
    ref = _reference(lambda q: jc.floor_profile(q, 4.0, m, "rough", width=20.0), x, 1.0, 2)
    assert np.abs(got - ref).max() < 1e-12 * np.abs(ref).max()
    # d/dnu of a binned 3D profile against central differences
    r = jnp.linspace(0.0, 6.0, 7)
    f = lambda nu: jc.floor_profile(r, 4.0, jc.isotropic(nu=nu), "rough", dim=3, bin=1.0)
    g = np.asarray(jax.jacfwd(f)(0.3))
    fd = (np.asarray(f(0.3 + 1e-5)) - np.asarray(f(0.3 - 1e-5))) / 2e-5
    assert np.abs(g - fd).max() < 1e-7 * np.abs(fd).max()


def test_bin_is_refused_where_it_has_no_meaning():
    m = jc.isotropic(nu=0.25)
    with pytest.raises(ValueError, match="bin.*infinite floor in 3D"):
        jc.floor_profile(np.zeros(1), 4.0, m, dim=3, width=20.0, bin=1.0)
    with pytest.raises(ValueError, match="bin .*must be >= 0"):
        jc.floor_profile(np.zeros(1), 4.0, m, bin=-1.0)
    with pytest.raises(ValueError, match="bin .*must be a number"):
        jc.layered_floor_profile(np.zeros(1), [(1.0, m)], bin="1")
