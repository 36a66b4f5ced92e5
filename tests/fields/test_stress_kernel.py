"""Tests of the array-level stress engine: jaxlattice._kernel and jaxlattice.coarse_grain."""

from __future__ import annotations

import doctest
import importlib
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial import cKDTree

import jaxlattice  # noqa: F401  (float64)
from jaxlattice.fields import _kernel
from jaxlattice.fields._coarse_grain import (
    DEFAULT_CUTOFF,
    bond_cells,
    grid_points,
    grid_points_3d,
    line_points,
    plane_points,
    stress_from_bonds,
    virial,
)
from jaxlattice.fields._kernel import line_integral, truncated_mass

# the array module (the package attribute ``jaxlattice.fields`` is the public
# ``stress(eq, points, w)``, in jaxlattice.fields)
st = importlib.import_module("jaxlattice.fields._coarse_grain")

TINY = 1e-280  # absolute floor, relative to the kernel peak, for underflowing values


def peak(w, dim):
    return 1.0 / (math.pi ** (dim / 2) * w**dim)


def quad_line_integral(r, r_i, r_ij, w, dim):
    """Reference: adaptive quadrature of the kernel along the bond, scaled to avoid underflow."""
    a = np.asarray(r, float) - np.asarray(r_i, float)
    b = np.asarray(r_ij, float)
    bb = b @ b
    s_min = min(max(-(a @ b) / bb, 0.0), 1.0) if bb > 0 else 0.0
    e_min = np.sum((a + s_min * b) ** 2) / w**2

    def f(s):
        return math.exp(-(np.sum((a + s * b) ** 2) / w**2 - e_min))

    # split at the nearest point (quad mishandles a breakpoint 1e-16 from an end)
    val = sum(
        quad(f, lo, hi, epsabs=0.0, epsrel=1e-13, limit=400)[0]
        for lo, hi in ((0.0, s_min), (s_min, 1.0))
        if hi > lo
    )
    return val * math.exp(-e_min) * peak(w, dim)


def segment_cases(w, dim, rng):
    """(r, r_i, r_ij) for segments near, far from, through and beyond the point."""
    cases = []
    for length in (1.0, 3.0, 0.02 * w, 2e-3 * w, 5e-4 * w):
        for _ in range(2):
            u = rng.normal(size=dim)
            u /= np.linalg.norm(u)
            v = rng.normal(size=dim)
            v -= (v @ u) * u
            v /= np.linalg.norm(v)
            r_i = rng.normal(size=dim)
            b = length * u
            for s in (-2.0, -0.3, 0.0, 0.2, 0.5, 1.0, 1.7, 40.0):  # along the bond
                for dist in (0.0, 0.1 * w, 1.0 * w, 4.0 * w, 12.0 * w, 26.0 * w):
                    cases.append((r_i - s * b + dist * v, r_i, b))
    return cases


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("w", [0.05, 0.3, 1.0, 5.0, 20.0])
def test_line_integral_matches_quadrature(dim, w):
    rng = np.random.default_rng(int(100 * w) + dim)
    cases = segment_cases(w, dim, rng)
    r, r_i, r_ij = (np.array(x) for x in zip(*cases, strict=True))
    got = np.asarray(line_integral(r, r_i, r_ij, w, dim))
    ref = np.array([quad_line_integral(*c, w, dim) for c in cases])
    assert np.all(np.isfinite(got))
    floor = TINY * peak(w, dim)
    big = ref > floor
    rel = np.abs(got[big] - ref[big]) / ref[big]
    assert rel.max() < 1e-10, rel.max()
    assert np.all(np.abs(got[~big] - ref[~big]) <= floor)
    assert big.sum() > 0.6 * big.size  # most cases are tested relatively


def test_line_integral_known_values():
    # point at the midpoint of a bond of length 1, w = 1: 2 erf(1/2) / (2 sqrt(pi))
    v = line_integral(jnp.array([-0.5, 0.0]), jnp.zeros(2), jnp.array([1.0, 0.0]), 1.0, 2)
    assert float(v) == pytest.approx(math.erf(0.5) / math.sqrt(math.pi), rel=1e-14)
    # zero-length bond: the kernel itself
    a = jnp.array([0.3, -0.2, 0.4])
    v = line_integral(a, jnp.zeros(3), jnp.zeros(3), 0.7, 3)
    assert float(v) == pytest.approx(float(_kernel.kernel(a, 0.7, 3)), rel=1e-15)


