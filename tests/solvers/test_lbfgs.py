"""solvers.lbfgs (compact-form L-BFGS, the default engine) against optax.lbfgs and against
known minima; its statuses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.energy import _springs as en
from jaxlattice.network import resolve_params
from jaxlattice.solvers import Status
from jaxlattice.solvers import _lbfgs as solvers
from jaxlattice.solvers._status import status_names


def _rosenbrock(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


@pytest.mark.parametrize("memory", [3, 10])
def test_lbfgs_minimises_rosenbrock(memory):
    x0 = jnp.full(12, -1.2).at[::2].set(1.0)
    x, info = jax.jit(lambda x0: solvers.lbfgs(_rosenbrock, x0, 1e-9, 5000, memory=memory))(x0)
    assert status_names(info.status) == "converged"
    np.testing.assert_allclose(x, np.ones(12), atol=1e-7)
    assert float(info.residual) <= 1e-9
    assert int(info.evaluations) >= int(info.iterations)


def test_lbfgs_matches_optax_lbfgs_on_full_springs():
    scene = jl.load_scene({"lattice": {"kind": "triangular", "width": 15, "layers": 8},
                           "springs": {"linear": False}, "load": {"force": 0.05},
                           "solver": {"method": "lbfgs"}})
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    fun = lambda x: en.energy(x, model, theta)
    x0 = jnp.zeros(model.n_free)
    xa, ia = jax.jit(lambda x0: solvers.lbfgs(fun, x0, 1e-10, 20000))(x0)
    xb, ib = jax.jit(lambda x0: solvers.lbfgs_optax(fun, x0, 1e-10, 20000))(x0)
    assert int(ia.status) == int(ib.status) == Status.CONVERGED
    # the same algorithm (H0 = gamma I, strong Wolfe, first trial step 1): the same path up
    # to round-off, so nearly the same number of iterations and the same minimum
    assert abs(int(ia.iterations) - int(ib.iterations)) <= 0.1 * int(ib.iterations) + 5
    np.testing.assert_allclose(xa, xb, atol=1e-8 * float(jnp.max(jnp.abs(xb))))


def test_lbfgs_reports_nonfinite_and_diverged():
    # NaN beyond x0 = 0.5, minimum at x0 = 1 inside it: the line search keeps the iterate
    # finite and the solver stops at the edge with "stalled", not a silent answer
    wall = lambda x: jnp.sum(x ** 2) + jnp.where(x[0] > 0.5, jnp.nan, 0.0) - 2.0 * x[0]
    x, info = solvers.lbfgs(wall, jnp.zeros(3), 1e-10, 1000)  # > stall_steps
    assert status_names(info.status) == "stalled"
    assert np.all(np.isfinite(x)) and 0.4 < float(x[0]) <= 0.5
    bad = lambda x: jnp.sum(x ** 2) + jnp.sqrt(x[0] - 1.0)  # NaN at the start
    _, info = solvers.lbfgs(bad, jnp.zeros(3), 1e-10, 100)
    assert status_names(info.status) == "nonfinite"
    unbounded = lambda x: -jnp.sum(x ** 2) - x[0]
    _, info = solvers.lbfgs(unbounded, jnp.zeros(3), 1e-10, 1000)
    assert status_names(info.status) in ("diverged", "nonfinite")


def test_lbfgs_max_steps_status():
    x0 = jnp.full(6, -1.2)
    _, info = solvers.lbfgs(_rosenbrock, x0, 1e-12, 5)
    assert status_names(info.status) == "max_steps"
    assert int(info.iterations) == 5


def test_engine_switch_validated():
    with pytest.raises(ValueError, match="engine"):
        jl.equilibrium({"lattice": {"width": 5, "layers": 3}, "springs": {"linear": False},
                        "solver": {"method": "lbfgs", "tol": 1e-3, "engine": "bogus"}})
    with pytest.raises(ValueError, match="engine"):
        jl.LBFGS(engine="bogus")


def _two_loop_reference(grad, x0, M, steps, memory):
    """Textbook L-BFGS (Nocedal & Wright, Alg. 7.4) with H_0 = M and unit steps, in numpy:
    the two-loop recursion, independent of the compact form under test."""
    x, S, Y = np.array(x0, float), [], []
    g = grad(x)
    path = []
    for _ in range(steps):
        q, a = g.copy(), []
        for s, y in reversed(list(zip(S, Y, strict=True))):
            a.append(s @ q / (s @ y))
            q -= a[-1] * y
        r = M @ q
        for (s, y), ai in zip(zip(S, Y, strict=True), reversed(a), strict=True):
            r += s * (ai - y @ r / (s @ y))
        x_new = x - r
        g_new = grad(x_new)
        S, Y = (S + [x_new - x])[-memory:], (Y + [g_new - g])[-memory:]
        x, g = x_new, g_new
        path.append(x.copy())
    return path


@pytest.mark.parametrize("memory", [2, 5])
def test_preconditioned_compact_form_matches_two_loop(memory):
    """The compact form around H_0 = M (M y from differences of M g) takes the same steps as
    the two-loop recursion, on a mildly quartic energy whose full steps satisfy Wolfe, with
    M a fixed SPD approximation of the inverse Hessian; also past the memory."""
    rng = np.random.default_rng(4)
    n = 12
    A = rng.normal(size=(n, n))
    H = A @ A.T + n * np.eye(n)
    b = rng.normal(size=n)
    M = np.linalg.inv(H + np.diag(rng.uniform(0.0, 2.0, n)))  # not the exact inverse
    fun = lambda x: 0.5 * x @ (H @ x) - b @ x + 0.01 * jnp.sum(x ** 4)
    grad = lambda x: H @ x - b + 0.04 * x ** 3
    ref = _two_loop_reference(grad, np.zeros(n), M, 6, memory)
    Mj = jnp.asarray(M)
    for k, xr in enumerate(ref, start=1):
        x, info = jax.jit(lambda x0, k=k: solvers.lbfgs(
            fun, x0, 0.0, k, lambda r: Mj @ r, memory))(jnp.zeros(n))
        assert int(info.iterations) == k
        assert int(info.evaluations) == k + 1  # every full step was accepted
        np.testing.assert_allclose(np.asarray(x), xr, rtol=1e-10, atol=1e-12)
