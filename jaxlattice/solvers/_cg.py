"""Conjugate gradients on a linear operator, and the Jacobi preconditioner of the linear
stiffness."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..energy import Stiffness
from ..network import Model, Params
from ._progress import monitor_in_loop
from ._status import SolveInfo, final_status

__all__ = ["conjugate_gradient", "stiffness_diagonal"]


def conjugate_gradient(matvec, b: jax.Array, tol: float, max_steps: int,
                       precond: jax.Array | None = None, x0: jax.Array | None = None,
                       bound: float = 1e8, progress: bool = False
                       ) -> tuple[jax.Array, SolveInfo]:
    """Solve ``A x = b`` for a symmetric positive-definite operator ``matvec`` by
    preconditioned conjugate gradients, stopping when ``max|b - A x| <= tol``.

    ``precond``: None, an array (Jacobi: the inverse diagonal, applied elementwise) or a
    callable ``r -> M r`` (any SPD approximation of ``A^{-1}``). When the recursive residual
    meets ``tol`` but the true one does not (round-off floor) the status is ``stalled``.
    ``progress``: report the iteration and residual to :mod:`._progress` as it goes."""
    if precond is None:
        M = lambda r: r
    elif callable(precond):
        M = precond
    else:
        M = lambda r: precond * r
    x = jnp.zeros_like(b) if x0 is None else x0
    r = b - matvec(x) if x0 is not None else b
    # M and the matvec each appear once (in the body), so each is compiled once
    c = (x, r, jnp.zeros_like(b), jnp.ones((), b.dtype), jnp.asarray(0))

    def cond(c):
        x, r, p, rz, it = c
        res = jnp.max(jnp.abs(r))
        return (res > tol) & (it < max_steps) & jnp.isfinite(res)

    def body(c):
        x, r, p, rz, it = c
        z = M(r)
        rz_new = jnp.vdot(r, z)
        p = z + jnp.where(it > 0, rz_new / rz, 0.0) * p
        Ap = matvec(p)
        alpha = rz_new / jnp.vdot(p, Ap)
        if progress:
            monitor_in_loop(it, jnp.max(jnp.abs(r)))
        return x + alpha * p, r - alpha * Ap, p, rz_new, it + 1

    x, r, _, _, it = jax.lax.while_loop(cond, body, c)
    res = jnp.max(jnp.abs(b - matvec(x)))
    status = final_status(res, x, tol, bound, stall=it < max_steps)
    return x, SolveInfo(status, it, res, it + 1)


def stiffness_diagonal(model: Model, theta: Params) -> jax.Array:
    """Diagonal of the scaled linear stiffness on the free dofs ``(n,)`` (for Jacobi
    preconditioning): :meth:`jaxlattice.energy.Stiffness.diagonal`."""
    return Stiffness(model, theta).diagonal()
