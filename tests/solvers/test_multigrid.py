"""The geometric multigrid preconditioner (jaxlattice.multigrid): the V-cycle is a symmetric
positive-definite approximate inverse of the stiffness (checked against the Hessian of the
plain energy formula), multigrid-preconditioned CG and L-BFGS reproduce the direct solve on
every supported boundary, the iteration count does not grow with the lattice, gradients
through a multigrid solve match finite differences, and unsupported scenes are refused with
a clear message."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.energy import _springs as en
from jaxlattice.network import resolve_params
from jaxlattice.solvers import _multigrid as multigrid


def _scene(nx=7, ny=6, layers=6, boundary=None, springs=None, solver=None, load=None):
    return jl.load_scene({
        "lattice": {"kind": "cubic", "width": nx, "depth": ny, "layers": layers},
        "springs": {"k_nearest": 1.0, "k_diagonal": 0.6, **(springs or {})},
        "load": {"force": 1.0, **(load or {})},
        "boundary": boundary or {"floor": "rough"},
        "solver": {"method": "cg", "precondition": "multigrid", "tol": 1e-10, **(solver or {})}})


def _dense(f, n):
    return np.asarray(jax.vmap(f, in_axes=1, out_axes=1)(jnp.eye(n)))


@pytest.mark.parametrize("boundary", [{"floor": "compliant", "floor_stiffness": 2.5},
                                      {"floor": "frictionless", "walls": "frictionless"}])
def test_vcycle_is_spd_approximate_inverse(boundary):
    scene = _scene(boundary=boundary,
                   springs={"layer_factors": [1.0, 3.0, 0.3, 1.0, 2.0, 1.0]})
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, {}, model)
    n = model.n_free
    # the stiffness from autodiff of the plain energy formula (no stencil code involved)
    K = np.asarray(jax.jit(jax.hessian(en._energy_formula))(jnp.zeros(n), model, theta))
    # 600 coarsest dofs (two levels), and the default (three: a smaller coarsest level)
    for coarse in (600, multigrid.COARSE_DOFS):
        h = jax.eval_shape(lambda c=coarse: multigrid.hierarchy(model, theta, coarse_dofs=c))
        assert len(h.levels) >= 2, "the test lattice must coarsen at least once"
        # the hierarchy is built inside the jitted V-cycle (as in a solve), not op by op
        M = _dense(jax.jit(lambda r, c=coarse: multigrid.preconditioner(
            model, theta, coarse_dofs=c)(r)), n)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0
        # M K's spectrum: positive and clustered (a good approximate inverse: condition
        # number 5.5 (compliant floor) to 9.6 (frictionless floor and walls) with the
        # default smoother degrees and two levels, 10.2 with three, where K's own is > 10x
        # larger; the coarse levels are rediscretised, not Galerkin products, so eigenvalues
        # above 1 occur)
        lam = np.sort(np.linalg.eigvals(M @ K).real)
        kappa = lam[-1] / lam[0]
        assert lam[-1] < 4.0 and kappa < 12, (lam[0], lam[-1])
        assert lam[0] > (0.1 if coarse == 600 else 0.09), lam[0]
        assert np.linalg.cond(K) > 10 * kappa


@pytest.mark.parametrize("boundary", [{"floor": "rough"},
                                      {"floor": "compliant", "floor_stiffness": 2.5},
                                      {"floor": "rough", "walls": "frictionless"},
                                      {"floor": "frictionless", "walls": "frictionless"}])
def test_multigrid_cg_matches_direct_solve(boundary):
    scene = _scene(nx=9, ny=8, layers=7, boundary=boundary,
                   springs={"layer_factors": [1, 2, 0.5, 1, 4, 1, 1]},
                   load={"gravity": 0.1})
    eq = jl.solve(scene)
    assert eq.status == "converged" and eq.iterations < 25
    ref = jl.solve(scene, method="linear", precondition="none")
    Rz = np.asarray(ref.floor_reaction_z)
    assert np.max(np.abs(eq.floor_reaction_z - Rz)) < 1e-8 * np.max(np.abs(Rz))
    # sum rule: floor reactions = load + weight of the free particles
    weight = 0.1 * np.sum(np.asarray(eq.model.fext_base) != 0)
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), 1.0 + weight, rtol=1e-9)


def test_multigrid_iterations_do_not_grow_with_size():
    its = {}
    for nx, layers in ((9, 5), (33, 17)):
        its[nx] = jl.solve(_scene(nx, nx, layers, solver={"tol": 1e-8})).iterations
        jac = jl.solve(_scene(nx, nx, layers, solver={"tol": 1e-8, "precondition": "none"}))
        assert jac.iterations > its[nx]
    assert max(its.values()) <= 15 and its[33] <= its[9] + 4, its


def test_multigrid_lbfgs_full_and_one_sided_springs():
    # (one-sided springs need gravity and walls: without them the lattice has no equilibrium)
    for springs, gain in (({"linear": False}, 2.5), ({"law": "one-sided", "linear": False}, 1)):
        scene = _scene(nx=9, ny=9, layers=7, springs=springs,
                       load={"force": 0.05, "gravity": 0.05},
                       solver={"method": "lbfgs", "tol": 1e-10},
                       boundary={"floor": "rough", "walls": "frictionless"})
        eq = jl.solve(scene)
        ref = jl.solve(scene, precondition="none")
        assert eq.status == "converged" and ref.status == "converged"
        assert eq.iterations * gain < ref.iterations, (eq.iterations, ref.iterations)
        Rz = np.asarray(ref.floor_reaction_z)
        assert np.max(np.abs(eq.floor_reaction_z - Rz)) < 1e-7 * np.max(np.abs(Rz))


def test_multigrid_per_bond_constants_and_float32():
    scene = _scene(nx=9, ny=9, layers=6)
    model, lat = jl.build_model(scene)
    kb = 1.0 + 0.5 * np.sin(np.arange(lat.n_bonds))
    eq = jl.solve(scene, {"k_bond": kb})
    ref = jl.solve(scene, {"k_bond": kb}, method="linear", precondition="none")
    assert eq.status == "converged" and eq.iterations < 25
    np.testing.assert_allclose(eq.floor_reaction_z, ref.floor_reaction_z, rtol=0,
                               atol=1e-8 * np.abs(ref.floor_reaction_z).max())
    f32 = jl.solve(scene, {"k_bond": kb}, dtype="float32", tol=1e-5)
    assert f32.status == "converged" and f32.floor_reaction_z.dtype == jnp.float32
    np.testing.assert_allclose(f32.floor_reaction_z, ref.floor_reaction_z, rtol=0,
                               atol=1e-4 * np.abs(ref.floor_reaction_z).max())


def test_gradient_through_multigrid_solve():
    scene = _scene(nx=7, ny=7, layers=5, solver={"tol": 1e-12})
    f = lambda k: jl.floor_reaction_z(scene, {"k_diagonal": k})
    g = jax.jacrev(f)(0.8)
    fd = (np.asarray(f(0.8 + 1e-4)) - np.asarray(f(0.8 - 1e-4))) / 2e-4
    assert np.max(np.abs(g - fd)) < 1e-6 * np.max(np.abs(fd))


def test_multigrid_refuses_unsupported_scenes():
    # on a random network "multigrid" is the algebraic one (precondition = "amg"): it
    # loads; what is refused is a multigrid with the direct solve
    jl.load_scene({"lattice": {"kind": "random", "width": 9, "layers": 5},
                   "solver": {"method": "cg", "precondition": "multigrid"}})
    with pytest.raises(ValueError, match="applies to method = 'cg' or 'lbfgs'"):
        jl.load_scene({"lattice": {"kind": "random", "width": 9, "layers": 5},
                       "solver": {"method": "linear", "precondition": "multigrid"}})
    with pytest.raises(ValueError, match="frictionless floor with free walls"):
        _scene(boundary={"floor": "frictionless", "walls": "free"})
    with pytest.raises(ValueError, match="method = 'cg' or 'lbfgs'"):
        _scene(solver={"method": "linear"})
    # auto picks cg (linear scene) or lbfgs (nonlinear) with the multigrid preconditioner
    assert jl.solver_for(_scene(solver={"method": "auto"})).method == "cg"
    assert jl.solver_for(_scene(solver={"method": "auto"}, springs={"linear": False})).method \
        == "lbfgs"
    # auto on a 3D linear scene too large to factorise: CG with multigrid where it applies
    big = {"kind": "cubic", "width": 61, "layers": 20}
    assert jl.solver_for(jl.load_scene({"lattice": big})).precondition == jl.Multigrid()
    pinned = jl.load_scene({"lattice": big, "boundary": {"floor": "frictionless"}})
    assert jl.solver_for(pinned).precondition == jl.Jacobi()
    assert jl.solver_for(pinned).method == "cg"
    assert not multigrid.supports(jl.load_scene({"lattice": {**big, "layers": 2}}))
    # a lattice too thin to coarsen leaves too large a coarsest level
    with pytest.raises(ValueError, match="coarsens only"):
        jl.solve(_scene(nx=40, ny=40, layers=2))


def test_docstring_example_runs():
    import doctest

    result = doctest.testmod(multigrid)
    assert result.failed == 0 and result.attempted > 0


def test_multigrid_under_vmap_sweep():
    """The hierarchy depends on the spring constants, so a vmapped sweep builds one per
    value: the same answers as serial solves."""
    scene = _scene(nx=7, ny=7, layers=5, solver={"tol": 1e-11})
    ks = np.array([0.3, 1.0, 3.0])
    eqs = jl.sweep(scene, {"k_diagonal": ks})
    assert list(eqs.status) == ["converged"] * 3
    for i, k in enumerate(ks):
        ref = jl.solve(scene, {"k_diagonal": k}, method="linear", precondition="none")
        np.testing.assert_allclose(eqs.floor_reaction_z[i], ref.floor_reaction_z, rtol=0,
                                   atol=1e-9 * np.abs(ref.floor_reaction_z).max())
