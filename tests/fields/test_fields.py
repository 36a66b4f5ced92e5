"""Tests of jaxlattice.fields (stress of an equilibrium, floor profiles, force distributions)
and jaxlattice.figures (smoke test)."""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl  # float64
from jaxlattice import continuum as jc
from jaxlattice.fields import _fields as F
from jaxlattice.network import HORIZONTAL

SQ3 = math.sqrt(3.0)


def scene(width=15, layers=7, **sections):
    data = {"lattice": {"width": width, "layers": layers}, "solver": {"method": "linear"}}
    for key, val in sections.items():
        data[key] = {**data.get(key, {}), **val}
    return jl.load_scene(data)


@pytest.fixture(scope="module")
def eq_small():
    """Harmonic 15 x 7, unit load, no gravity."""
    return jl.solve(scene())


@pytest.fixture(scope="module")
def eq_gravity():
    """Harmonic 15 x 7, unit load and gravity 0.1 per free particle."""
    return jl.solve(scene(load={"gravity": 0.1}))


@pytest.fixture(scope="module")
def eq_mid():
    """Harmonic 31 x 11 (h = 8.66), unit load: the floor-route comparison."""
    return jl.solve(scene(31, 11))


@pytest.fixture(scope="module")
def eq_cubic():
    return jl.solve("cubic-small")  # 11 x 11 x 5, h = 4


def virial_numpy(eq):
    pos = np.asarray(eq.positions)
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    r = pos[bi] - pos[bj]
    f = np.asarray(eq.bond_force)[:, None] * r / np.linalg.norm(r, axis=1, keepdims=True)
    return np.einsum("ba,bc->ac", f, r)


# ------------------------------------------------------------------------------ stress


def test_stress_integrates_to_virial_2d(eq_small):
    # sum rule int sigma d^2r = sum_bonds f_{i/j} (x) r_ij, for w = 0.7 and 1.5; the grid
    # (spacing 0.2) covers the lattice plus 6.5 w (the cut kernel reaches 4.5 w)
    pos = np.asarray(eq_small.positions)
    expect = virial_numpy(eq_small)
    for w in (0.7, 1.5):
        pad, step = 6.5 * w, 0.2
        xs = np.arange(pos[:, 0].min() - pad, pos[:, 0].max() + pad, step)
        zs = np.arange(pos[:, 1].min() - pad, pos[:, 1].max() + pad, step)
        Z, X = np.meshgrid(zs, xs, indexing="ij")
        s = np.asarray(F.stress(eq_small, np.stack([X, Z], -1), w=w))
        got = s.sum(axis=(0, 1)) * step**2
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-8 * np.abs(expect).max())
    assert expect[1, 1] > 0 and np.allclose(expect, expect.T)  # compressive, symmetric


def test_stress_integrates_to_virial_3d():
    eq = jl.solve(jl.load_scene({"lattice": {"kind": "cubic", "width": 4, "depth": 3,
                                             "layers": 3}, "solver": {"method": "linear"}}))
    pos = np.asarray(eq.positions)
    w, step = 1.0, 0.3
    axes = [np.arange(pos[:, k].min() - 6.5 * w, pos[:, k].max() + 6.5 * w, step)
            for k in range(3)]
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    s = np.asarray(F.stress(eq, np.stack([X, Y, Z], -1), w=w))
    got = s.sum(axis=(0, 1, 2)) * step**3
    expect = virial_numpy(eq)
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-8 * np.abs(expect).max())


def test_uniform_strain_gives_continuum_stress():
    # bond forces of a uniform strain eps on a triangular lattice with K1 = 1, K2 = 2:
    # f = -k L (n.eps.n) (compression positive); far from the edges the coarse-grained
    # stress is -(C : eps) with the moduli of docs/continuum.md (triangular_moduli)
    k1, k2 = 1.0, 2.0
    eq = jl.solve(scene(25, 15, springs={"k_horizontal": k1, "k_oblique": k2}))
    pos = np.asarray(eq.positions)
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    r = pos[bi] - pos[bj]
    L = np.linalg.norm(r, axis=1)
    n = r / L[:, None]
    eps = np.array([[-2e-3, 0.7e-3], [0.7e-3, -1e-3]])
    k = np.where(np.asarray(eq.model.family) == HORIZONTAL, k1, k2)
    f = -k * L * np.einsum("ba,ac,bc->b", n, eps, n)
    strained = dataclasses.replace(eq, bond_force=jnp.asarray(f))
    m = jc.triangular_moduli(k1, k2)
    C11, C33, C13, C55 = (float(m[key]) for key in ("C11", "C33", "C13", "C55"))
    sxx = -(C11 * eps[0, 0] + C13 * eps[1, 1])
    szz = -(C13 * eps[0, 0] + C33 * eps[1, 1])
    sxz = -2 * C55 * eps[0, 1]
    expect = np.array([[sxx, sxz], [sxz, szz]])
    centre = pos.mean(axis=0)
    pts = centre + np.array([[0.0, 0.0], [0.3, 0.2], [-0.25, 0.4]])  # any point in the cell
    s = np.asarray(F.stress(strained, pts, w=1.5))
    for got in s:
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-7 * np.abs(expect).max())
    assert sxx > 0 and szz > 0  # compression is positive


