"""The gradients' tangent (adjoint) solve reports its status like the forward solve: an
unconverged one raises with ``throw=True`` and gives NaN gradients with ``throw=False``
(eagerly, under ``jit`` and under ``vmap``), never a silent wrong gradient; a tolerance too
loose to give the forward's accuracy is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import CG, LBFGS, Direct, JaxoptLBFGS

SCENE = jl.load_scene({"lattice": {"width": 9, "layers": 4}, "solver": {"method": "cg"}})


def _dR(k, solver, throw):
    return jl.floor_reaction_z(SCENE, {"k_oblique": k}, solver=solver, throw=throw)[4]


def test_converged_adjoint_gives_the_finite_difference_gradient():
    solver = CG(tol=1e-11)
    g = jax.grad(_dR)(1.0, solver, True)
    h = 1e-5
    fd = (_dR(1.0 + h, solver, True) - _dR(1.0 - h, solver, True)) / (2 * h)
    assert abs(float(g) - float(fd)) < 1e-7 * abs(float(fd))


def test_unconverged_adjoint_raises_with_throw():
    solver = CG(tol=1e-11, adjoint_max_steps=1)  # the forward converges; the adjoint cannot
    assert jl.solve(SCENE, solver=solver).status == "converged"
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        jax.grad(_dR)(1.0, solver, True)
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        jax.jit(jax.grad(_dR), static_argnums=(1, 2))(1.0, solver, True)


def test_unconverged_adjoint_gives_nan_gradients_without_throw():
    """NaN gradients and an AdjointWarning with the tangent solve's relative residual and
    steps: eagerly, under jit and for every vmap entry."""
    solver = CG(tol=1e-11, adjoint_max_steps=1)
    assert np.isfinite(float(_dR(1.0, solver, False)))  # the value is fine
    said = (r"did not converge: relative residual \d\.\d\de[-+]\d+ after 1 steps; its gradient "
            r"is NaN")
    with pytest.warns(jl.AdjointWarning, match=said):
        assert np.isnan(float(jax.grad(_dR)(1.0, solver, False)))
    with pytest.warns(jl.AdjointWarning, match=said):
        g = jax.jit(jax.grad(_dR), static_argnums=(1, 2))(1.0, solver, False)
        assert np.isnan(float(g))
    with pytest.warns(jl.AdjointWarning, match=said) as seen:
        g = jax.vmap(jax.grad(_dR), in_axes=(0, None, None))(jnp.array([0.8, 1.3]), solver,
                                                             False)
        jax.block_until_ready(g)
    assert np.isnan(np.asarray(g)).all()
    assert sum(w.category is jl.AdjointWarning for w in seen) >= 2  # each entry says it
    # the same batch with a converging adjoint: every entry finite (nothing is lost)
    good = jax.vmap(jax.grad(_dR), in_axes=(0, None, None))(jnp.array([0.8, 1.3]),
                                                           CG(tol=1e-11), False)
    assert np.isfinite(np.asarray(good)).all()


@pytest.mark.parametrize("cls", [CG, LBFGS, JaxoptLBFGS])
def test_loose_adjoint_tolerance_is_refused(cls):
    with pytest.raises(ValueError, match=r"adjoint_tol=0.01\): a tangent solve this loose"):
        cls(adjoint_tol=1e-2)
    with pytest.warns(jl.AdjointWarning, match=r"adjoint_tol=1e-06\) is looser than its "
                                               r"tol=1e-08: gradients will be less accurate"):
        assert cls(adjoint_tol=1e-6).adjoint_tol == 1e-6


@pytest.mark.parametrize("cls", [CG, LBFGS, JaxoptLBFGS, Direct])
def test_adjoint_tolerance_follows_the_forward_tolerance(cls, recwarn):
    """Unset, adjoint_tol is 1e-11 or tol where that is tighter (also after
    dataclasses.replace of tol); the defaults warn nothing; a looser explicit one warns,
    pointing at the caller's line."""
    import dataclasses

    assert cls().adjoint_tol is None and cls().adjoint_rtol == jl.solvers.ADJOINT_TOL == 1e-11
    assert cls(tol=1e-13).adjoint_rtol == 1e-13
    assert dataclasses.replace(cls(), tol=1e-13).adjoint_rtol == 1e-13
    assert cls(tol=1e-13, adjoint_tol=1e-14).adjoint_rtol == 1e-14
    assert not [w for w in recwarn if w.category is jl.AdjointWarning]
    with pytest.warns(jl.AdjointWarning) as seen:
        cls(tol=1e-12)  # the default 1e-11 would be looser: it follows tol instead
        cls(tol=1e-12, adjoint_tol=1e-11)
    assert len(seen) == 1 and seen[0].filename == __file__


# --- the jaxopt backend: jaxopt's implicit differentiation with the checked tangent solve ---

def test_jaxopt_converged_adjoint_gives_the_finite_difference_gradient():
    # the finite differences of the exact direct solve (an L-BFGS forward at tol 1e-11 is
    # too noisy for them: 5e-6 relative), and our own implicit gradient
    g = float(jax.grad(_dR)(1.0, JaxoptLBFGS(tol=1e-11), True))
    h = 1e-5
    fd = (_dR(1.0 + h, Direct(), True) - _dR(1.0 - h, Direct(), True)) / (2 * h)
    assert abs(g - float(fd)) < 1e-7 * abs(float(fd))
    assert abs(g - float(jax.grad(_dR)(1.0, CG(tol=1e-11), True))) < 1e-8 * abs(g)


def test_jaxopt_unconverged_adjoint_raises_with_throw():
    solver = JaxoptLBFGS(tol=1e-11, adjoint_max_steps=1)  # honoured: the adjoint cannot
    assert jl.solve(SCENE, solver=solver).status == "converged"
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        jax.grad(_dR)(1.0, solver, True)
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        jax.jit(jax.grad(_dR), static_argnums=(1, 2))(1.0, solver, True)
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        jax.grad(jax.jit(_dR, static_argnums=(1, 2)))(1.0, solver, True)


def test_jaxopt_unconverged_adjoint_gives_nan_gradients_without_throw():
    solver = JaxoptLBFGS(tol=1e-11, adjoint_max_steps=1)
    assert np.isfinite(float(_dR(1.0, solver, False)))  # the value is fine
    assert np.isnan(float(jax.grad(_dR)(1.0, solver, False)))
    assert np.isnan(float(jax.jit(jax.grad(_dR), static_argnums=(1, 2))(1.0, solver, False)))


def test_jaxopt_vmap_keeps_the_entries_whose_adjoint_converged():
    """Unpreconditioned CG takes about 50 steps here at k_oblique 1 - 1.3 and about 100 at
    0.02 (measured): with 75 allowed, only the soft entry's adjoint fails, and only its
    gradient is NaN (throw=False) while the others keep the converged value."""
    solver = JaxoptLBFGS(tol=1e-11, adjoint_max_steps=75)
    ks = jnp.array([0.02, 1.0, 1.3])
    grad = jax.vmap(jax.grad(_dR), in_axes=(0, None, None))
    g = np.asarray(grad(ks, solver, False))
    assert np.isnan(g[0]) and np.isfinite(g[1:]).all()
    ref = np.array([float(jax.grad(_dR)(k, CG(tol=1e-11), True)) for k in ks[1:]])
    np.testing.assert_allclose(g[1:], ref, rtol=1e-8)
    assert np.isfinite(float(jax.grad(_dR)(0.02, JaxoptLBFGS(tol=1e-11), True)))  # 0.02 is fine
    with pytest.raises(Exception, match="adjoint .tangent. solve .* did not converge"):
        grad(ks, solver, True)