def test_truncated_line_integral_matches_quadrature():
    rng = np.random.default_rng(5)
    c = 2.5
    for dim in (2, 3):
        for _ in range(40):
            r_i, b = rng.normal(size=dim), 2.0 * rng.normal(size=dim)
            r = r_i + 2.0 * rng.normal(size=dim)
            a = r - r_i
            radius = c * 1.0
            # roots of |a + s b| = radius, clipped to [0, 1]
            qa, qb, qc = b @ b, 2 * a @ b, a @ a - radius**2
            disc = qb * qb - 4 * qa * qc
            ref = 0.0
            if disc > 0:
                lo = max((-qb - math.sqrt(disc)) / (2 * qa), 0.0)
                hi = min((-qb + math.sqrt(disc)) / (2 * qa), 1.0)
                if hi > lo:
                    integrand = lambda s, a=a, b=b: math.exp(-np.sum((a + s * b) ** 2))
                    ref = quad(integrand, lo, hi, epsabs=0, epsrel=1e-13)[0] * peak(1.0, dim)
            got = float(line_integral(r, r_i, b, 1.0, dim, cutoff=c))
            assert got == pytest.approx(ref, rel=1e-11, abs=1e-15)


def test_truncated_mass():
    assert truncated_mass(3.0, 2) == pytest.approx(1 - math.exp(-9), rel=1e-15)
    # 3D: mass of the Gaussian inside radius c, by quadrature of 4 pi r^2 phi(r)
    ref = quad(lambda x: 4 * math.pi * x * x * math.exp(-x * x) / math.pi**1.5, 0, 2.2)[0]
    assert truncated_mass(2.2, 3) == pytest.approx(ref, rel=1e-13)


# ------------------------------------------------------------------------- NaN safety


def nasty_inputs(dim):
    z = np.zeros(dim)
    e = np.eye(dim)[0]
    return [
        (z, z, z),  # coincident point, zero-length bond
        (z, z, e),  # point on r_i
        (-e, z, e),  # point on r_j
        (-0.5 * e, z, e),  # point on the bond
        (z, z, 1e-300 * e),  # denormal-short bond
        (1e-9 * e, z, 1e-12 * e),  # tiny bond near the point
        (1e3 * e, z, e),  # far along the axis: underflows
        (z + 1e3, z, e),  # far off the axis: underflows
        (-30.0 * e, z, 60.0 * e),  # far ends, point near the middle
        (z + 7.0, z, 1e-3 * e),  # exactly at the short-segment switch
    ]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cutoff", [None, 3.0])
def test_no_nan_values_or_gradients(dim, cutoff):
    cases = nasty_inputs(dim)
    r, r_i, r_ij = (jnp.array(np.array(x)) for x in zip(*cases, strict=True))

    def values(r, r_i, r_ij, w):
        return line_integral(r, r_i, r_ij, w, dim, cutoff=cutoff)

    def total(r, r_i, r_ij, w):
        val = values(r, r_i, r_ij, w)
        return jnp.sum(val), val

    # each case depends only on its own row, so this gives per-case gradients: a NaN in
    # one case cannot hide in the sum
    value_and_grad = jax.jit(jax.value_and_grad(total, argnums=(0, 1, 2, 3), has_aux=True))
    for w in (0.05, 1.0, 20.0):
        (_, val), grads = value_and_grad(r, r_i, r_ij, w)
        assert np.all(np.isfinite(np.asarray(val)))
        for g in grads:
            assert np.all(np.isfinite(np.asarray(g)))


def test_stress_no_nan_with_degenerate_bonds():
    r_i = jnp.array([[0.0, 0.0], [1.0, 0.0], [2.0, 2.0]])
    r_j = jnp.array([[0.0, 0.0], [0.0, 0.0], [2.0, 2.0 + 1e-13]])
    f = jnp.array([1.0, -0.5, 2.0])
    pts = jnp.array([[0.0, 0.0], [1.0, 0.0], [50.0, 50.0], [2.0, 2.0]])

    def loss(r_i, r_j, f, pts):
        return jnp.sum(stress_from_bonds(pts, r_i, r_j, f, w=1.0, cutoff=None) ** 2)

    assert np.all(np.isfinite(np.asarray(stress_from_bonds(pts, r_i, r_j, f, cutoff=None))))
    for g in jax.jit(jax.grad(loss, argnums=(0, 1, 2, 3)))(r_i, r_j, f, pts):
        assert np.all(np.isfinite(np.asarray(g)))