def test_stress_compression_positive_under_load(eq_small):
    x0, z_top = np.asarray(eq_small.load_position)
    s = np.asarray(F.stress(eq_small, np.array([[x0, z_top - 2.0]]), w=1.0))
    assert s[0, 1, 1] > 0.05 and s.shape == (1, 2, 2)


def test_stress_any_point_shape_and_cutoff(eq_small):
    pts = np.random.default_rng(0).uniform([0, 0], [14, 5.2], (3, 4, 2))
    a = np.asarray(F.stress(eq_small, pts, w=1.0))
    b = np.asarray(F.stress(eq_small, pts.reshape(-1, 2), w=1.0, cutoff=None))
    assert a.shape == (3, 4, 2, 2)
    np.testing.assert_allclose(a.reshape(-1, 2, 2), b, rtol=0, atol=1e-8 * np.abs(b).max())


def test_stress_jit_vmap_grad():
    sc = scene(9, 4)
    eq = jl.solve(sc)
    pts = np.array([[4.0, 1.0], [3.5, 2.0]])
    eager = np.asarray(F.stress(eq, pts))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no full-sum fallback: cells come from the scene
        jitted = jax.jit(lambda e: F.stress(e, pts))(eq)
        np.testing.assert_allclose(jitted, eager, rtol=1e-13, atol=1e-15)

        def szz(k):
            return F.stress(jl.equilibrium(sc, {"k_oblique": k}), pts)[:, 1, 1].sum()

        g = jax.grad(szz)(1.0)
        h = 1e-5
        fd = (szz(1.0 + h) - szz(1.0 - h)) / (2 * h)
        assert abs(g - fd) < 1e-7 * max(abs(fd), 1e-3)
        ks = jnp.array([0.5, 1.0, 2.0])
        batch = jax.vmap(lambda k: F.stress(jl.equilibrium(sc, {"k_oblique": k}), pts))(ks)
        assert batch.shape == (3, 2, 2, 2)
        np.testing.assert_allclose(batch[1], eager, rtol=1e-10, atol=1e-13)
        per_point = jax.vmap(lambda p: F.stress(eq, p))(jnp.asarray(pts))
        np.testing.assert_allclose(per_point, eager, rtol=1e-13, atol=1e-15)
    # positions: the full sum (cutoff=None) is differentiable in the bond ends
    r_i, r_j, f_ij = eq.bond_geometry()
    from jaxlattice.fields import stress_from_bonds

    g = jax.grad(lambda d: stress_from_bonds(pts, r_i + d, r_j, f_ij, cutoff=None)
                 [:, 1, 1].sum())(jnp.zeros_like(r_i))
    assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.abs(g).max()) > 0


def test_bond_cells_cached(eq_small):
    a = F.bond_cells_for(eq_small, 1.0)
    b = F.bond_cells_for(eq_small, 1.0)
    assert a is b and F.bond_cells_for(eq_small, 2.0) is not a


# ----------------------------------------------------------------------- floor profiles


def test_reaction_profile_integrates_to_load_plus_weight(eq_gravity):
    n_free = eq_gravity.model.n_particles - len(eq_gravity.floor_x)  # rough floor held
    total = 1.0 + 0.1 * n_free
    assert abs(float(np.sum(eq_gravity.floor_reaction_z)) - total) < 1e-10
    x = np.arange(-30.0, 30.0 + 1e-9, 0.05)
    for w in (0.5, 1.0, 2.0):
        p = F.floor_profiles(eq_gravity, x, w)["reactions"]
        integral = float(np.sum(p.sigma) * 0.05)
        assert abs(integral - float(np.sum(eq_gravity.floor_reaction_z))) < 1e-12 * total
        np.testing.assert_allclose(p.scaled, eq_gravity.height * p.sigma)
        np.testing.assert_allclose(p.x_over_h, x / eq_gravity.height)


