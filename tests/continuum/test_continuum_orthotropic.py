"""Orthotropic slabs: the bounded 4x4 propagator, the half plane, the double peak, extremes.

Oracles: the isotropic closed forms g_r, g_f, g_inf; a naive transfer matrix (scipy expm,
only where it does not overflow); the closed-form orthotropic half plane and its transform;
the reference thresholds (docs/continuum.md) (K2/K1 = 4, 2.86, 3.79) and central finite differences.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
from problems import _gl
from scipy.optimize import brentq

import jaxlattice.continuum as jc
from jaxlattice.continuum import propagator as pr

RATIOS = [1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1e3]
ONE = jnp.ones(1)


def _mods(m):
    return [jnp.atleast_1d(v) for v in (m.C11, m.C33, m.C13, m.C55)]


def transfer(q, m, floor="rough", h=1.0, **kw):
    return np.asarray(pr.stack_transfer(jnp.asarray(q), h * ONE, *_mods(m), floor=floor, **kw))


def naive_transfer(q, m, floor):
    """Plain transfer matrix exp(q h M) (overflows for large q h p: test only where finite)."""
    M = np.asarray(pr.system_matrix(m.C11, m.C33, m.C13, m.C55))
    Y = np.zeros((4, 2))
    if floor == "rough":
        Y[2, 0] = Y[3, 1] = 1.0
    else:
        Y[0, 0] = Y[3, 1] = 1.0
    out = []
    for qq in q:
        E = sla.expm(qq * M)
        c = np.linalg.solve((E @ Y)[2:], [0.0, -1.0])
        out.append(-(Y @ c)[3])
    return np.array(out)


def half_plane_transfer(k, m):
    """Transform of the half-plane profile at depth h: (s2 e^{-s1 k} - s1 e^{-s2 k})/(s2 - s1)."""
    s1, s2 = (complex(v) for v in jc.characteristic_roots(m))
    k = np.asarray(k, dtype=complex)
    if abs(s1 - s2) < 1e-6:
        return np.real((1 + s1 * k) * np.exp(-s1 * k))
    return np.real((s2 * np.exp(-s1 * k) - s1 * np.exp(-s2 * k)) / (s2 - s1))


# ---------------------------------------------------------------- the mode basis
@pytest.mark.parametrize("ratio", [1e-3, 0.5, 1.0, 1.0 + 1e-9, 3.0, 1e3])
def test_mode_basis_is_invariant_subspace(ratio):
    m = jc.triangular_moduli(1.0, ratio)
    mb = pr.mode_basis(m.C11, m.C33, m.C13, m.C55)
    M = np.asarray(pr.system_matrix(m.C11, m.C33, m.C13, m.C55))
    V, Vi = np.asarray(mb.V), np.asarray(mb.Vinv)
    A = np.array([[float(mb.pbar), 1.0], [float(mb.x), float(mb.pbar)]])
    scale = np.abs(M).max() * np.abs(V).max()
    assert np.abs(M @ V[:, :2] - V[:, :2] @ A).max() < 1e-14 * scale
    assert np.abs(M @ V[:, 2:] + V[:, 2:] @ A).max() < 1e-14 * scale
    assert np.abs(Vi @ V - np.eye(4)).max() < 1e-12
    # the roots: eigenvalues of M are +-p1, +-p2
    ev = np.sort_complex(np.linalg.eigvals(M))
    s1, s2 = (complex(v) for v in jc.characteristic_roots(m))
    mine = np.sort_complex(np.array([s1, s2, -s1, -s2]))
    tol = 1e-6 if abs(ratio - 1) < 1e-6 else 1e-9  # eig of a Jordan pair is ill-conditioned
    assert np.abs(ev - mine).max() < tol * max(1.0, abs(s1))


def test_roots_real_equal_and_complex():
    s1, s2 = jc.characteristic_roots(jc.isotropic(nu=0.3))
    assert complex(s1) == pytest.approx(1.0) and complex(s2) == pytest.approx(1.0)
    s1, s2 = jc.characteristic_roots(jc.triangular_moduli(1.0, 0.1))
    assert abs(complex(s1).imag) == 0 and complex(s1).real > complex(s2).real > 0
    s1, s2 = jc.characteristic_roots(jc.triangular_moduli(1.0, 10.0))
    assert complex(s1) == pytest.approx(np.conj(complex(s2)))
    assert complex(s1).real > 0 and abs(complex(s1).imag) > 0


# ---------------------------------------------------------------- propagator vs closed forms
def test_isotropic_propagator_matches_closed_forms():
    # (130 wavenumbers in every transfer-level test: one compilation per floor)
    q = np.concatenate([np.geomspace(1e-8, 1e-1, 15), np.linspace(0.1, 40, 111),
                        [60.0, 200.0, 700.0, 1e4]])
    for nu in (0.0, 0.25, 0.45):
        m = jc.isotropic(nu=nu)
        for floor, ref in (("rough", jc.g_rough(q, m.kappa)),
                           ("frictionless", jc.g_frictionless(q)),
                           ("half-space", jc.g_halfspace(q))):
            kw = {"support": tuple(_mods(m))} if floor == "half-space" else {}
            g = transfer(q, m, floor, **kw)
            ref = np.asarray(ref)
            big = ref > 1e-250
            assert np.max(np.abs(g - ref)[big] / ref[big]) < 1e-10, (nu, floor)
            assert np.all(np.abs(g[~big]) < 1e-250)
    # measured: max relative error ~3e-12 (at q ~ 700, where g ~ 1e-300)


def test_isotropic_profiles_through_propagator():
    x = np.linspace(-4, 4, 81)
    m = jc.isotropic(nu=0.25)
    for dim, floors in ((2, ("frictionless",)), (3, ("rough",))):
        xx = x if dim == 2 else np.abs(x)
        for floor in floors:
            a = np.asarray(jc.floor_profile(xx, 1.0, m, floor, dim=dim))
            b = np.asarray(jc.floor_profile(xx, 1.0, m, floor, dim=dim, method="propagator"))
            assert abs(a[40] - b[40]) / a[40] < 1e-10
            assert np.max(np.abs(a - b)) / a[40] < 1e-8


@pytest.mark.parametrize("ratio", [0.01, 0.3, 1.0, 2.86, 4.0, 10.0, 100.0])
@pytest.mark.parametrize("floor", ["rough", "frictionless"])
def test_propagator_vs_naive_transfer_matrix(ratio, floor):
    m = jc.triangular_moduli(1.0, ratio)
    p_hi = float(pr.max_rate(m.C11, m.C33, m.C13, m.C55))
    q = np.linspace(1e-3, min(12.0, 12.0 / p_hi), 25)  # naive is trustworthy only here
    ref = naive_transfer(q, m, floor)
    g = transfer(q, m, floor)
    assert np.max(np.abs(g - ref) / np.abs(ref)) < 1e-9


@pytest.mark.parametrize("ratio", [0.05, 0.5, 1.0, 3.0, 10.0, 50.0])
def test_half_space_support_equals_orthotropic_half_plane(ratio):
    m = jc.triangular_moduli(1.0, ratio)
    k = np.concatenate([np.geomspace(1e-6, 0.1, 10), np.linspace(0.1, 60, 120)])
    g = transfer(k, m, "half-space", support=tuple(_mods(m)))
    ref = half_plane_transfer(k, m)
    assert np.max(np.abs(g - ref)) < 1e-12
    # and in real space: numerical transform of the propagated half space vs closed form
    x = np.linspace(-3, 3, 61)
    num = np.asarray(jc.floor_profile(x, 1.0, m, "half-space", method="transform",
                                      quad=jc.QuadRule(50.0, 400, 16, 16)))
    closed = np.asarray(jc.half_plane_profile(x, 1.0, m))
    peak = closed.max()
    assert np.max(np.abs(num - closed)) / peak < 1e-8
    assert abs(num[30] - closed[30]) / closed[30] < 1e-10


def test_thick_layer_same_as_more_layers():
    # splitting a layer into identical sublayers changes nothing (bounded for any depth)
    q = np.linspace(0.01, 30, 130)
    for ratio in (0.02, 1.0, 7.0):
        m = jc.triangular_moduli(1.0, ratio)
        g1 = transfer(q, m, "rough", h=3.0)
        stack = pr.stack_transfer(jnp.asarray(q), jnp.full(6, 0.5),
                                  *[jnp.full(6, v) for v in (m.C11, m.C33, m.C13, m.C55)],
                                  floor="rough")
        assert np.max(np.abs(g1 - np.asarray(stack))) < 1e-13


# ---------------------------------------------------------------- double peak thresholds
def test_half_plane_double_peak_criterion():
    assert not bool(jc.half_plane_double_peaked(jc.triangular_moduli(1.0, 3.99)))
    assert bool(jc.half_plane_double_peaked(jc.triangular_moduli(1.0, 4.01)))
    x = np.linspace(-2, 2, 4001)
    for ratio, two in ((3.9, False), (4.1, True), (20.0, True)):
        p = np.asarray(jc.half_plane_profile(x, 1.0, jc.triangular_moduli(1.0, ratio)))
        assert jc.is_double_peaked(x, p) is two
        if two:
            xs = np.asarray(jc.half_plane_peak_positions(jc.triangular_moduli(1.0, ratio), 1.0))
            assert np.allclose(jc.peak_positions(x, p), xs, atol=2e-5)  # parabolic fit


def _threshold(floor):
    f = lambda r: float(jc.load_curvature(1.0, jc.triangular_moduli(1.0, r), floor))  # noqa
    return brentq(f, 1.5, 6.0, xtol=1e-9)


@pytest.mark.parametrize("floor,ref", [("half-space", 4.0), ("rough", 2.86),
                                       ("frictionless", 3.79)])
def test_double_peak_thresholds(floor, ref):
    thr = _threshold(floor)
    assert thr == pytest.approx(ref, rel=0.01)
    if floor == "half-space":
        assert thr == pytest.approx(4.0, rel=1e-8)
    # the sampled-profile test agrees on either side of the threshold
    x = np.linspace(-1.5, 1.5, 1501)
    below = np.asarray(jc.anisotropic_floor_profile(x, 1.0, 0.98 * thr, floor))
    above = np.asarray(jc.anisotropic_floor_profile(x, 1.0, 1.05 * thr, floor))
    assert not jc.is_double_peaked(x, below)
    assert jc.is_double_peaked(x, above)
    # measured thresholds: 4.0000000, 2.8595, 3.7874


def test_peaks_move_towards_tan30():
    x = np.linspace(-1.5, 1.5, 3001)
    t30 = np.tan(np.pi / 6)
    prev = 0.0
    for ratio in (5.0, 20.0, 100.0, 1e3):
        xs = float(jc.half_plane_peak_positions(jc.triangular_moduli(1.0, ratio), 1.0)[1])
        assert prev < xs < t30
        # triangular lattice: Sigma = 8/(3 K2/K1) - 2/3, x* = h sqrt(1/3 - 4/(3 K2/K1))
        assert xs == pytest.approx(np.sqrt(1 / 3 - 4 / (3 * ratio)), rel=1e-12)
        prev = xs
    assert prev == pytest.approx(t30, rel=3e-3)
    p = np.asarray(jc.anisotropic_floor_profile(x, 1.0, 1e3, "rough"))
    pk = jc.peak_positions(x, p)
    assert len(pk) == 2 and np.allclose(np.abs(pk), t30, atol=3e-3)


# ---------------------------------------------------------------- extremes
def test_extreme_anisotropy_large_qh_underflows_cleanly():
    q = np.concatenate([[0.0], np.geomspace(1e-9, 1e5, 129)])
    for ratio in (1e-3, 1e3):
        m = jc.triangular_moduli(1.0, ratio)
        for floor in ("rough", "frictionless", "half-space"):
            kw = {"support": tuple(_mods(m))} if floor == "half-space" else {}
            qq = np.where(q == 0, 1e-12, q) if floor == "frictionless" else q  # q = 0: degenerate
            g = transfer(qq, m, floor, **kw)
            assert np.all(np.isfinite(g))
            assert abs(g[0] - 1.0) < 1e-8  # sum rule: G(q -> 0) = 1
            assert abs(g[-1]) < 1e-300


# one rule for all ratios (enough for |x| <= 3 h at K2/K1 = 1e-3 ... 1e3: see rule_for), so
# that the ratios can be vmapped through one compilation
X_EXT = jnp.array([0.0, 0.3, 0.577, 1.2, 3.0])
RULE_EXT = jc.QuadRule(50.0, 1024, 16)


@pytest.mark.parametrize("floor", ["rough", "frictionless"])
def test_extreme_anisotropy_profiles_and_gradients(floor):
    # (the half-space support at the extremes: test_extreme_anisotropy_large_qh_underflows)
    for r in RATIOS:  # the shared rule is at least what the automatic choice asks for
        need = jc.suggest_quad(X_EXT, 1.0, jc.triangular_moduli(1.0, r)).n_panels
        assert need <= RULE_EXT.n_panels

    def f(r):
        return jc.anisotropic_floor_profile(X_EXT, 1.0, r, floor, method="transform",
                                            quad=RULE_EXT)

    val = jax.jit(f)  # one compilation for all ratios (r is traced)
    der = jax.jit(lambda r: jax.jvp(f, (r,), (r,))[1])  # r dP/dr (forward mode)
    eps = 1e-5
    for r in RATIOS:
        p = np.asarray(val(r))
        d = np.asarray(der(r))
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(d))
        fd = (np.asarray(val(r * (1 + eps))) - np.asarray(val(r * (1 - eps)))) / (2 * eps)
        err = np.max(np.abs(d - fd)) / max(np.abs(p).max(), 1e-3)  # scale-free
        assert err < 1e-7, (r, err)
        if floor == "rough" and r in (RATIOS[0], RATIOS[-1]):  # the automatic rule agrees
            pa = np.asarray(jc.anisotropic_floor_profile(X_EXT, 1.0, r, floor))
            assert np.max(np.abs(pa - p)) < 1e-10 * np.abs(p).max()


@pytest.mark.parametrize("ratio,X", [(0.1, 60.0), (10.0, 30.0)])
@pytest.mark.parametrize("floor", ["rough", "frictionless"])
def test_sum_rule_moderate_anisotropy(ratio, X, floor):
    # P(X) < 1e-11 for these ranges (K2/K1 = 0.1 has a slowly decaying skirt)
    x, wx = _gl(0.0, X, int(2 * X))
    p = np.asarray(jc.anisotropic_floor_profile(x, 1.0, ratio, floor))
    assert abs(2 * np.sum(wx * p) - 1.0) < 1e-9


def test_sum_rule_strong_anisotropy_spikes():
    # K2/K1 = 1e3 on a rough floor: spikes of width ~0.04 h at x = +-0.577 h, nothing
    # beyond |x| = 5 h (P(5h) ~ 1e-16)
    x1, w1 = _gl(0.0, 0.4, 8)
    x2, w2 = _gl(0.4, 0.8, 80)
    x3, w3 = _gl(0.8, 5.0, 42)
    x, wx = np.concatenate([x1, x2, x3]), np.concatenate([w1, w2, w3])
    p = np.asarray(jc.anisotropic_floor_profile(x, 1.0, 1e3, "rough"))
    assert abs(2 * np.sum(wx * p) - 1.0) < 1e-8


def test_sum_rule_weak_oblique_bonds_long_tail():
    # K2/K1 = 1e-2: a narrow core and an exponential skirt (P ~ 3e-8 at 100 h); integrate
    # to X = 110 h and add the exponential tail P(X) / rate estimated from the last 10 h
    x1, w1 = _gl(0.0, 6.0, 24)
    x2, w2 = _gl(6.0, 110.0, 52, order=8)
    x, wx = np.concatenate([x1, x2]), np.concatenate([w1, w2])
    xall = np.concatenate([x, [100.0, 110.0]])
    for floor in ("rough", "frictionless"):
        p = np.asarray(jc.anisotropic_floor_profile(xall, 1.0, 1e-2, floor))
        pe = p[-2:]
        tail = pe[1] / (np.log(pe[0] / pe[1]) / 10.0)
        assert abs(2 * (np.sum(wx * p[:-2]) + tail) - 1.0) < 1e-8, floor
