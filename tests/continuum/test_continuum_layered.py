"""Layered slabs and compliant floors: consistency, the paper's remark, extremes, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import _gl

import jaxlattice.continuum as jc

M = jc.isotropic(nu=0.25)
X = np.linspace(-4, 4, 801)  # FWHM to ~1e-5 h (linear interpolation)
# One rule for (nearly) every call, and no jit wrappers in the tests: the transfer function
# of a stack is compiled once per (floor, number of layers, rule) and shared across tests.
# The rule is good for |x| < 64 s (s = sum of beta_j h_j ~ 0.9 H here).
Q = jc.QuadRule(50.0, 400, 16, 16)


def stacked(thickness, factors, base=M):
    """Stacked-form layers (top first) with moduli base * factors."""
    f = jnp.asarray(factors, dtype=float)
    h = jnp.broadcast_to(jnp.asarray(thickness, dtype=float), f.shape)
    return h, jc.Moduli(base.C11 * f, base.C33 * f, base.C13 * f, base.C55 * f)


def width(p):
    return float(jc.fwhm(X, p))


# ---------------------------------------------------------------- consistency
def test_identical_layers_equal_homogeneous_slab():
    p1 = np.asarray(jc.floor_profile(X, 1.0, M, "rough"))
    for n in (50,):
        pn = np.asarray(jc.layered_floor_profile(X, [(1.0 / n, M)] * n, "rough", quad=Q))
        assert np.max(np.abs(pn - p1)) < 1e-10, n
    tri = jc.triangular_moduli(1.0, 3.0)
    a = np.asarray(jc.floor_profile(X, 1.0, tri, "frictionless", quad=Q))
    b = np.asarray(jc.layered_floor_profile(X, stacked(0.5, np.ones(2), tri), "frictionless",
                                            quad=Q))
    assert np.max(np.abs(a - b)) < 1e-12


def test_pair_list_and_stacked_forms_agree():
    f = [2.0, 0.5]
    pairs = [(0.3, M.scaled(2.0)), (0.7, {"C11": 0.6, "C33": 0.6, "C13": 0.2, "C55": 0.2})]
    h = jnp.array([0.3, 0.7])
    st = (h, jc.Moduli(M.C11 * jnp.array(f), M.C33 * jnp.array(f), M.C13 * jnp.array(f),
                       M.C55 * jnp.array(f)))
    a = np.asarray(jc.layered_floor_profile(X, pairs, quad=Q))
    b = np.asarray(jc.layered_floor_profile(X, st, quad=Q))
    assert np.max(np.abs(a - b)) < 1e-14
    c = np.asarray(jc.layered_floor_profile(X, [(0.3, M.scaled(2.0)), (0.7, {"lam": 0.2,
                                                                            "mu": 0.2})],
                                            quad=Q))
    assert np.max(np.abs(a - c)) < 1e-14


def test_layers_from_factors_bottom_first():
    h, m = jc.layers_from_factors(2.0, M, [3.0, 1.0])  # floor layer (index 0) is stiff
    assert np.allclose(np.asarray(h), [1.0, 1.0])
    assert np.allclose(np.asarray(m.C55), [0.4, 1.2])  # top first: soft on top


def test_half_space_floor_and_stiff_support_limits():
    # an elastic support of the same moduli: the stress at depth h in a half space (Flamant)
    p = np.asarray(jc.layered_floor_profile(X, [(0.4, M), (0.6, M)], "half-space", quad=Q))
    assert np.max(np.abs(p - np.asarray(jc.flamant(X, 1.0)))) < 1e-10
    # a very stiff support or a very stiff Winkler bed -> the rough floor, error ~ 1/stiffness
    rough = np.asarray(jc.floor_profile(X, 1.0, M, "rough"))
    for kw in ({"floor_moduli": jc.isotropic(nu=0.25, E=1e8)}, {"floor_stiffness": 1e8}):
        pc = np.asarray(jc.floor_profile(X, 1.0, M, "compliant", quad=Q, **kw))
        assert np.max(np.abs(pc - rough)) < 1e-6
    # a Winkler bed with no tangential and infinite vertical stiffness is frictionless
    pf = np.asarray(jc.floor_profile(X, 1.0, M, "compliant", floor_stiffness=(0.0, 1e9),
                                     quad=Q))
    fr = np.asarray(jc.floor_profile(X, 1.0, M, "frictionless"))
    assert np.max(np.abs(pf - fr)) < 1e-7


def test_layered_3d_matches_homogeneous_3d():
    r = np.linspace(0, 4, 81)
    p3 = np.asarray(jc.floor_profile(r, 1.0, M, "rough", dim=3))
    pl = np.asarray(jc.layered_floor_profile(r, [(0.5, M), (0.5, M)], "rough", dim=3, quad=Q))
    assert np.max(np.abs(pl - p3)) < 1e-10
    # 3D, soft support widens too
    ps = np.asarray(jc.layered_floor_profile(r, [(1.0, M)], "compliant", dim=3, quad=Q,
                                             floor_moduli=jc.isotropic(nu=0.25, E=0.1)))
    assert ps[0] < p3[0]


# ---------------------------------------------------------------- the paper's remark
def test_moduli_varying_with_depth_widen_or_narrow():
    hom = width(np.asarray(jc.floor_profile(X, 1.0, M, "rough")))
    dec = np.geomspace(10.0, 0.1, 10)  # stiff on top, softer with depth
    wide = width(np.asarray(jc.layered_floor_profile(X, stacked(0.1, dec), "rough", quad=Q)))
    narrow = width(np.asarray(jc.layered_floor_profile(X, stacked(0.1, dec[::-1]), "rough",
                                                      quad=Q)))
    assert wide > 1.5 * hom  # measured 1.818 h vs 1.119 h
    assert narrow < 0.9 * hom  # measured 0.967 h
    # the mean modulus alone does not decide: the same layers in the other order
    assert wide / narrow > 1.8


def test_softer_support_widens_profile():
    widths_w, widths_e = [], []
    for k in (1e3, 1e2, 10.0, 1.0, 0.1):  # Winkler stiffness in units of E/h
        p = np.asarray(jc.floor_profile(X, 1.0, M, "compliant", floor_stiffness=k, quad=Q))
        widths_w.append(width(p))
    for E in (1e3, 10.0, 1.0, 0.1):  # elastic half space below
        p = np.asarray(jc.floor_profile(X, 1.0, M, "compliant", quad=Q,
                                        floor_moduli=jc.isotropic(nu=0.25, E=E)))
        widths_e.append(width(p))
    assert np.all(np.diff(widths_w) > 0) and np.all(np.diff(widths_e) > 0)
    assert widths_w[0] == pytest.approx(1.119, abs=2e-3)
    assert widths_e[2] == pytest.approx(1.2872, abs=1e-4)  # same moduli: Flamant
    # measured: Winkler 1.1197, 1.1254, 1.1771, 1.4947, 2.5507; support 1.1193 ... 2.1855


# ---------------------------------------------------------------- extremes
CONTRASTS = np.geomspace(1e-3, 1e3, 7)  # top / bottom modulus ratio


def _two_layers(c, h1=0.5):
    f = jnp.stack([c, jnp.ones_like(c)])
    h = jnp.stack([h1, 1.0 - h1])
    return h, jc.Moduli(*(v * f for v in (M.C11, M.C33, M.C13, M.C55)))


@pytest.mark.parametrize("floor", ["rough", "compliant"])
def test_layer_contrasts_finite_and_gradients(floor):
    # two layers, top/bottom modulus ratio 1e-3 ... 1e3 (compiled once: c is traced)
    kw = {"floor_stiffness": 1.0} if floor == "compliant" else {}
    q = jnp.array([1e-9, 1.0, 1e3, 1e5])

    xs = X[::40]  # 21 points (the transfer function, compiled once, does not depend on x)

    def prof(c, h1):
        return jc.layered_floor_profile(xs, _two_layers(c, h1), floor, quad=Q, **kw)

    eps = 1e-6
    for c in CONTRASTS:
        c, h1 = jnp.asarray(c), jnp.asarray(0.4)
        p = np.asarray(prof(c, h1))
        g = np.asarray(jc.layered_transfer(q, _two_layers(c), floor, **kw))
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(g))
        assert abs(g[0] - 1) < 1e-12 and g[-1] == 0.0  # G(0+) = 1; q h = 1e5 underflows
        # forward-mode derivative along (dc, dh1) = (c, 1): c dP/dc + dP/dh1, against a
        # central difference along the same direction
        d = np.asarray(jax.jvp(prof, (c, h1), (c, jnp.asarray(1.0)))[1])
        fd = (np.asarray(prof(c * (1 + eps), h1 + eps))
              - np.asarray(prof(c * (1 - eps), h1 - eps))) / (2 * eps)
        assert np.all(np.isfinite(d))
        assert np.max(np.abs(d - fd)) < 1e-6, float(c)


def test_layer_contrasts_sum_rule():
    # c <= 1: the profile is gone by |x| = 40 h; a stiff plate (c = 1e3) on a soft layer
    # spreads far: integrate to 320 h and add the exponential tail P(X)/rate (~1e-10)
    xa, wa = _gl(0.0, 10.0, 40)
    xb, wb = _gl(10.0, 40.0, 30, order=8)
    x, wx = np.concatenate([xa, xb]), np.concatenate([wa, wb])
    for floor, kw in (("rough", {}), ("frictionless", {}), ("compliant", {"floor_stiffness": 1.0})):
        sums = np.array([2 * np.asarray(jc.layered_floor_profile(
            x, _two_layers(jnp.asarray(c)), floor, quad=Q, **kw)) @ wx for c in CONTRASTS[:4]])
        assert np.max(np.abs(sums - 1.0)) < 1e-8, (floor, sums)
    xc, wc = _gl(40.0, 320.0, 140, order=8)
    x, wx = np.concatenate([x, xc]), np.concatenate([wx, wc])
    xe = np.array([300.0, 320.0])
    for floor, kw in (("rough", {}),):
        layers = _two_layers(jnp.asarray(1e3))
        p = np.asarray(jc.layered_floor_profile(np.concatenate([x, xe]), layers, floor, **kw))
        pe = p[-2:]
        tail = pe[1] / (np.log(pe[0] / pe[1]) / 20.0)
        assert abs(2 * (p[:-2] @ wx + tail) - 1.0) < 1e-8, floor


def _fifty(spread, seed=0):
    rng = np.random.default_rng(seed)
    fac = 10.0 ** rng.uniform(-spread, spread, 50)
    hs = rng.uniform(0.5, 1.5, 50)
    hs = hs / hs.sum() * 5.0  # total thickness 5
    return fac, hs


def _stack(fac, hs):
    return (jnp.asarray(hs), jc.Moduli(*(v * jnp.asarray(fac) for v in (M.C11, M.C33, M.C13,
                                                                       M.C55))))


def test_fifty_layers_sum_rule():
    fac, hs = _fifty(1.0)  # moduli over two decades: P(160 h) ~ 1e-10, decaying e^{-0.1 x/h}
    xa, wa = _gl(0.0, 10.0, 40)
    xb, wb = _gl(10.0, 200.0, 95, order=8)
    xq, wq = np.concatenate([xa, xb]), np.concatenate([wa, wb])
    p = np.asarray(jc.layered_floor_profile(xq, _stack(fac, hs), "rough"))
    assert np.all(np.isfinite(p))
    assert abs(2 * p @ wq - 1.0) < 1e-8


def test_fifty_layers_contrast_1e6_finite_and_gradients():
    fac, hs = _fifty(3.0)  # moduli over six decades (contrasts up to 1e6)
    layers = _stack(fac, hs)
    q = jnp.array([1e-9, 1e-3, 1.0, 1e2, 1e5])
    g = np.asarray(jc.layered_transfer(q, layers, "rough"))
    assert np.all(np.isfinite(g)) and abs(g[0] - 1) < 1e-10 and g[-1] == 0.0
    # (this stack is a stiff plate on soft layers: its profile has a tail beyond 1000 h,
    # 1 - G(q) ~ 4e3 (q h)^2, so its sum rule is checked through G(0+) only)
    x0 = jnp.array([0.0])

    def p0(f, h):
        return jc.layered_floor_profile(x0, _stack_traced(f, h), "rough", quad=Q)[0]

    gf, gh = jax.grad(p0, argnums=(0, 1))(jnp.asarray(fac), jnp.asarray(hs))
    gf, gh = np.asarray(gf), np.asarray(gh)
    assert np.all(np.isfinite(gf)) and np.all(np.isfinite(gh))
    # scale invariance: all moduli x s leaves P unchanged -> sum_i f_i dP/df_i = 0;
    # all thicknesses x s gives P/s -> sum_i h_i dP/dh_i = -P
    val = float(p0(jnp.asarray(fac), jnp.asarray(hs)))
    assert abs(np.dot(fac, gf)) < 1e-9 * val
    assert np.dot(hs, gh) == pytest.approx(-val, rel=1e-9)
    # a few components against central differences (relative step 1e-3: the quadrature
    # nodes scale with the moduli in a finite difference, which adds ~1e-13 relative noise)
    f = p0
    for i in (0, 17, 49):
        e = np.zeros(50)
        e[i] = 1e-3 * fac[i]
        fd = (float(f(jnp.asarray(fac + e), jnp.asarray(hs)))
              - float(f(jnp.asarray(fac - e), jnp.asarray(hs)))) / (2 * e[i])
        assert gf[i] * fac[i] == pytest.approx(fd * fac[i], rel=1e-5, abs=1e-9 * val)


def _stack_traced(f, h):
    return h, jc.Moduli(*(v * f for v in (M.C11, M.C33, M.C13, M.C55)))


def test_gradients_floor_stiffness_and_support_moduli():
    x3 = X[::100]
    f = lambda k: jc.floor_profile(x3, 1.0, M, "compliant", floor_stiffness=k, quad=Q)  # noqa
    g = np.asarray(jax.jvp(f, (jnp.asarray(2.0),), (1.0,))[1])
    fd = (np.asarray(f(2.0 + 1e-6)) - np.asarray(f(2.0 - 1e-6))) / 2e-6
    assert np.max(np.abs(g - fd)) < 1e-8 and g[4] > 0  # stiffer bed: higher peak
    fe = lambda E: jc.floor_profile(x3, 1.0, M, "compliant", quad=Q,  # noqa: E731
                                    floor_moduli=jc.isotropic(nu=0.25, E=E))
    g = np.asarray(jax.jvp(fe, (jnp.asarray(0.5),), (1.0,))[1])
    fd = (np.asarray(fe(0.5 + 1e-6)) - np.asarray(fe(0.5 - 1e-6))) / 2e-6
    assert np.max(np.abs(g - fd)) < 1e-8 and g[4] > 0


def test_layered_width_and_smoothing():
    layers = stacked(0.5, [3.0, 1.0])
    x = np.linspace(-3, 3, 61)
    pw = np.asarray(jc.layered_floor_profile(x, layers, "rough", width=40.0))
    pi = np.asarray(jc.layered_floor_profile(x, layers, "rough", quad=Q))
    assert np.max(np.abs(pw - pi)) < 1e-12
    ps = np.asarray(jc.layered_floor_profile(x, layers, "rough", w=0.3, quad=Q))
    assert ps.max() < pi.max()