def test_vertical_force_through_cut_is_load_plus_weight_above(eq_gravity):
    z_rows = np.unique(np.round(np.asarray(eq_gravity.positions)[:, 1], 9))
    z_cut = 0.5 * (z_rows[1:] + z_rows[:-1])
    pz = np.asarray(eq_gravity.positions)[:, 1]
    expect = [1.0 + 0.1 * np.sum(pz > z) for z in z_cut]
    got = np.asarray(F.vertical_force_through_cut(eq_gravity, z_cut))
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-10)
    assert float(F.vertical_force_through_cut(eq_gravity, -0.1)) == 0.0


def test_bulk_profile_sum_rule_kernel_cut_by_floor(eq_gravity, eq_small):
    # int sigma_zz(x, z) dx = m(z) sum R_z exactly; without gravity m has the erf form
    x = np.arange(-30.0, 30.0 + 1e-9, 0.1)
    for eq in (eq_small, eq_gravity):
        total = float(np.sum(eq.floor_reaction_z))
        for w, hgt in ((1.0, 0.0), (1.0, 0.6), (2.0, 2.0)):
            raw = np.asarray(F.bulk_floor_profile(eq, x, w, hgt, normalise=False))
            m = float(F.kernel_mass_inside(eq, hgt, w))
            assert abs(np.sum(raw) * 0.1 - m * total) < 1e-8 * total
            norm = np.asarray(F.bulk_floor_profile(eq, x, w, hgt))
            assert abs(np.sum(norm) * 0.1 - total) < 1e-8 * total
    h = eq_small.height
    for w, z in ((1.0, 0.0), (1.0, 2.0), (0.5, 1.3)):
        m = float(F.kernel_mass_inside(eq_small, z, w))
        assert abs(m - 0.5 * (math.erf(z / w) - math.erf((z - h) / w))) < 1e-13
    assert abs(float(F.kernel_mass_inside(eq_small, 0.0, 1.0)) - 0.5) < 1e-12


@pytest.mark.parametrize("w", [1.0, 2.0])
def test_bulk_and_reaction_routes_agree_within_bound(eq_mid, w):
    x = np.linspace(-15.0, 15.0, 241)
    both = F.floor_profiles(eq_mid, x, w)
    react, bulk = both["reactions"].sigma, both["bulk"].sigma
    diff = np.abs(bulk - react).max() / react.max()
    bound = F.bulk_floor_bound(w, eq_mid.height)
    assert diff < bound, (diff, bound)
    # measured: 0.051 (w = d, bound 0.073), 0.098 (w = 2 d, bound 0.130) at h = 8.66
    assert diff > 0.2 * bound  # the bound is not vacuous
    # the raw bulk at the floor row is about half the floor stress: the kernel is cut
    raw = np.asarray(F.bulk_floor_profile(eq_mid, x, w, normalise=False))
    assert abs(raw.sum() / bulk.sum() - 0.5) < 1e-3


def test_bulk_and_reaction_routes_agree_3d(eq_cubic):
    x = np.stack([np.linspace(-5.0, 5.0, 81), np.zeros(81)], axis=1)
    react = np.asarray(jl.floor_profile(eq_cubic, x, 1.0))
    bulk = np.asarray(F.bulk_floor_profile(eq_cubic, x, 1.0))
    diff = np.abs(bulk - react).max() / react.max()
    assert diff < F.bulk_floor_bound(1.0, eq_cubic.height, dim=3)  # 0.232 < 0.265


def test_floor_map_3d_integrates_to_load(eq_cubic):
    step = 0.25
    g = np.arange(-13.0, 13.0 + 1e-9, step)
    m = F.floor_map(eq_cubic, g, g, w=1.0)
    assert m.shape == (len(g), len(g))
    assert abs(m.sum() * step**2 - 1.0) < 1e-12
    i0 = len(g) // 2
    assert m[i0, i0] == m.max()  # peak under the load
    np.testing.assert_allclose(m, m.T, atol=1e-12)  # x <-> y symmetry of the cubic slab
    with pytest.raises(ValueError, match="3D"):
        F.floor_map(jl.solve(scene()), g, g)


def test_response_is_loaded_minus_unloaded(eq_gravity):
    unloaded = jl.solve(jl.replace(eq_gravity.scene, load={"force": 0.0}))
    loaded = eq_gravity
    r = F.response(loaded, unloaded)
    assert abs(float(np.sum(r.floor_reaction_z)) - 1.0) < 1e-10
    pts = np.array([[7.0, 1.0], [6.5, 3.0]])
    np.testing.assert_allclose(
        F.stress(r, pts), np.asarray(F.stress(loaded, pts)) - np.asarray(F.stress(unloaded, pts)),
        rtol=0, atol=1e-12 * float(np.abs(F.stress(loaded, pts)).max()))
    # the response is carried through every cut: vertical force = load
    z = np.array([0.4, 2.0, 3.5])
    np.testing.assert_allclose(F.vertical_force_through_cut(r, z), 1.0, atol=1e-10)
    x = np.linspace(-8.0, 8.0, 33)
    np.testing.assert_allclose(jl.floor_profile(r, x), jl.response_profile(loaded, unloaded, x),
                               atol=1e-14)


