"""The hand-written energy gradient (energy_and_grad, the custom_jvp rule of energy) against
autodiff of the plain energy formula: value, gradient, Hessian-vector product, derivatives
with respect to the spring constants and the mixed second derivative that implicit
differentiation uses -- for every energy variant (linearised / full springs, harmonic /
one-sided, prestressed, compliant floor, gravity, stencil / gather form)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.energy import _springs as en
from jaxlattice.network import gather_form, resolve_params

CASES = {
    "tri linear": ({"kind": "triangular", "width": 7, "layers": 4}, {"linear": True}, {}),
    "tri full": ({"kind": "triangular", "width": 7, "layers": 4}, {"linear": False}, {}),
    "tri one-sided": ({"kind": "triangular", "width": 7, "layers": 4},
                      {"law": "one-sided", "linear": False}, {}),
    "cubic full gravity": ({"kind": "cubic", "width": 4, "layers": 3}, {"linear": False},
                           {"gravity": 0.3}),
    "random full": ({"kind": "random", "width": 8, "layers": 5, "amplitude": 0.1,
                     "seed": 2}, {"linear": False}, {}),
    "compliant full": ({"kind": "triangular", "width": 7, "layers": 4}, {"linear": False},
                       {"compliant": True}),
}


def _setup(name, gather=False, prestress=False):
    lat, springs, extra = CASES[name]
    boundary = {"floor": "rough", "walls": "free"}
    if extra.get("compliant"):
        boundary = {"floor": "compliant", "floor_stiffness": 3.0}
    scene = jl.load_scene({"lattice": lat, "springs": {"law": "harmonic", "k": 1.0, **springs},
                           "load": {"force": 0.05, "gravity": extra.get("gravity", 0.0)},
                           "boundary": boundary, "solver": {"method": "lbfgs"}})
    model, _ = jl.build_model(scene)
    if gather:
        model = gather_form(model)
    if prestress:
        model = dataclasses.replace(model, rest_len=model.rest_len * 1.01, prestressed=True)
    theta = resolve_params(scene, {"k_bond": np.random.default_rng(0).uniform(
        0.5, 1.5, model.bond_i.shape[0])}, model)
    rng = np.random.default_rng(1)
    # large enough displacements that full springs are far from linear, and that one-sided
    # springs have both open and closed contacts
    x = jnp.asarray(rng.normal(size=model.n_free) * 3.0)
    v = jnp.asarray(rng.normal(size=model.n_free))
    return model, theta, x, v


@pytest.mark.parametrize("name, gather", [(n, False) for n in CASES]
                         + [("tri one-sided", True), ("cubic full gravity", True)])
def test_energy_gradient_hvp_match_autodiff_of_formula(name, gather):
    model, theta, x, v = _setup(name, gather)
    ref = lambda y: en._energy_formula(y, model, theta)
    new = lambda y: en.energy(y, model, theta)
    # (jitted: op-by-op dispatch of the stencil's many small ops is slow to compile)
    E1, g1 = jax.jit(jax.value_and_grad(new))(x)
    E0, g0 = jax.jit(jax.value_and_grad(ref))(x)
    np.testing.assert_allclose(E1, E0, rtol=1e-13)
    scale = float(jnp.max(jnp.abs(g0)))
    np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-12 * scale)
    hv1 = jax.jit(lambda y: jax.jvp(jax.grad(new), (y,), (v,))[1])(x)
    hv0 = jax.jit(lambda y: jax.jvp(jax.grad(ref), (y,), (v,))[1])(x)
    np.testing.assert_allclose(hv1, hv0, rtol=0, atol=1e-11 * float(jnp.max(jnp.abs(hv0))))
    # reverse-over-reverse agrees too
    hr = jax.jit(jax.grad(lambda y: jnp.vdot(jax.grad(new)(y), v)))(x)
    np.testing.assert_allclose(hr, hv0, rtol=0, atol=1e-11 * float(jnp.max(jnp.abs(hv0))))


@pytest.mark.parametrize("name", ["tri full", "tri one-sided", "compliant full"])
def test_energy_theta_derivatives_match_autodiff(name):
    model, theta, x, v = _setup(name, prestress=(name == "tri full"))
    ref = lambda th: en._energy_formula(x, model, th)
    new = lambda th: en.energy(x, model, th)
    d1, d0 = jax.grad(new)(theta), jax.grad(ref)(theta)
    for a, b in zip(jax.tree.leaves(d1), jax.tree.leaves(d0), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    # the mixed derivative d/dtheta (v . dE/dx) used by implicit differentiation
    mix = lambda f: jax.grad(lambda th: jnp.vdot(jax.grad(f)(x, model, th), v))(theta)
    m1, m0 = mix(en.energy), mix(en._energy_formula)
    for a, b in zip(jax.tree.leaves(m1), jax.tree.leaves(m0), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-13)
    # and forward mode in theta
    t = jax.tree.map(jnp.ones_like, theta)
    np.testing.assert_allclose(jax.jvp(new, (theta,), (t,))[1], jax.jvp(ref, (theta,), (t,))[1],
                               rtol=1e-12)


def test_energy_rejects_model_derivatives():
    model, theta, x, _ = _setup("tri full")
    with pytest.raises(NotImplementedError, match="model's arrays"):
        jax.grad(lambda X: en.energy(x, dataclasses.replace(model, ref_vec=X), theta))(
            jnp.asarray(model.ref_vec))


@pytest.mark.parametrize("kind, springs, prestress", [
    ("triangular", {"linear": True}, False),
    ("triangular", {"linear": False}, True),
    ("triangular", {"law": "one-sided", "linear": False}, False),
    ("cubic", {"linear": True}, False),
    ("cubic", {"linear": False}, False),
])
def test_stencil_energy_matches_bond_list(kind, springs, prestress):
    """The stencil evaluation (per-component grid slices, block vectors as constants, family
    constants and layer factors broadcast per block) against the bond-list one."""
    lat = {"kind": kind, "width": 6, "layers": 5, **({"depth": 4} if kind == "cubic" else {})}
    scene = jl.load_scene({"lattice": lat, "springs": {"law": "harmonic", **springs},
                           "load": {"force": 0.05}, "solver": {"method": "lbfgs"}})
    model, _ = jl.build_model(scene)
    assert model.block_vec, "regular lattices take the stencil path"
    if prestress:
        model = dataclasses.replace(model, rest_len=model.rest_len * 0.98, prestressed=True)
    names = ("k_nearest", "k_diagonal") if kind == "cubic" else ("k_horizontal", "k_oblique")
    rng = np.random.default_rng(3)
    params = {names[0]: 0.7, names[1]: 1.9, "layer_factors": rng.uniform(0.2, 3.0, 5)}
    theta = resolve_params(scene, params, model)
    x = jnp.asarray(rng.normal(size=model.n_free) * 3.0)
    E1, g1 = en.energy_and_grad(x, model, theta)
    E0, g0 = en.energy_and_grad(x, gather_form(model), theta)
    np.testing.assert_allclose(E1, E0, rtol=1e-13)
    np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-13 * float(jnp.max(jnp.abs(g0))))
    # and per-bond constants (k_bond) take the sliced path
    theta = dataclasses.replace(theta, k_bond=jnp.asarray(rng.uniform(0.5, 1.5,
                                                                     model.bond_i.shape[0])))
    _, g1 = en.energy_and_grad(x, model, theta)
    _, g0 = en.energy_and_grad(x, gather_form(model), theta)
    np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-13 * float(jnp.max(jnp.abs(g0))))


@pytest.mark.parametrize("kind, floor", [("triangular", "rough"), ("triangular",
                                                                    "frictionless"),
                                         ("cubic", "rough"), ("cubic", "frictionless")])
def test_stencil_floor_reactions_match_bond_list(kind, floor, monkeypatch):
    """Floor reactions by the stencil pass (lattices from STENCIL_REACTIONS_MIN particles)
    against the scatter of the bond forces (smaller lattices, bond-list models), with
    full springs, a load and gravity."""
    lat = {"kind": kind, "width": 7, "layers": 5, **({"depth": 4} if kind == "cubic" else {})}
    scene = jl.load_scene({"lattice": lat, "boundary": {"floor": floor},
                           "springs": {"law": "harmonic", "linear": False},
                           "load": {"force": 0.05, "gravity": 0.01},
                           "solver": {"method": "lbfgs"}})
    model, _ = jl.build_model(scene)
    assert model.block_vec
    theta = resolve_params(scene, {}, model)
    rng = np.random.default_rng(5)
    x = jnp.asarray(rng.normal(size=model.n_free) * 0.1)
    f, n, _ = en.bond_forces(x, model, theta)
    out = []
    for smallest in (0, 10 ** 9):  # stencil, then scatter
        monkeypatch.setattr(en, "STENCIL_REACTIONS_MIN", smallest)
        out.append(np.asarray(en.floor_reactions(x, f, n, model, theta)))
    np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-13 * np.abs(out[1]).max())
    assert np.abs(out[1]).max() > 1e-3


def test_stencil_energy_keeps_float32():
    scene = jl.load_scene({"lattice": {"width": 6, "layers": 5}, "springs": {"linear": False},
                           "solver": {"method": "lbfgs", "dtype": "float32"}})
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, {}, model)
    x = jnp.ones(model.n_free, jnp.float32)
    E, g = en.energy_and_grad(x, model, theta)
    assert E.dtype == jnp.float32 and g.dtype == jnp.float32
    E0, g0 = en.energy_and_grad(x, gather_form(model), theta)
    np.testing.assert_allclose(g, g0, rtol=0, atol=1e-5 * float(jnp.max(jnp.abs(g0))))


def test_collapsed_bond_has_finite_derivatives():
    """A bond whose ends meet (|b| = 0) gets a zero direction and finite derivatives."""
    scene = jl.load_scene({"lattice": {"width": 3, "layers": 2}, "springs": {"linear": False},
                           "load": {"force": 1.0}, "solver": {"method": "lbfgs"}})
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, {}, model)
    # move particle 4 (row 1) onto particle 1 (row 0, held): x = (r_1 - r_4) / s
    U = np.zeros((model.n_particles, 2))
    U[4] = (model.positions[1] - model.positions[4]) / model.disp_scale
    x = jnp.asarray(U.ravel()[model.free_dof])
    for m in (model, gather_form(model)):
        E, g = jax.jit(en.energy_and_grad)(x, m, theta)
        hv = jax.jit(lambda y, m=m: jax.jvp(lambda z: jax.grad(en.energy)(z, m, theta), (y,),
                                            (jnp.ones_like(y),))[1])(x)
        assert np.isfinite(E) and np.all(np.isfinite(g)) and np.all(np.isfinite(hv))


@pytest.mark.parametrize("name", sorted(CASES))
def test_unstressed_start_is_zero_energy_and_minus_load(name):
    """L-BFGS starts unstressed networks from the known value and gradient at x = 0
    (energy 0, gradient minus the load): check them against the energy itself, in the
    stencil and gather forms; a prestressed network is not unstressed there."""
    for gather in (False, True):
        model, theta, _, _ = _setup(name, gather=gather)
        assert not model.prestressed
        E, g = jax.jit(en.energy_and_grad)(jnp.zeros(model.n_free), model, theta)
        b = en.external_force(model, theta)[model.free_dof]
        assert float(E) == 0.0
        np.testing.assert_array_equal(np.asarray(g), -np.asarray(b))
    model, theta, _, _ = _setup("tri full", prestress=True)
    E, g = jax.jit(en.energy_and_grad)(jnp.zeros(model.n_free), model, theta)
    assert float(E) != 0.0
