"""Stability at the extremes: each case gives a finite answer that satisfies the
sum rule, or stops with a clear status and message. Batched and sharded sweeps."""

import os
import subprocess
import sys
import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl

BASE = {"lattice": {"width": 21, "layers": 8}}


def _finite_and_balanced(eq, total=1.0, rtol=1e-8):
    assert np.all(np.isfinite(eq.floor_reaction_z))
    assert np.all(np.isfinite(eq.bond_force))
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), total, rtol=rtol)


@pytest.mark.parametrize("ratio", [1e-3, 1e-1, 1e1, 1e3])
def test_anisotropy_extremes(ratio):
    scene = {**BASE, "springs": {"k_horizontal": 1.0, "k_oblique": ratio}}
    eq = jl.solve(scene, method="linear")
    assert eq.status == "converged"
    _finite_and_balanced(eq, rtol=1e-10)
    lb = jl.solve(scene, method="lbfgs", tol=1e-8, max_steps=20000)
    assert lb.status in ("converged", "stalled", "max_steps"), lb.message
    assert np.all(np.isfinite(lb.floor_reaction_z))
    if lb.status == "converged":
        err = np.max(np.abs(lb.floor_reaction_z - eq.floor_reaction_z))
        assert err < 1e-4 * np.max(np.abs(eq.floor_reaction_z))


@pytest.mark.parametrize("contrast", [1e-3, 1e3])
def test_layer_contrast_extremes(contrast):
    factors = [1.0, contrast] * 4
    eq = jl.solve({**BASE, "springs": {"layer_factors": factors}}, method="linear")
    assert eq.status == "converged"
    _finite_and_balanced(eq, rtol=1e-10)
    cg = jl.solve({**BASE, "springs": {"layer_factors": factors}}, method="cg", tol=1e-9,
                  max_steps=50000)
    assert cg.status == "converged", cg.message
    rel = np.max(np.abs(cg.floor_reaction_z - eq.floor_reaction_z)) / eq.floor_reaction_z.max()
    assert rel < 1e-6


@pytest.mark.parametrize("force", [1e-9, 1e-6, 1e-3, 1.0])
def test_load_range_linear_regime(force):
    lin = jl.solve({**BASE, "load": {"force": force}}, method="linear")
    _finite_and_balanced(lin, total=force, rtol=1e-10)
    unit = jl.solve(BASE, method="linear")
    np.testing.assert_allclose(lin.floor_reaction_z / force, unit.floor_reaction_z,
                               rtol=1e-10, atol=1e-13)
    full = jl.solve({**BASE, "springs": {"linear": False}, "load": {"force": force}},
                    tol=1e-9)
    assert full.status == "converged", full.message
    _finite_and_balanced(full, total=force, rtol=1e-6)
    if force <= 1e-6:  # the linear regime keeps its relative accuracy at tiny loads
        rel = np.max(np.abs(full.floor_reaction_z / force - unit.floor_reaction_z))
        assert rel < 1e-6


def test_nearly_floppy_random_network():
    scene = {"lattice": {"kind": "random", "width": 21, "layers": 8, "cutoff": 1.13,
                         "seed": 3}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jl.FloppyWarning)
        lin = jl.solve(scene, method="linear")
        lb = jl.solve(scene, tol=1e-8, precondition="jacobi")
    _finite_and_balanced(lin, rtol=1e-10)
    assert lb.status in ("converged", "stalled"), lb.message
    assert np.all(np.isfinite(lb.floor_reaction_z))


def test_one_sided_contacts_open_under_bare_point_load():
    eq = jl.solve({**BASE, "springs": {"law": "one-sided"}}, tol=1e-9)
    assert eq.status in ("converged", "diverged", "stalled"), eq.message
    if eq.status == "converged":
        assert int(np.sum(eq.bond_open)) > 0  # contacts open under the load
        assert np.min(eq.bond_force) >= 0
        _finite_and_balanced(eq, rtol=1e-6)


def test_float32_reports_accuracy_reached():
    eq = jl.solve({**BASE, "solver": {"dtype": "float32"}}, tol=1e-9)
    assert eq.status in ("converged", "stalled")
    assert np.all(np.isfinite(eq.floor_reaction_z))
    assert float(eq.residual) < 1e-3  # how far float32 got is reported, and it is close


def test_sweep_matches_serial_loop():
    ks = jnp.array([0.25, 1.0, 4.0, 16.0])
    out = jl.sweep(BASE, {"k_oblique": ks}, method="cg", tol=1e-11)
    serial = np.stack([jl.solve(BASE, {"k_oblique": float(k)}, method="cg",
                                tol=1e-11).floor_reaction_z for k in ks])
    np.testing.assert_allclose(out.floor_reaction_z, serial, atol=1e-9)
    assert list(out.status) == ["converged"] * 4
    with pytest.raises(ValueError, match="same leading batch axis"):
        jl.sweep(BASE, {"k_oblique": ks, "k_horizontal": ks[:2]})


SHARDED = r"""
import jax, jax.numpy as jnp, numpy as np, jaxlattice as jl
assert len(jax.devices()) == 4, jax.devices()
sc = {"lattice": {"width": 15, "layers": 6}, "solver": {"tol": 1e-10}}
ks = jnp.geomspace(0.25, 4.0, 8)
a = jl.sweep(sc, {"k_oblique": ks}, devices="all")
assert "batch" in str(a.floor_reaction_z.sharding)
ser = np.stack([jl.solve(sc, {"k_oblique": float(k)}).floor_reaction_z for k in ks])
print(float(np.abs(np.asarray(a.floor_reaction_z) - ser).max()))
"""


def test_sharded_sweep_on_forced_host_devices():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4 "
           + os.environ.get("XLA_FLAGS", "")}
    res = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert float(res.stdout.strip().splitlines()[-1]) < 1e-8
