"""Implicit differentiation of the equilibrium: every parameter kind against central finite
differences; jvp, vjp and vmap agree; optax and jaxopt give the same gradients; unconverged
equilibria are refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl

TRI = {"lattice": {"width": 9, "layers": 5}, "springs": {"k_oblique": 1.3}}


def _fd(f, p, h):
    return (np.asarray(f(p + h)) - np.asarray(f(p - h))) / (2 * h)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def _tight(method):
    # a tight forward solve so that the finite differences themselves are accurate
    return {"method": method, "tol": 1e-12 if method != "lbfgs" else 1e-11}


@pytest.mark.parametrize("method", ["linear", "cg", "lbfgs"])
@pytest.mark.parametrize("key", ["k_horizontal", "k_oblique"])
def test_family_constant_gradients(method, key):
    scene = jl.load_scene({**TRI, "solver": _tight(method)})
    f = lambda k: jl.floor_reaction_z(scene, {key: k})
    fd = _fd(f, 1.1, 1e-3)
    assert _rel(jax.jacrev(f)(1.1), fd) < 1e-6
    assert _rel(jax.jacfwd(f)(1.1), fd) < 1e-6


def test_layer_factor_and_per_bond_gradients():
    scene = jl.load_scene({**TRI, "solver": _tight("linear")})
    lf0 = np.linspace(0.7, 1.4, 5)
    loss = lambda lf: jnp.sum(jl.floor_reaction_z(scene, {"layer_factors": lf}) ** 2 *
                              jnp.arange(9.0))
    g = jax.grad(loss)(lf0)
    fd = np.array([_fd(lambda t, i=i: loss(lf0 + t * np.eye(5)[i]), 0.0, 1e-4) for i in range(5)])
    assert _rel(g, fd) < 1e-6
    # per-bond constants replace the family constants
    model, lat = jl.build_model(scene)
    kb0 = np.where(lat.family == 0, 1.0, 1.3) * (1 + 0.1 * np.sin(np.arange(lat.n_bonds)))
    R = lambda kb: jl.floor_reaction_z(scene, {"k_bond": kb})[4]
    g = jax.grad(R)(kb0)
    idx = [0, 7, 20, 33, lat.n_bonds - 1]
    fd = [_fd(lambda t, i=i: R(kb0 + t * np.eye(lat.n_bonds)[i]), 0.0, 1e-4) for i in idx]
    np.testing.assert_allclose(g[np.array(idx)], fd, rtol=1e-6, atol=1e-10)


def test_floor_stiffness_and_load_offset_gradients():
    scene = jl.load_scene({**TRI, "boundary": {"floor": "compliant", "floor_stiffness": 2.0},
                           "solver": _tight("linear")})
    f = lambda kf: jl.floor_reaction_z(scene, {"floor_stiffness": kf})
    assert _rel(jax.jacrev(f)(2.0), _fd(f, 2.0, 1e-3)) < 1e-6
    g = lambda o: jl.floor_reaction_z(scene, {"load_offset": o})
    assert _rel(jax.jacfwd(g)(0.3), _fd(g, 0.3, 1e-3)) < 1e-6


@pytest.mark.parametrize("backend", ["optax", "jaxopt"])
def test_full_springs_gradients(backend):
    scene = jl.load_scene({**TRI, "springs": {"linear": False, "k_oblique": 1.3},
                           "load": {"force": 0.05}, "solver": {"tol": 1e-11}})
    f = lambda k: jl.floor_reaction_z(scene, {"k_oblique": k}, backend=backend)
    assert _rel(jax.jacrev(f)(1.2), _fd(f, 1.2, 1e-3)) < 1e-6


def test_cubic_gradients():
    scene = jl.load_scene({"lattice": {"kind": "cubic", "width": 5, "layers": 3},
                           "solver": _tight("linear")})
    loss = lambda p: jnp.sum(jl.floor_reaction_z(scene, p) ** 2)
    p0 = {"k_nearest": 1.0, "k_diagonal": 0.8}
    g = jax.grad(loss)(p0)
    for key in p0:
        fd = _fd(lambda t, key=key: loss({**p0, key: p0[key] + t}), 0.0, 1e-4)
        assert abs(g[key] - fd) / abs(fd) < 1e-6
    gl = jax.grad(loss)({**p0})["k_diagonal"]
    eq = jl.solve(jl.replace(scene, solver={"method": "lbfgs", "tol": 1e-11}))
    assert eq.status == "converged"
    gl2 = jax.grad(lambda p: jnp.sum(jl.floor_reaction_z(scene, p, method="lbfgs",
                                                         tol=1e-11) ** 2))(p0)["k_diagonal"]
    assert abs(gl2 - gl) / abs(gl) < 1e-6


def test_jaxopt_implicit_gradients_match_ours():
    scene = jl.load_scene({**TRI, "solver": {"tol": 1e-11}})
    p0 = {"k_oblique": 1.3, "layer_factors": np.linspace(1.0, 1.5, 5)}
    loss = lambda p, backend: jnp.sum(jl.floor_reaction_z(scene, p, backend=backend) ** 2)
    a = jax.grad(loss)(p0, "optax")
    b = jax.grad(loss)(p0, "jaxopt")
    for key in p0:
        assert _rel(b[key], a[key]) < 1e-6


def test_jvp_vjp_vmap_agree():
    scene = jl.load_scene({**TRI, "solver": _tight("cg")})
    f = lambda k: jl.floor_reaction_z(scene, {"k_oblique": k[0], "k_horizontal": k[1]})
    k0 = jnp.array([1.3, 0.9])
    v = jnp.array([0.3, -0.7])
    _, jv = jax.jvp(f, (k0,), (v,))
    y, pull = jax.vjp(f, k0)
    J = jax.jacrev(f)(k0)
    # the adjoint and tangent CG solves run to 1e-11 relative
    np.testing.assert_allclose(jv, J @ v, rtol=1e-8, atol=1e-12)
    # w @ J = 0 exactly for w linear in x (the scene is mirror-symmetric and the total
    # reaction is the load, whatever the constants): compare a quadratic w instead of
    # two round-offs
    w = jnp.linspace(-1, 1, 9) ** 2
    assert float(jnp.min(jnp.abs(w @ J))) > 1e-6
    np.testing.assert_allclose(pull(w)[0], w @ J, rtol=1e-8, atol=1e-12)
    ks = jnp.stack([k0, k0 * 1.5, k0 * 0.5])
    batched = jax.vmap(f)(ks)
    serial = jnp.stack([f(k) for k in ks])
    np.testing.assert_allclose(batched, serial, rtol=1e-9, atol=1e-14)
    Jb = jax.vmap(jax.jacrev(f))(ks)
    np.testing.assert_allclose(Jb[0], J, rtol=1e-8, atol=1e-13)


def test_vmap_over_lbfgs_sweep():
    scene = jl.load_scene({**TRI, "solver": {"tol": 1e-10}})
    ks = jnp.array([0.5, 1.0, 2.0, 4.0])
    out = jax.vmap(lambda k: jl.equilibrium(scene, {"k_oblique": k}))(ks)
    assert out.status.tolist() == ["converged"] * 4
    ref = np.stack([jl.solve(scene, {"k_oblique": float(k)}, method="linear").floor_reaction_z
                    for k in ks])
    np.testing.assert_allclose(out.floor_reaction_z, ref, atol=1e-8)


def test_factor_preconditioned_gradient_vs_fd():
    # full springs, L-BFGS with the factorised stiffness as H_0; the adjoint is CG on the
    # Hessian at the minimum preconditioned by the same factorisation
    scene = jl.load_scene({"lattice": {"width": 15, "layers": 6}, "springs": {"linear": False},
                           "load": {"force": 0.1},
                           "solver": {"method": "lbfgs", "precondition": "factor", "tol": 1e-12}})
    f = lambda k: jl.floor_reaction_z(scene, {"k_oblique": k})
    assert _rel(jax.jacrev(f)(1.3), _fd(f, 1.3, 1e-5)) < 1e-7


def test_unconverged_gradient_refused():
    scene = jl.load_scene({**TRI, "solver": {"method": "lbfgs", "max_steps": 3}})
    with pytest.raises(jl.UnconvergedError, match="max_steps"):
        jax.grad(lambda k: jnp.sum(jl.floor_reaction_z(scene, {"k_oblique": k},
                                                       throw=True)))(1.0)
    with pytest.warns(jl.UnconvergedWarning, match="max_steps"):  # the default: NaN
        assert np.isnan(jax.grad(lambda k: jnp.sum(jl.floor_reaction_z(
            scene, {"k_oblique": k})))(1.0))
    g = jax.jit(jax.grad(lambda k: jnp.sum(jl.floor_reaction_z(scene, {"k_oblique": k}))))(1.0)
    assert np.isnan(g)  # flagged under jit: value and gradient are NaN


def test_one_sided_active_set_derivative():
    # one-sided springs with gravity (all contacts closed or open away from the switch): the
    # derivative is that of the active set; finite differences agree while no bond switches
    scene = jl.load_scene({"lattice": {"width": 9, "layers": 5}, "springs": {"law": "one-sided"},
                           "load": {"force": 0.2, "gravity": 1.0},
                           "boundary": {"walls": "frictionless"}, "solver": {"tol": 1e-12}})
    eq = jl.solve(scene)
    assert eq.status == "converged" and eq.at_switch == 0
    f = lambda k: jl.floor_reaction_z(scene, {"k_oblique": k})
    assert _rel(jax.jacrev(f)(1.0), _fd(f, 1.0, 1e-4)) < 1e-6
