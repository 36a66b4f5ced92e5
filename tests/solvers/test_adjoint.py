"""The gradients' tangent (adjoint) solve reports its status like the forward solve: an
unconverged one raises with ``throw=True`` and gives NaN gradients with ``throw=False``
(eagerly, under ``jit`` and under ``vmap``), never a silent wrong gradient; a tolerance too
loose to give the forward's accuracy is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import CG, LBFGS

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
    solver = CG(tol=1e-11, adjoint_max_steps=1)
    assert np.isfinite(float(_dR(1.0, solver, False)))  # the value is fine
    assert np.isnan(float(jax.grad(_dR)(1.0, solver, False)))
    assert np.isnan(float(jax.jit(jax.grad(_dR), static_argnums=(1, 2))(1.0, solver, False)))
    g = jax.vmap(jax.grad(_dR), in_axes=(0, None, None))(jnp.array([0.8, 1.3]), solver, False)
    assert np.isnan(np.asarray(g)).all()
    # the same batch with a converging adjoint: every entry finite (nothing is lost)
    good = jax.vmap(jax.grad(_dR), in_axes=(0, None, None))(jnp.array([0.8, 1.3]),
                                                           CG(tol=1e-11), False)
    assert np.isfinite(np.asarray(good)).all()


@pytest.mark.parametrize("cls", [CG, LBFGS])
def test_loose_adjoint_tolerance_is_refused(cls):
    with pytest.raises(ValueError, match=r"adjoint_tol=0.01\): a tangent solve this loose"):
        cls(adjoint_tol=1e-2)
    assert cls(adjoint_tol=1e-6).adjoint_tol == 1e-6