# ------------------------------------------------------------------- force distributions


def test_force_distribution_layers_carry_the_load(eq_small, eq_gravity):
    L, W = eq_small.model.n_layers, 15
    prof = F.force_distribution(eq_small, range(L))
    assert set(prof) == set(range(L))
    for n, p in prof.items():
        assert np.all(np.diff(p.x) >= 0)
        np.testing.assert_allclose(p.magnitude, np.abs(p.force))
        if n == 0:  # the top row's own horizontal bonds
            assert len(p.x) == W - 1 and np.all(p.family == HORIZONTAL)
            continue
        assert len(p.x) == 3 * W - 2  # W - 1 horizontal + 2 W - 1 oblique
        assert abs(p.up.sum() - 1.0) < 1e-12  # the load crosses every cut between rows
    # with gravity: load + weight of the rows above the cut
    for n, p in F.force_distribution(eq_gravity, [1, 3, 6]).items():
        assert abs(p.up.sum() - (1.0 + 0.1 * W * n)) < 1e-10
    # the bonds under the load: each oblique bond below the loaded particle carries 1/sqrt3
    top = prof[1]
    assert abs(top.magnitude.max() - 1 / SQ3) < 0.05
    with pytest.raises(ValueError, match="depth"):
        F.force_distribution(eq_small, [L])


def test_force_statistics(eq_small):
    st = F.force_statistics(eq_small, bins=30)
    assert abs(st.values.mean() - 1.0) < 1e-12
    assert abs(np.sum(st.density * np.diff(st.edges)) - 1.0) < 1e-12
    assert abs(st.moments[2] - (1.0 + st.std**2)) < 1e-12
    assert 0.0 < st.fraction_tail < st.fraction_strong < 0.5  # a few strong bonds
    assert st.skewness > 1.0  # broad tail of strong forces
    n_free_bonds = int(np.sum(F._moving_bonds(eq_small)))
    assert st.n == n_free_bonds  # the 14 floor-floor bonds of the rough floor are left out


def test_chain_length_straight_chain():
    # a synthetic equilibrium: only the bonds of one lattice line (from the load down to
    # the left) carry force, so there is exactly one chain, of layers - 1 bonds
    eq = jl.solve(scene(15, 7))
    pos = np.asarray(eq.positions)
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    r = pos[bi] - pos[bj]
    x0, z0 = np.asarray(eq.load_position)
    direction = np.array([0.5, SQ3 / 2])  # up-right: the line through the load
    mid = 0.5 * (pos[bi] + pos[bj]) - np.array([x0, z0])
    on_line = (np.abs(np.abs(r @ direction) - 1.0) < 1e-9) & \
        (np.abs(mid[:, 0] * direction[1] - mid[:, 1] * direction[0]) < 1e-9)
    f = np.where(on_line, 1.0, 1e-3)
    c = F.chain_lengths(dataclasses.replace(eq, bond_force=jnp.asarray(f)))
    assert c.n_strong == int(on_line.sum()) == 6
    assert len(c.chains) == 1 and abs(c.mean_length - 6.0) < 1e-12


def test_chain_length_regular_longer_than_random():
    # the paper: the random network's force chains are shorter
    reg = jl.solve(scene(21, 9))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # floppy particles dropped from the random network
        rnd = jl.solve(jl.load_scene({"lattice": {"kind": "random", "width": 21, "layers": 9,
                                                  "amplitude": 0.25, "cutoff": 1.2, "seed": 0},
                                      "solver": {"method": "linear"}}))
    a, b = F.chain_lengths(reg), F.chain_lengths(rnd)
    # measured: 6.14 d (regular) vs 3.49 d (random); 41 x 15: 10.2 d vs 4.4-5.9 d (6 seeds)
    assert a.mean_length > 1.4 * b.mean_length
    assert a.mean_chain_length > b.mean_chain_length


# ------------------------------------------------------------------------------ figures


def test_scene_figures_write_files(tmp_path, eq_small):
    import matplotlib

    matplotlib.use("Agg")
    from jaxlattice.app.figures import scene_figures

    paths = scene_figures(eq_small, str(tmp_path))
    names = {p.split("/")[-1] for p in paths}
    for stem in ("force_chains_centre", "force_depths", "stress_map", "floor_profile"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)


def test_docstring_examples_run():
    result = doctest.testmod(importlib.import_module("jaxlattice.fields._fields"))
    assert result.failed == 0 and result.attempted > 0