def _line_integral_2(r, r_i, b, w):
    return line_integral(r, r_i, b, w, 2)


def _line_integral_3(r, r_i, b, w):
    return line_integral(r, r_i, b, w, 3)


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    h = 1e-6
    for dim, fun in ((2, _line_integral_2), (3, _line_integral_3)):
        # row 0: closed-form branch; row 1: short-segment branch
        r = rng.normal(size=(2, dim))
        r_i = rng.normal(size=(2, dim))
        b = np.array([[1.3], [5e-4]]) * rng.normal(size=(2, dim))
        w = 0.8
        grads = jax.jit(jax.grad(lambda *x, fun=fun: jnp.sum(fun(*x)), argnums=(0, 1, 2, 3)))
        analytic = grads(r, r_i, b, w)
        # central differences in every coordinate of every argument, one batched call
        steps = h * np.eye(dim)[:, None, :]  # (dim, 1, dim)
        f = jax.jit(fun)
        for arg, grad in enumerate(analytic[:3]):
            args = [np.broadcast_to(x, (dim, 2, dim)) for x in (r, r_i, b)]
            plus, minus = list(args), list(args)
            plus[arg], minus[arg] = args[arg] + steps, args[arg] - steps
            fd = (f(*plus, w) - f(*minus, w)) / (2 * h)  # (dim, 2)
            np.testing.assert_allclose(grad, np.asarray(fd).T, rtol=1e-5, atol=1e-9)
        args = [np.broadcast_to(x, (dim, 2, dim)) for x in (r, r_i, b)]
        fd = np.sum(f(*args, w + h)[0] - f(*args, w - h)[0]) / (2 * h)  # same shape: no recompile
        np.testing.assert_allclose(analytic[3], fd, rtol=1e-6, atol=1e-10)


# --------------------------------------------------------------------------- sum rule


def random_bonds(dim, n, seed):
    rng = np.random.default_rng(seed)
    r_i = rng.uniform(-1, 1, size=(n, dim))
    r_j = r_i + rng.uniform(-1, 1, size=(n, dim))
    f = rng.normal(size=(n, dim))  # arbitrary (non-central) force vectors
    return jnp.array(r_i), jnp.array(r_j), jnp.array(f)


@pytest.mark.parametrize("dim", [2, 3])
def test_sum_rule_integral_equals_virial(dim):
    r_i, r_j, f = random_bonds(dim, 5, seed=dim)
    vir = np.asarray(virial(r_i, r_j, f))
    n = 66  # one grid size for every w (one compilation): spacing <= w / 3
    for w in (0.5, 1.0, 2.0):
        half = 2.0 + 6.5 * w  # the field is < 1e-18 of its peak beyond
        x = np.linspace(-half, half, n)
        assert x[1] - x[0] <= w / 3.0
        if dim == 2:
            pts = grid_points(-half, half, -half, half, n, n)
        else:
            pts = grid_points_3d(-half, half, -half, half, -half, half, n, n, n)
        sigma = stress_from_bonds(pts, r_i, r_j, f, w=w, cutoff=None)
        integral = np.asarray(sigma.reshape(-1, dim, dim).sum(axis=0)) * (x[1] - x[0]) ** dim
        err = np.abs(integral - vir).max() / np.abs(vir).max()
        assert err < 1e-8, (w, err)


# ---------------------------------------------------------------------- uniform field


def triangular_patch(width, rows):
    """Positions (rows * width, 2) and nearest-neighbour bonds (i, j) of a triangular patch."""
    r, i = np.meshgrid(np.arange(rows), np.arange(width), indexing="ij")
    pos = np.stack([i + (r % 2) / 2.0, r * math.sqrt(3) / 2.0], axis=-1).reshape(-1, 2)
    pairs = np.array(sorted(cKDTree(pos).query_pairs(1.0 + 1e-9)))
    return pos, pairs


