"""The one seam to jaxopt (archived upstream; it warns on import, so it is imported lazily,
only when ``backend = "jaxopt"`` is asked for). Install with ``pip install jaxlattice[jaxopt]``.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp

from ._status import SolveInfo, final_status

__all__ = ["lbfgs_jaxopt", "available"]


@functools.cache
def _module():
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", FutureWarning)
            import jaxopt
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ValueError("[solver] backend = 'jaxopt' needs the jaxopt package: "
                         "pip install 'jaxlattice[jaxopt]' (or use backend = 'optax')") from err
    return jaxopt


def available() -> bool:
    try:
        _module()
    except ValueError:
        return False
    return True


def lbfgs_jaxopt(fun, x0, theta, tol: float, max_steps: int, memory: int = 10,
                 adjoint_tol: float = 1e-10, bound: float = 1e8, solve=None):
    """Minimise ``fun(x, theta)`` with ``jaxopt.LBFGS`` (zoom line search).

    Differentiable with respect to ``theta`` by jaxopt's own implicit differentiation
    (``implicit_diff=True``) with ``solve`` ``(matvec, b) -> y`` as its linear solve (called
    in the backward pass; it may close over no traced array). None: jaxopt's CG at
    ``adjoint_tol``, which reports no status (jaxopt's default normal-equation CG was
    measured slow and inaccurate here); :class:`~jaxlattice.solvers.JaxoptLBFGS` passes the
    library's checked tangent solve instead.
    jaxopt stops on the 2-norm of the gradient, which bounds the max-norm used elsewhere.
    """
    jaxopt = _module()
    if solve is None:
        solve = functools.partial(jaxopt.linear_solve.solve_cg, tol=adjoint_tol,
                                  maxiter=100000)
    opt = jaxopt.LBFGS(fun=fun, maxiter=max_steps, tol=tol, history_size=memory,
                       implicit_diff=True, implicit_diff_solve=solve, linesearch="zoom")
    x, state = opt.run(x0, theta)
    g = jax.grad(fun)(x, theta)
    res = jnp.max(jnp.abs(g))
    status = final_status(jax.lax.stop_gradient(res), jax.lax.stop_gradient(x), tol, bound)
    evals = getattr(state, "num_fun_eval", state.iter_num)
    return x, SolveInfo(status, state.iter_num, jax.lax.stop_gradient(res), evals)
