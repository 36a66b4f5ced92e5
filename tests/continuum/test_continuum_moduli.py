"""Moduli: closed forms, Born tensor of networks from bond arrays, Kittel, validation, analysis."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice.continuum as jc

S3 = np.sqrt(3.0)


# ---------------------------------------------------------------- networks (plain numpy)
def triangular_bonds(nx, ny, k1, k2):
    """Periodic triangular lattice nx x ny (ny even), spacing 1: each bond once."""
    vecs, ks = [], []
    for _ in range(nx * ny):  # three bonds per site
        vecs += [[1.0, 0.0], [0.5, S3 / 2], [-0.5, S3 / 2]]
        ks += [k1, k2, k2]
    return np.array(vecs), np.array(ks), nx * ny * S3 / 2


def cubic_bonds(n, k1, k2, a=1.0):
    """Periodic simple cubic n^3: 3 nearest and 6 face-diagonal bonds per site."""
    near = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    diag = [[1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]]
    vecs = np.array((near + diag) * n**3, dtype=float) * a
    ks = np.array(([k1] * 3 + [k2] * 6) * n**3, dtype=float)
    return vecs, ks, (n * a) ** 3


def perturbed_network(seed=0, n=12, amp=0.25, cutoff=1.2):
    """Randomly perturbed periodic triangular network (geometry of docs/conventions.md),
    minimum image."""
    rng = np.random.default_rng(seed)
    ny = n
    pos = np.array([[i + 0.5 * (r % 2), r * S3 / 2] for r in range(ny) for i in range(n)])
    pos = pos + rng.uniform(-amp, amp, pos.shape)
    box = np.array([n, ny * S3 / 2])
    vecs = []
    for i in range(len(pos)):
        d = pos[i + 1:] - pos[i]
        d -= box * np.round(d / box)
        dist = np.linalg.norm(d, axis=1)
        vecs.extend(d[dist < cutoff])
    return np.array(vecs), np.ones(len(vecs)), box.prod()


# ---------------------------------------------------------------- closed forms
def test_triangular_moduli_formulas():
    for k1, k2 in ((1.0, 1.0), (1.0, 3.0), (2.5, 0.4)):
        m = jc.triangular_moduli(k1, k2)
        assert float(m.C11) == pytest.approx((8 * k1 + k2) / (4 * S3), rel=1e-14)
        assert float(m.C33) == pytest.approx(3 * S3 * k2 / 4, rel=1e-14)
        assert float(m.C13) == pytest.approx(S3 * k2 / 4, rel=1e-14)
        assert float(m.C55) == pytest.approx(S3 * k2 / 4, rel=1e-14)
        # the documented form
        assert float(m.C11) == pytest.approx(2 / S3 * (k1 + k2 / 8), rel=1e-14)
        assert float(m.C33) == pytest.approx(2 / S3 * 9 * k2 / 8, rel=1e-14)
    m = jc.triangular_moduli(1.0, 1.0)
    assert float(m.lam) == pytest.approx(S3 / 4) and float(m.mu) == pytest.approx(S3 / 4)
    assert float(m.nu) == pytest.approx(0.25) and float(m.kappa) == pytest.approx(2.0)
    # isotropic: C11 = C33, C11 - C13 = 2 C55
    assert float(m.C11 - m.C33) == pytest.approx(0, abs=1e-15)
    assert float(m.C11 - m.C13 - 2 * m.C55) == pytest.approx(0, abs=1e-15)


def test_isotropic_constructor():
    m = jc.isotropic(nu=0.25, E=2.0)
    lam, mu = 2 * 0.25 / (1.25 * 0.5), 2 / 2.5
    assert float(m.C11) == pytest.approx(lam + 2 * mu) and float(m.C13) == pytest.approx(lam)
    assert float(m.nu) == pytest.approx(0.25) and float(m.kappa) == pytest.approx(2.0)
    m2 = jc.isotropic(lam=lam, mu=mu)
    assert all(float(m[k]) == pytest.approx(float(m2[k])) for k in m)
    assert dict(m).keys() == {"C11", "C33", "C13", "C55"} and m.kind == "isotropic"
    # differentiable
    assert np.isfinite(float(jax.grad(lambda nu: jc.isotropic(nu=nu).C11)(0.3)))


def test_cubic_moduli_and_kittel():
    cm = jc.cubic_moduli(1.0, 1.0)
    assert float(cm.C11) == 3.0 and float(cm.C12) == 1.0 and float(cm.C44) == 1.0
    assert float(cm.anisotropy) == pytest.approx(1.0)
    iso = cm.to_isotropic()
    assert float(iso.lam) == 1.0 and float(iso.mu) == 1.0 and float(iso.nu) == pytest.approx(0.25)
    cm = jc.cubic_moduli(2.0, 0.5, spacing=2.0)
    assert float(cm.C11) == pytest.approx(1.5) and float(cm.C44) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="not isotropic"):
        cm.to_isotropic()
    # the Kittel-isotropic cubic lattice as a 3D continuum (lam = mu = k/a, nu = 1/4)
    r = np.linspace(0.0, 2.0, 5)
    a = np.asarray(jc.floor_profile(r, 1.0, jc.cubic_moduli(1.0, 1.0), "rough", dim=3))
    b = np.asarray(jc.floor_profile(r, 1.0, jc.isotropic(nu=0.25), "rough", dim=3))
    assert np.max(np.abs(a - b)) < 1e-14 and a[0] == pytest.approx(0.6917, abs=1e-4)
    with pytest.raises(ValueError, match="not isotropic"):
        jc.floor_profile(r, 1.0, cm, "rough", dim=3)


# ---------------------------------------------------------------- Born tensor from bonds
def test_born_triangular_matches_closed_form():
    for k1, k2 in ((1.0, 1.0), (1.0, 3.0), (0.7, 0.2)):
        r, k, area = triangular_bonds(6, 4, k1, k2)
        C = np.asarray(jc.born_moduli(r, k, area))
        m = jc.triangular_moduli(k1, k2)
        mm = jc.moduli_from_tensor(C)
        for key in ("C11", "C33", "C13", "C55"):
            assert float(mm[key]) == pytest.approx(float(m[key]), rel=1e-13)
        assert abs(C[0, 0, 0, 1]) < 1e-14 and abs(C[1, 1, 1, 0]) < 1e-14  # orthotropic
        V = np.asarray(jc.voigt(C))
        assert V.shape == (3, 3) and np.allclose(V, V.T)


def test_born_cubic_matches_closed_form_and_kittel():
    for k1, k2 in ((1.0, 1.0), (1.0, 0.3), (0.5, 2.0)):
        r, k, vol = cubic_bonds(3, k1, k2)
        C = np.asarray(jc.born_moduli(r, k, vol))
        cm = jc.cubic_from_tensor(C)
        assert float(cm.C11) == pytest.approx(k1 + 2 * k2, rel=1e-13)
        assert float(cm.C12) == pytest.approx(k2, rel=1e-13)
        assert float(cm.C44) == pytest.approx(k2, rel=1e-13)
        # cubic symmetry: all three axes alike
        assert C[0, 0, 0, 0] == pytest.approx(C[2, 2, 2, 2]) and C[0, 0, 1, 1] == pytest.approx(
            C[1, 1, 2, 2])
        # Kittel: C11 - C12 = 2 C44 iff k1 = k2 (isotropy)
        gap = float(cm.C11 - cm.C12 - 2 * cm.C44)
        assert (abs(gap) < 1e-13) == (k1 == k2)
        assert gap == pytest.approx(k1 - k2, abs=1e-13)


def test_kittel_isotropy_numerically_by_rotation():
    # isotropic iff the tensor is invariant under any rotation: rotate by 30 deg about z
    th = np.pi / 6
    Rm = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    for k2, iso in ((1.0, True), (0.3, False)):
        r, k, vol = cubic_bonds(2, 1.0, k2)
        C = np.asarray(jc.born_moduli(r, k, vol))
        Cr = np.asarray(jc.born_moduli(r @ Rm.T, k, vol))
        assert (np.max(np.abs(Cr - C)) < 1e-13) == iso


def test_born_perturbed_network_symmetries():
    r, k, area = perturbed_network()
    C = np.asarray(jc.born_moduli(r, k, area))
    # full (Cauchy) symmetry of central springs without prestress
    for perm in ((1, 0, 2, 3), (2, 3, 0, 1), (0, 2, 1, 3)):
        assert np.max(np.abs(C - C.transpose(perm))) < 1e-14
    m = jc.moduli_from_tensor(C)
    assert float(m.C13) == pytest.approx(float(m.C55), rel=1e-14)  # Cauchy relation
    jc.as_moduli(m)  # positive definite
    # close to the triangular lattice (about 3.3 bonds/site inside c_max = 1.2 vs 3)
    assert 0.5 < float(m.C11) / float(jc.triangular_moduli(1, 1).C11) < 2.0
    # differentiable with respect to bond vectors and constants
    g = jax.grad(lambda kk: jc.born_moduli(r, kk, area)[0, 0, 0, 0])(jnp.asarray(k))
    assert np.allclose(np.asarray(g), r[:, 0] ** 4 / (r ** 2).sum(1) / area)


# ---------------------------------------------------------------- validation
def test_clear_errors():
    m = jc.isotropic(nu=0.25)
    x = np.zeros(3)
    with pytest.raises(ValueError, match="floor must be one of 'rough', 'frictionless'"):
        jc.floor_profile(x, 1.0, m, floor="sticky")
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        jc.floor_profile(x, -1.0, m)
    with pytest.raises(ValueError, match="dim must be one of 2, 3"):
        jc.floor_profile(x, 1.0, m, dim=4)
    with pytest.raises(ValueError, match="positive definite"):
        jc.floor_profile(x, 1.0, {"C11": 1.0, "C33": 1.0, "C13": 2.0, "C55": 1.0})
    with pytest.raises(ValueError, match="positive definite"):
        jc.layered_floor_profile(x, [(1.0, {"C11": 1.0, "C33": -1.0, "C13": 0.0, "C55": 1.0})])
    with pytest.raises(ValueError, match="nu must satisfy"):
        jc.isotropic(nu=0.5)
    with pytest.raises(ValueError, match="k_oblique must be finite and > 0"):
        jc.triangular_moduli(1.0, 0.0)
    with pytest.raises(ValueError, match="layer thickness must be finite and > 0"):
        jc.layered_floor_profile(x, [(1.0, m), (0.0, m)])
    with pytest.raises(ValueError, match="floor_stiffness"):
        jc.floor_profile(x, 1.0, m, floor="compliant")
    with pytest.raises(ValueError, match="floor_stiffness is only used"):
        jc.floor_profile(x, 1.0, m, floor="rough", floor_stiffness=1.0)
    with pytest.raises(ValueError, match="k_z"):
        jc.floor_profile(x, 1.0, m, floor="compliant", floor_stiffness=(1.0, 0.0))
    with pytest.raises(ValueError, match="width must be finite and > 0"):
        jc.floor_profile(x, 1.0, m, width=-2.0)
    with pytest.raises(ValueError, match="w must be finite and >= 0"):
        jc.floor_profile(x, 1.0, m, w=-0.1)
    with pytest.raises(ValueError, match="method must be one of"):
        jc.floor_profile(x, 1.0, m, method="magic")
    with pytest.raises(ValueError, match="method='closed' needs isotropic"):
        jc.floor_profile(x, 1.0, jc.triangular_moduli(1, 2), method="closed")
    with pytest.raises(ValueError, match="moduli must be a Moduli"):
        jc.floor_profile(x, 1.0, 3.0)
    with pytest.raises(ValueError, match="layers must be a non-empty sequence"):
        jc.layered_floor_profile(x, [])
    with pytest.raises(ValueError, match=r"layers\[0\] must be a \(thickness, moduli\) pair"):
        jc.layered_floor_profile(x, [m])
    with pytest.raises(ValueError, match="bond_vectors must have shape"):
        jc.born_moduli(np.ones(3), np.ones(3), 1.0)
    with pytest.raises(ValueError, match="k_ratio must be finite and > 0"):
        jc.anisotropic_floor_profile(x, 1.0, -2.0)
    with pytest.raises(ValueError, match="quad must be"):
        jc.floor_profile(x, 1.0, m, quad=(50.0, 0, 16))


def test_validation_is_skipped_under_tracing():
    # tracers cannot be checked in Python: no error, the computation just runs
    f = jax.jit(lambda h: jc.floor_profile(jnp.zeros(1), h, jc.isotropic(nu=0.25))[0])
    assert float(f(1.0)) == pytest.approx(0.81052, abs=1e-4)


# ---------------------------------------------------------------- analysis helpers
def test_analysis_helpers():
    x = np.linspace(-5, 5, 10001)
    p = np.asarray(jc.flamant(x, 1.0))
    assert float(jc.peak_height(x, p)) == pytest.approx(2 / np.pi, rel=1e-12)
    assert float(jc.fwhm(x, p)) == pytest.approx(2 * np.sqrt(np.sqrt(2) - 1), abs=1e-6)
    assert not jc.is_double_peaked(x, p)
    assert np.allclose(jc.peak_positions(x, p), [0.0], atol=1e-9)
    # a profile that does not fall to half maximum inside the grid: NaN
    assert np.isnan(float(jc.fwhm(x[4500:5500], p[4500:5500])))
    # two peaks
    m = jc.triangular_moduli(1.0, 10.0)
    p2 = np.asarray(jc.half_plane_profile(x, 1.0, m))
    assert jc.is_double_peaked(x, p2)
    assert np.allclose(jc.peak_positions(x, p2), [-np.sqrt(0.2), np.sqrt(0.2)], atol=1e-7)
    assert float(jc.peak_height(x, p2)) == pytest.approx(  # parabola through 3 samples
        float(jc.half_plane_profile(np.sqrt(0.2), 1.0, m)), rel=1e-7)
    # differentiable w.r.t. the samples; jit-able
    g = jax.grad(lambda s: jc.fwhm(jnp.asarray(x), s * jnp.asarray(p)))(1.0)
    assert abs(float(g)) < 1e-9  # scaling the profile does not change its width
    assert float(jax.jit(jc.fwhm)(x, p)) == pytest.approx(float(jc.fwhm(x, p)))
    with pytest.raises(ValueError, match="same length"):
        jc.peak_positions(x, p[:-1])


def test_frictionless_ripples_do_not_count_as_peaks():
    x = np.linspace(-6, 6, 2401)
    p = np.asarray(jc.floor_profile(x, 1.0, jc.isotropic(nu=0.25), "frictionless"))
    assert not jc.is_double_peaked(x, p)  # the tails rise back to 0 after the tensile dip
    assert len(jc.peak_positions(x, p, min_height=0.0)) > 1  # ... which a zero threshold sees