def strained_bond_forces(pos, pairs, eps, k1, k2):
    """Scalar compression-positive forces f = k n.eps.n for compressive strain eps."""
    r_ij = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    n = r_ij / np.linalg.norm(r_ij, axis=1, keepdims=True)
    k = np.where(np.abs(r_ij[:, 1]) < 1e-9, k1, k2)
    return k * np.einsum("ma,ab,mb->m", n, eps, n)


def triangular_moduli(k1, k2):
    s3 = math.sqrt(3)
    return (8 * k1 + k2) / (4 * s3), 3 * s3 * k2 / 4, s3 * k2 / 4, s3 * k2 / 4


@pytest.mark.parametrize(("w", "tol"), [(1.5, 1e-10), (1.0, 2e-5)])
def test_uniform_strain_gives_continuum_stress(w, tol):
    k1, k2 = 1.0, 1.7
    eps = np.array([[0.010, 0.003], [0.003, -0.004]])  # compression positive
    pos, pairs = triangular_patch(48, 56)  # 48 x 47.6 d
    f = strained_bond_forces(pos, pairs, eps, k1, k2)
    r_i, r_j = jnp.array(pos[pairs[:, 0]]), jnp.array(pos[pairs[:, 1]])
    centre = pos.mean(axis=0)
    pts = grid_points(centre[0] - 0.7, centre[0] + 0.7, centre[1] - 0.7, centre[1] + 0.7, 5, 5)
    c11, c33, c13, c55 = triangular_moduli(k1, k2)
    expected = np.array(
        [
            [c11 * eps[0, 0] + c13 * eps[1, 1], 2 * c55 * eps[0, 1]],
            [2 * c55 * eps[0, 1], c13 * eps[0, 0] + c33 * eps[1, 1]],
        ]
    )
    scale = np.abs(expected).max()
    for cutoff in (None, DEFAULT_CUTOFF):
        sigma = np.asarray(stress_from_bonds(pts, r_i, r_j, jnp.array(f), w=w, cutoff=cutoff))
        atol = tol if cutoff is None else max(tol, 1e-6)
        assert np.abs(sigma - expected).max() < atol * scale


def test_uniform_compression_is_positive():
    pos, pairs = triangular_patch(30, 34)
    f = strained_bond_forces(pos, pairs, 0.01 * np.eye(2), 1.0, 1.0)
    assert np.all(f > 0)
    centre = jnp.array(pos.mean(axis=0))[None]
    sigma = stress_from_bonds(centre, pos[pairs[:, 0]], pos[pairs[:, 1]], f, w=1.5)
    lam_plus_mu = 2 * math.sqrt(3) / 4  # lambda = mu = sqrt3 k / 4, sigma = 2 (lambda + mu) e
    np.testing.assert_allclose(np.diag(sigma[0]), 2 * lam_plus_mu * 0.01 * np.ones(2), rtol=1e-9)


# ------------------------------------------------------------------------------ cut-off


def paper_patch_with_random_forces(seed=0):
    pos, pairs = triangular_patch(41, 15)
    rng = np.random.default_rng(seed)
    f = rng.normal(size=len(pairs))
    return jnp.array(pos[pairs[:, 0]]), jnp.array(pos[pairs[:, 1]]), jnp.array(f)


def test_cells_equal_truncated_full_sum():
    """The cell lists only drop exact zeros: same values as visiting every bond."""
    r_i, r_j, f = paper_patch_with_random_forces()
    pts = grid_points(-4.0, 44.0, -4.0, 16.0, 49, 21)  # includes points outside the lattice
    cutoff, w = 3.0, 0.5
    slow = st._full_sum(
        pts.reshape(-1, 2), r_i, r_i - r_j, st.bond_force_vectors(r_i, r_j, f), w, cutoff, 64
    ) / truncated_mass(cutoff, 2)
    assert np.abs(np.asarray(slow)).max() > 0.1
    for subdivide in (1, 2, 3):
        cells = bond_cells(r_i, r_j, w=w, cutoff=cutoff, subdivide=subdivide)
        assert cells.candidates < r_i.shape[0] / 4
        fast = stress_from_bonds(pts, r_i, r_j, f, w=w, cutoff=cutoff, cells=cells)
        np.testing.assert_allclose(fast.reshape(-1, 2, 2), slow, rtol=0, atol=1e-13)


