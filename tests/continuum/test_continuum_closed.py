"""Continuum module, isotropic closed forms: J0/J1, transfer functions, transforms, reference
numbers.

Oracles: scipy.special (Bessel), scipy.integrate.quad (independent quadrature of the same
transforms), the closed-form half-space solutions, and the reference numbers of docs/continuum.md.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special as sps
from problems import _gl
from scipy.integrate import quad

import jaxlattice.continuum as jc
from jaxlattice.continuum import transforms as tr

NU = 0.25
M = jc.isotropic(nu=NU)
KAPPA = 3 - 4 * NU


pytestmark = pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")


# ---------------------------------------------------------------- reference g (numpy, naive)
def g_rough_naive(k, kappa=KAPPA):
    """The reference form with cosh/sinh (fine for moderate k)."""
    num = (kappa + 1) * (2 * k * math.sinh(k) + (kappa + 1) * math.cosh(k))
    return num / (2 * kappa * math.cosh(2 * k) + 4 * k * k + 1 + kappa * kappa)


def g_fric_naive(k):
    return 1.0 if k == 0 else 2 * (k * math.cosh(k) + math.sinh(k)) / (math.sinh(2 * k) + 2 * k)


def _safe(g):
    return lambda k: 0.0 if k > 300 else g(k)


def quad_2d(g, x):
    return quad(_safe(g), 0, 80, weight="cos", wvar=x, limit=400, epsabs=1e-15)[0] / math.pi


def quad_3d(g, r):
    f = _safe(g)
    val = quad(lambda k: f(k) * k * sps.j0(k * r), 0, 80, limit=1000, epsabs=1e-15,
               epsrel=1e-13)[0]
    return val / (2 * math.pi)


# ---------------------------------------------------------------- Bessel functions
def test_j0_j1_match_scipy_everywhere():
    x = np.concatenate([np.linspace(0, 30, 6001), np.geomspace(30, 5000, 3000),
                        -np.linspace(0, 25, 101)])
    e0 = np.abs(np.asarray(jc.j0(x)) - sps.j0(x)).max()
    e1 = np.abs(np.asarray(jc.j1(x)) - sps.j1(x)).max()
    assert e0 < 1e-15 and e1 < 1e-15, (e0, e1)


def test_j0_j1_derivatives():
    x = jnp.asarray(np.concatenate([np.linspace(0, 25, 501), [40.0, 400.0]]))
    d0 = jax.jit(jax.vmap(jax.grad(jc.j0)))(x)
    d1 = jax.jit(jax.vmap(jax.grad(jc.j1)))(x)
    assert np.abs(np.asarray(d0) + sps.j1(x)).max() < 2e-15
    assert np.abs(np.asarray(d1) - sps.jvp(1, np.asarray(x))).max() < 5e-15
    assert float(jax.grad(jax.grad(jc.j0))(0.0)) == pytest.approx(-0.5, abs=1e-15)


# ---------------------------------------------------------------- transfer functions
def test_transfer_functions_sum_rule_and_naive_forms():
    assert float(jc.g_rough(0.0, KAPPA)) == 1.0
    assert float(jc.g_frictionless(0.0)) == 1.0
    assert float(jc.g_halfspace(0.0)) == 1.0
    k = np.concatenate([np.geomspace(1e-9, 1e-2, 20), np.linspace(0.01, 30, 300)])
    for kap in (1.2, 2.0, 3.0):
        ref = np.array([g_rough_naive(v, kap) for v in k])
        assert np.max(np.abs(np.asarray(jc.g_rough(k, kap)) - ref) / ref) < 1e-13
    ref = np.array([g_fric_naive(v) for v in k])
    assert np.max(np.abs(np.asarray(jc.g_frictionless(k)) - ref) / ref) < 1e-13


def test_transfer_functions_large_k_underflow_cleanly():
    k = jnp.array([50.0, 700.0, 745.0, 800.0, 1e4, 1e8])
    for f in (lambda k: jc.g_rough(k, KAPPA), jc.g_frictionless, jc.g_halfspace):
        v = np.asarray(f(k))
        d = np.asarray(jax.jit(jax.vmap(jax.grad(f)))(k))
        assert np.all(np.isfinite(v)) and np.all(v >= 0) and np.all(np.isfinite(d))
        assert v[-1] == 0.0
    # asymptotics: g_r -> (kappa+1) k e^{-k}/kappa, g_f -> 2 k e^{-k}, g_inf = (1 + k) e^{-k}
    assert float(jc.g_rough(50.0, KAPPA)) == pytest.approx(1.5 * 50 * math.exp(-50), rel=0.03)
    assert float(jc.g_frictionless(50.0)) == pytest.approx(2 * 51 * math.exp(-50), rel=1e-12)


def test_gradients_at_zero_are_finite():
    for f in (lambda k: jc.g_rough(k, KAPPA), jc.g_frictionless):
        d1, d2 = jax.jit(lambda k, f=f: (jax.grad(f)(k), jax.grad(jax.grad(f))(k)))(0.0)
        assert np.isfinite(float(d1)) and np.isfinite(float(d2))
        assert abs(float(d1)) < 1e-12  # g is even in k: g'(0) = 0


# ---------------------------------------------- reference table (docs/continuum.md)
@pytest.mark.parametrize(
    "floor,dim,p0,fw",
    [
        ("half-space", 2, 2 / math.pi, 1.2872),
        ("half-space", 3, 3 / (2 * math.pi), 1.1305),
        ("rough", 2, 0.8105, 1.119),
        ("frictionless", 2, 0.9195, 1.069),
        ("rough", 3, 0.6917, 1.057),
        ("frictionless", 3, 0.8225, 1.036),
    ],
)
def test_reference_table(floor, dim, p0, fw):
    h = 2.0  # h P(0) h^{dim-1} and FWHM / h are scale-free
    x = np.linspace(-3 * h, 3 * h, 2401)
    xx = x if dim == 2 else np.abs(x)
    p = np.asarray(jc.floor_profile(xx, h, M, floor, dim=dim))
    scale = h ** (dim - 1)
    assert p[1200] * scale == pytest.approx(p0, abs=6e-5)
    assert float(jc.fwhm(x, p)) / h == pytest.approx(fw, abs=6e-4)


def test_frictionless_tensile_dip():
    # docs/continuum.md: "slightly tensile near |x| ~ 2h (-2.3 % ...)". Measured: the minimum is
    # h P = -0.02266 at |x| = 1.771 h, i.e. -2.3 % of F/h (-2.46 % of the peak, 0.9195/h).
    x = np.linspace(0, 4, 2001)
    p = np.asarray(jc.floor_profile(x, 1.0, M, "frictionless"))
    i = p.argmin()
    assert x[i] == pytest.approx(1.771, abs=2e-3)
    assert p[i] == pytest.approx(-0.02266, abs=2e-5)
    assert p[i] / p[0] == pytest.approx(-0.0246, abs=2e-4)
    # the rough floor stays (essentially) compressive; 3D frictionless dips less
    pr = np.asarray(jc.floor_profile(x, 1.0, M, "rough"))
    assert pr.min() > -1e-3 * pr.max()
    p3 = np.asarray(jc.floor_profile(x, 1.0, M, "frictionless", dim=3))
    assert -0.01 < p3.min() / p3[0] < 0


# ---------------------------------------------------------------- quadrature vs scipy.quad
@pytest.mark.parametrize("floor", ["rough", "frictionless"])
@pytest.mark.parametrize("dim", [2, 3])
def test_profile_vs_scipy_quad(floor, dim):
    g = g_rough_naive if floor == "rough" else g_fric_naive
    xs = np.array([0.0, 0.3, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0])
    ref = np.array([(quad_2d if dim == 2 else quad_3d)(g, v) for v in xs])
    p = np.asarray(jc.floor_profile(xs, 1.0, M, floor, dim=dim))
    assert abs(p[0] - ref[0]) / ref[0] < 1e-10  # peak
    assert np.max(np.abs(p - ref)) / ref[0] < 1e-8  # whole profile
    # measured: both ~3e-16


def test_half_space_closed_forms_vs_numerical_transform():
    x = np.linspace(0, 6, 61)
    for dim, closed in ((2, jc.flamant), (3, jc.boussinesq)):
        num = np.asarray(jc.floor_profile(x, 1.5, M, "half-space", dim=dim, method="transform"))
        ref = np.asarray(closed(x, 1.5))
        assert abs(num[0] - ref[0]) / ref[0] < 1e-10
        assert np.max(np.abs(num - ref)) / ref[0] < 1e-8


def test_frictionless_independent_of_nu_rough_depends_on_it():
    x = np.linspace(0, 3, 31)
    a = np.asarray(jc.floor_profile(x, 1.0, jc.isotropic(nu=0.1), "frictionless"))
    b = np.asarray(jc.floor_profile(x, 1.0, jc.isotropic(nu=0.45), "frictionless"))
    assert np.max(np.abs(a - b)) < 1e-15
    c = np.asarray(jc.floor_profile(x, 1.0, jc.isotropic(nu=0.1), "rough"))
    d = np.asarray(jc.floor_profile(x, 1.0, jc.isotropic(nu=0.45), "rough"))
    assert np.max(np.abs(c - d)) > 1e-3


# ---------------------------------------------------------------- sum rule
@pytest.mark.parametrize("floor", ["rough", "frictionless"])
def test_sum_rule_numerical_integral(floor):
    # slab profiles decay like exp(-0.96 |x|/h) (rough) or faster: |x| < 30 h leaves < 1e-13
    h = 1.3
    x, wx = _gl(-30 * h, 30 * h, 120)
    p2 = np.asarray(jc.floor_profile(x, h, M, floor))
    assert abs(np.sum(wx * p2) - 1.0) < 1e-10
    r, wr = _gl(0.0, 30 * h, 60)
    p3 = np.asarray(jc.floor_profile(r, h, M, floor, dim=3))
    assert abs(np.sum(wr * 2 * np.pi * r * p3) - 1.0) < 1e-10


def test_sum_rule_half_space_with_known_tail():
    # Flamant: int_{|x|>X} P = (4/pi) [pi/4 - (arctan u + u/(1+u^2))/2]_{u=X/h} ~ 4h^3/(3 pi X^3)
    h, X = 1.0, 60.0
    x, wx = _gl(-X, X, 400)
    inside = np.sum(wx * np.asarray(jc.floor_profile(x, h, M, "half-space")))
    u = X / h
    tail = 1 - (2 / math.pi) * (math.atan(u) + u / (1 + u * u))
    assert abs(inside + tail - 1.0) < 1e-12
    assert abs(inside - 1.0) < 5e-6  # the tail itself is 4/(3 pi 60^3) ~ 2e-6


# ---------------------------------------------------------------- finite width (side walls)
def test_cosine_series_sum_rule_and_large_width_limit():
    h, L = 1.0, 40.0
    x = np.linspace(-3, 3, 61)
    for floor in ("rough", "frictionless", "half-space"):
        pw = np.asarray(jc.floor_profile(x, h, M, floor, width=L))
        pinf = np.asarray(jc.floor_profile(x, h, M, floor))
        if floor == "half-space":  # images at +-L add ~ 2 * 2h^3/(pi L^4) + 1/L smearing
            assert np.max(np.abs(pw - pinf)) < 0.03
        else:  # exponentially small image corrections, plus the series' 1/L offset absent
            assert np.max(np.abs(pw - pinf)) < 1e-12
        # one period integrates exactly to the load (trapezoid is exact for the series)
        xp = np.linspace(-L / 2, L / 2, 4097)[:-1]
        assert abs(np.sum(np.asarray(jc.floor_profile(xp, h, M, floor, width=L))) * L / 4096
                   - 1.0) < 1e-12


def test_narrow_box_frictionless_walls():
    # L = h: the walls confine the load; profile is close to uniform with a central bump
    x = np.linspace(-0.5, 0.5, 101)
    p = np.asarray(jc.floor_profile(x, 1.0, M, "rough", width=1.0))
    assert np.all(p > 0) and p[50] > p[0]
    assert abs(np.trapezoid(p, x) - 1.0) < 1e-3  # trapezoid on 101 points


def test_3d_square_floor_series_and_fft():
    # images at distance L: the rough 3D profile decays like exp(-0.96 r/h), so L = 16 h
    # leaves ~1e-7 corrections
    h, L = 1.0, 16.0
    pts = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [0.7, 0.7], [1.5, -0.3]])
    p_ser = np.asarray(jc.floor_profile(pts, h, M, "rough", dim=3, width=L, n_terms=128))
    p_inf = np.asarray(jc.floor_profile(np.hypot(pts[:, 0], pts[:, 1]), h, M, "rough", dim=3))
    assert np.max(np.abs(p_ser - p_inf)) < 1e-6 * p_inf[0]
    assert p_ser[1] == pytest.approx(p_ser[2], rel=1e-13)  # square symmetry
    # FFT map of a smaller box equals the direct series at the grid points
    L = 8.0
    G = lambda q: jc.floor_transfer(q, h, M, "rough")  # noqa: E731
    xg, P = jc.fft_floor_map(G, L, 128)
    assert float(jnp.sum(P)) * (L / 128) ** 2 == pytest.approx(1.0, abs=1e-12)
    p8 = np.asarray(jc.floor_profile(pts[:2], h, M, "rough", dim=3, width=L, n_terms=64))
    assert float(P[64, 64]) == pytest.approx(p8[0], rel=1e-12)
    assert float(P[72, 64]) == pytest.approx(p8[1], rel=1e-12)  # x = 8 * L/128 = 0.5


def test_width_series_warns_when_truncated():
    with pytest.warns(UserWarning, match="n_terms"):
        jc.floor_profile(np.zeros(1), 0.1, M, "rough", width=100.0, n_terms=64)


# ---------------------------------------------------------------- smoothing
def test_smoothing_transform_vs_real_space_convolution():
    x = np.linspace(-12, 12, 2401)
    for floor in ("rough", "half-space"):
        for w in (0.05, 0.5, 1.0):
            p = jc.floor_profile(x, 1.0, M, floor)
            conv = np.asarray(jc.smooth_profile(x, p, w))
            direct = np.asarray(jc.floor_profile(x, 1.0, M, floor, w=w))
            inner = np.abs(x) < 6
            err = np.max(np.abs(conv - direct)[inner]) / direct.max()
            assert err < 2e-6 if floor == "half-space" else err < 1e-9, (floor, w, err)


def test_smoothing_3d_radial_convolution():
    r = np.linspace(0, 10, 2001)
    p = jc.floor_profile(r, 1.0, M, "rough", dim=3)
    conv = np.asarray(jc.smooth_profile(r, p, 0.5, dim=3))
    direct = np.asarray(jc.floor_profile(r, 1.0, M, "rough", dim=3, w=0.5))
    assert np.max(np.abs(conv - direct)[r < 5]) / direct.max() < 2e-9  # O(dr^4)


@pytest.mark.parametrize("w_over_h", [1e-3, 1e-2, 0.1, 1.0])
def test_smoothing_extremes_keep_sum_rule(w_over_h):
    h = 1.0
    x, wx = _gl(-20, 20, 80)
    for floor in ("rough", "frictionless"):
        p = np.asarray(jc.floor_profile(x, h, M, floor, w=w_over_h * h))
        assert np.all(np.isfinite(p))
        assert abs(np.sum(wx * p) - 1.0) < 1e-9
    p0 = float(jc.floor_profile(0.0, h, M, "rough", w=w_over_h * h))
    assert p0 <= 0.8106 and (w_over_h > 0.01 or p0 == pytest.approx(0.81052, abs=2e-4))


# ---------------------------------------------------------------- gradients (central FD)
def _fd(f, x0, eps):
    return (f(x0 + eps) - f(x0 - eps)) / (2 * eps)


@pytest.mark.parametrize("floor", ["rough", "frictionless", "half-space"])
def test_gradients_vs_finite_differences(floor):
    x = jnp.array([0.0, 0.6, 1.7])

    def prof(h, nu, L, w):
        return jc.floor_profile(x, h, jc.isotropic(nu=nu), floor, width=L, w=w, n_terms=256)

    args = (1.2, 0.3, 9.0, 0.2)
    jac = jax.jit(jax.jacfwd(prof, argnums=(0, 1, 2, 3)))(*args)  # closed forms: cheap
    for i, eps in enumerate((1e-5, 1e-5, 1e-4, 1e-5)):
        def f(v, i=i):
            a = list(args)
            a[i] = v
            return np.asarray(prof(*a))
        fd = _fd(f, args[i], eps)
        an = np.asarray(jac[i])
        assert np.all(np.isfinite(an))
        assert np.max(np.abs(an - fd)) < 1e-7 * max(1.0, np.max(np.abs(fd))), (i, an, fd)


def test_grad_scaling_identity():
    # h^(dim-1) P(x) = F(x/h)  =>  d P(0)/dh = -(dim - 1) P(0)/h exactly
    for dim in (2, 3):
        f = lambda h, dim=dim: jc.floor_profile(0.0, h, M, "rough", dim=dim)  # noqa: E731
        h = 1.7
        assert float(jax.grad(f)(h)) == pytest.approx(-(dim - 1) * float(f(h)) / h, rel=1e-10)


def test_vmap_over_thickness_and_poisson_ratio():
    hs = jnp.array([0.5, 1.0, 2.0])
    p0 = jax.vmap(lambda h: jc.floor_profile(0.0, h, M, "rough"))(hs)
    assert np.allclose(np.asarray(p0) * np.asarray(hs), 0.81052, atol=1e-4)
    nus = jnp.array([0.0, 0.25, 0.45])
    pn = jax.vmap(lambda nu: jc.floor_profile(0.0, 1.0, jc.isotropic(nu=nu), "rough"))(nus)
    assert np.all(np.diff(np.asarray(pn)) != 0)


def test_quadrature_rule_is_exact_for_known_transform():
    # (1/pi) int e^{-q} cos(qx) dq = 1 / (pi (1 + x^2)), up to |x| = 15
    q, wq = tr.scaled_nodes(tr.QuadRule(), 1.0)
    x = jnp.linspace(0, 15, 31)
    p = tr.inverse_fourier_cos(jnp.exp(-q), q, wq, x)
    assert np.max(np.abs(np.asarray(p) * np.pi * (1 + np.asarray(x) ** 2) - 1)) < 1e-12
