"""Post-processing of batched results (jaxlattice.sweep) and the explicit frame of positions:
``jl.stress`` takes absolute positions by default, ``jl.floor_profile`` positions relative to
the load; each takes the other frame with ``frame=...``. Batched entries are checked against
independent single solves with the same parameter."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl  # float64

SCENE_2D = {"lattice": {"width": 9, "layers": 4}, "solver": {"method": "linear"}}
SCENE_3D = {"lattice": {"kind": "cubic", "width": 5, "layers": 3},
            "solver": {"method": "linear"}}
K_OBLIQUE = [0.5, 1.0, 2.0]


@pytest.fixture(scope="module")
def sweep_2d():
    return jl.sweep(SCENE_2D, {"k_oblique": jnp.array(K_OBLIQUE)})


def _single(k):
    return jl.solve(jl.load_scene({**SCENE_2D, "springs": {"k_oblique": k}}))


def test_batched_stress_equals_single_solves(sweep_2d):
    pts = np.array([[4.0, 1.0], [3.5, 2.0], [5.0, 0.5]])
    s = jl.stress(sweep_2d, pts)
    assert s.shape == (3, 3, 2, 2)
    for b, k in enumerate(K_OBLIQUE):
        ref = jl.stress(_single(k), pts)
        np.testing.assert_allclose(s[b], ref, rtol=1e-10, atol=1e-13)


def test_batched_floor_profile_equals_single_solves(sweep_2d):
    x = np.linspace(-4, 4, 17)
    p = jl.floor_profile(sweep_2d, x)
    assert p.shape == (3, 17)
    for b, k in enumerate(K_OBLIQUE):
        np.testing.assert_allclose(p[b], jl.floor_profile(_single(k), x), rtol=1e-10,
                                   atol=1e-13)


def test_indexing_a_batch(sweep_2d):
    one = sweep_2d[2]
    assert sweep_2d.batch_shape == (3,) and one.batch_shape == ()
    assert one.status == "converged"
    np.testing.assert_allclose(one.floor_reaction_z, _single(2.0).floor_reaction_z,
                               rtol=1e-10, atol=1e-13)
    with pytest.raises(IndexError, match="integer"):
        sweep_2d[0, 1]
    with pytest.raises(TypeError, match="not batched"):
        one[0]


def test_stress_frame_load_is_absolute_shifted():
    eq = jl.solve(jl.load_scene(SCENE_2D))
    rel = np.array([[0.0, -1.5], [1.0, -2.5], [-2.0, -0.5]])
    np.testing.assert_allclose(jl.stress(eq, rel, frame="load"),
                               jl.stress(eq, rel + np.asarray(eq.load_position)), rtol=1e-12)
    # the frame of floor_x: (x, -h) is on the floor row
    assert float(np.asarray(eq.load_position)[1]) == pytest.approx(eq.height)


@pytest.mark.parametrize("scene", [SCENE_2D, SCENE_3D], ids=["2d", "3d"])
def test_floor_profile_frame_absolute_is_load_shifted(scene):
    eq = jl.solve(jl.load_scene(scene))
    load = np.asarray(eq.load_position)
    if eq.model.dim == 2:
        x = np.linspace(-3, 3, 13)
        shifted = x + load[0]
    else:
        x = np.stack([np.linspace(-2, 2, 9), np.linspace(1, -1, 9)], axis=1)
        shifted = x + load[:2]
    np.testing.assert_allclose(jl.floor_profile(eq, shifted, frame="absolute"),
                               jl.floor_profile(eq, x), rtol=1e-12)


def test_bad_frame_names_the_parameter():
    eq = jl.solve(jl.load_scene(SCENE_2D))
    with pytest.raises(ValueError, match=r"stress\(frame=...\)"):
        jl.stress(eq, [[0.0, 1.0]], frame="relative")
    with pytest.raises(ValueError, match=r"floor_profile\(frame=...\)"):
        jl.floor_profile(eq, [0.0], frame="relative")


def test_batched_3d_stress_shape():
    eqs = jl.sweep(SCENE_3D, {"k_nearest": jnp.array([0.5, 1.0])})
    pts = np.array([[2.0, 2.0, 1.0], [1.0, 2.0, 0.5]])
    s = jl.stress(eqs, pts, frame="absolute")
    assert s.shape == (2, 2, 3, 3)
    np.testing.assert_allclose(s[1], jl.stress(eqs[1], pts), rtol=1e-12)