def test_cells_3d_equal_truncated_full_sum_and_default_error():
    rng = np.random.default_rng(1)
    r_i = rng.uniform(0, 8, size=(300, 3))
    r_j = r_i + rng.uniform(-1, 1, size=(300, 3))
    f = rng.normal(size=(300, 3))
    pts = jnp.array(rng.uniform(-3, 11, size=(203, 3)))
    cells = bond_cells(r_i, r_j, w=0.6)
    assert len(cells.shape) == 3 and cells.candidates < 300
    # 50 points per block: 203 = 4 x 50 + 3 exercises the padding of the last block
    k = cells.candidates
    fast = stress_from_bonds(pts, r_i, r_j, f, w=0.6, cells=cells, block_pairs=50 * k)
    truncated = st._full_sum(pts, r_i, r_i - r_j, jnp.array(f), 0.6, DEFAULT_CUTOFF, 50)
    np.testing.assert_allclose(fast, truncated / truncated_mass(DEFAULT_CUTOFF, 3), atol=1e-13)
    # documented error of the default cut-off in 3D: <= ~2 x (1 - P(3/2, c^2)) = 1.7e-8
    full = np.asarray(stress_from_bonds(pts, r_i, r_j, f, w=0.6, cutoff=None))
    err = np.abs(np.asarray(fast) - full).max() / np.abs(full).max()
    assert err < 3 * (1 - truncated_mass(DEFAULT_CUTOFF, 3)) < 1e-6


def test_default_cutoff_error_below_1e6_of_peak():
    """Documented: error <= ~2 x the kernel mass outside the ball (1.6e-9 in 2D; 3D below)."""
    r_i, r_j, f = paper_patch_with_random_forces(seed=2)
    pts = grid_points(-1.0, 41.5, -1.0, 13.0, 86, 29)
    full = np.asarray(stress_from_bonds(pts, r_i, r_j, f, w=1.0, cutoff=None))
    cut = np.asarray(stress_from_bonds(pts, r_i, r_j, f, w=1.0))
    err = np.abs(cut - full).max() / np.abs(full).max()
    assert err < 3 * (1 - truncated_mass(DEFAULT_CUTOFF, 2)) < 1e-6


def test_grad_through_cutoff_stress():
    r_i, r_j, f = paper_patch_with_random_forces(seed=4)
    cells = bond_cells(r_i, r_j, w=1.0, cutoff=DEFAULT_CUTOFF, skin=0.1)
    pts = line_points([5.0, 3.0], [30.0, 6.0], 7)

    @jax.jit
    def loss(r_i, r_j, f, cells):
        return jnp.sum(stress_from_bonds(pts, r_i, r_j, f, cells=cells)[:, 1, 1] ** 2)

    g_ri, g_rj, g_f = jax.grad(loss, argnums=(0, 1, 2))(r_i, r_j, f, cells)
    k, h = 700, 1e-5
    for grad, arg in ((g_ri, 0), (g_rj, 1)):
        for axis in (0, 1):
            args = [r_i, r_j, f]
            plus = [x.at[k, axis].add(h) if n == arg else x for n, x in enumerate(args)]
            minus = [x.at[k, axis].add(-h) if n == arg else x for n, x in enumerate(args)]
            fd = (loss(*plus, cells) - loss(*minus, cells)) / (2 * h)
            assert float(grad[k, axis]) == pytest.approx(float(fd), rel=1e-6, abs=1e-10)
    fd = (loss(r_i, r_j, f.at[k].add(h), cells) - loss(r_i, r_j, f.at[k].add(-h), cells)) / (2 * h)
    assert float(g_f[k]) == pytest.approx(float(fd), rel=1e-6, abs=1e-10)


def test_traced_positions_without_cells_fall_back_to_every_bond():
    r_i, r_j, f = paper_patch_with_random_forces(seed=5)
    pts = jnp.array([[20.0, 6.0], [3.0, 1.0]])
    direct = stress_from_bonds(pts, r_i, r_j, f)
    with pytest.warns(UserWarning, match="cells"):
        jitted = jax.jit(lambda r_i: stress_from_bonds(pts, r_i, r_j, f))(r_i)
    np.testing.assert_allclose(jitted, direct, rtol=0, atol=1e-13)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # forces only traced: cells are built, no warning
        jax.grad(lambda f: stress_from_bonds(pts, r_i, r_j, f)[0, 1, 1])(f)


# ------------------------------------------------------------------- helpers and input


def test_scalar_forces_are_compression_positive_vectors():
    r_i, r_j = jnp.array([[1.0, 1.0], [0.0, 0.0]]), jnp.array([[0.0, 0.0], [0.0, 0.0]])
    vec = st.bond_force_vectors(r_i, r_j, jnp.array([2.0, 1.0]))
    np.testing.assert_allclose(vec, [[math.sqrt(2), math.sqrt(2)], [0.0, 0.0]])
    vir = virial(r_i, r_j, jnp.array([2.0, 1.0]))  # f r_hat r^T = sqrt2 [[1, 1], [1, 1]]
    np.testing.assert_allclose(vir, math.sqrt(2) * np.ones((2, 2)))


def test_point_shapes_and_helpers():
    r_i, r_j, f = random_bonds(3, 4, seed=9)
    plane = plane_points(-1, 1, -2, 2, 0.0, 4, 3)
    assert plane.shape == (3, 4, 3) and np.all(np.asarray(plane[..., 2]) == 0.0)
    s = stress_from_bonds(plane, r_i, r_j, f, w=1.0)
    assert s.shape == (3, 4, 3, 3)
    flat = stress_from_bonds(plane.reshape(-1, 3), r_i, r_j, f, w=1.0)
    np.testing.assert_allclose(s.reshape(-1, 3, 3), flat, atol=1e-15)
    assert grid_points(0, 1, 0, 1, 3, 2).shape == (2, 3, 2)
    assert grid_points_3d(0, 1, 0, 1, 0, 1, 3, 4, 5).shape == (5, 4, 3, 3)
    assert line_points([0, 0, 0], [1, 1, 1], 6).shape == (6, 3)
    empty = stress_from_bonds(plane, r_i[:0], r_j[:0], f[:0])
    assert empty.shape == (3, 4, 3, 3) and not np.any(np.asarray(empty))


def test_bad_input_raises_value_error_naming_parameter():
    r_i, r_j, f = random_bonds(2, 3, seed=0)
    pts = jnp.zeros((2, 2))
    cases = [
        (lambda: stress_from_bonds(pts, r_i, r_j, f, w=0.0), "w"),
        (lambda: stress_from_bonds(pts, r_i, r_j, f, w=-1.0), "w"),
        (lambda: stress_from_bonds(pts, r_i, r_j, f, cutoff=0.0), "cutoff"),
        (lambda: stress_from_bonds(pts, r_i, r_j, f, cutoff=-2.0), "cutoff"),
        (lambda: stress_from_bonds(jnp.zeros((2, 3)), r_i, r_j, f), "points"),
        (lambda: stress_from_bonds(pts, r_i, r_j[:2], f), "r_j"),
        (lambda: stress_from_bonds(pts, jnp.zeros((3, 4)), jnp.zeros((3, 4)), f), "r_i"),
        (lambda: stress_from_bonds(pts, r_i, r_j, f[:2]), "f_ij"),
        (lambda: stress_from_bonds(pts, r_i, r_j, f, block_pairs=0), "block_pairs"),
        (lambda: line_integral(pts, pts, pts, 1.0, 4), "dim"),
        (lambda: line_integral(pts, pts, pts, 1.0, 3), "r"),
        (lambda: line_integral(pts, pts, pts, 0.0, 2), "w"),
        (lambda: line_integral(pts, pts, pts, 1.0, 2, cutoff=0.0), "cutoff"),
        (lambda: truncated_mass(2.0, 1), "dim"),
        (lambda: bond_cells(r_i, r_j, w=1.0, cutoff=1.0, skin=-1.0), "skin"),
        (lambda: bond_cells(r_i, r_j, w=1.0, cutoff=1.0, subdivide=0), "subdivide"),
        (lambda: grid_points(0, 1, 0, 1, 0, 3), "nx"),
        (lambda: line_points([0, 0], [1, 1, 1], 3), "start"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=name):
            call()
    small = bond_cells(r_i, r_j, w=1.0, cutoff=2.0)
    with pytest.raises(ValueError, match="cutoff"):
        stress_from_bonds(pts, r_i, r_j, f, w=1.0, cutoff=3.0, cells=small)
    with pytest.raises(ValueError, match="bonds"):
        stress_from_bonds(pts, r_i[:2], r_j[:2], f[:2], w=1.0, cutoff=2.0, cells=small)


def test_docstring_examples_run():
    for module in (_kernel, st):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0
