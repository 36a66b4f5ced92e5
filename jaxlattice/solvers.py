"""Minimisers and linear solvers for the scaled energy, each reporting a status.

* :func:`lbfgs_optax` -- ``optax.lbfgs`` (zoom line search) in a jitted ``lax.while_loop``.
* :func:`lbfgs_preconditioned` -- L-BFGS whose initial inverse Hessian is a given operator
  (e.g. the factorised linear stiffness), with optax's zoom line search.
* :func:`conjugate_gradient` -- matrix-free (Jacobi-preconditioned) CG on a linear operator.
* :func:`direct_solve` -- sparse direct solve of the assembled stiffness (CHOLMOD or SuperLU on
  the host, through ``jax.pure_callback``; see :mod:`jaxlattice.sparse`): the exact linear
  path.

The stopping rule is the same for all: the largest residual force on a free degree of
freedom, relative to the load scale (the max-norm of the scaled gradient), below ``tol``.
Status codes: see :data:`STATUS`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from .model import Model, bond_constants
from .sparse import direct_solve

__all__ = ["STATUS", "CONVERGED", "MAX_STEPS", "NONFINITE", "DIVERGED", "STALLED",
           "SolveInfo", "lbfgs_optax", "lbfgs_preconditioned", "conjugate_gradient", "direct_solve",
           "stiffness_diagonal", "status_name"]

CONVERGED, MAX_STEPS, NONFINITE, DIVERGED, STALLED = 0, 1, 2, 3, 4
#: status code -> name. ``stalled``: the line search can make no more progress (round-off
#: floor, e.g. float32 asked for a tolerance below its precision); the residual says how far
#: it got.
STATUS = {CONVERGED: "converged", MAX_STEPS: "max_steps", NONFINITE: "nonfinite",
          DIVERGED: "diverged", STALLED: "stalled"}
#: scaled displacement (u k / F) beyond which a minimisation is declared diverged
DIVERGENCE_BOUND = 1e8


def status_name(code) -> str:
    return STATUS[int(code)]


class SolveInfo(NamedTuple):
    """What a solver reports: status code, iterations, residual (max scaled force), and the
    number of energy / operator evaluations."""

    status: jax.Array
    iterations: jax.Array
    residual: jax.Array
    evaluations: jax.Array


def _final_status(res, x, it, max_steps, tol, stall=None):
    finite = jnp.isfinite(res) & jnp.all(jnp.isfinite(x))
    big = jnp.max(jnp.abs(jnp.where(jnp.isfinite(x), x, 0.0))) > DIVERGENCE_BOUND
    status = jnp.where(res <= tol, CONVERGED, MAX_STEPS)
    if stall is not None:
        status = jnp.where((res > tol) & stall, STALLED, status)
    status = jnp.where(big, DIVERGED, status)
    return jnp.where(finite, status, NONFINITE).astype(jnp.int32)


def _running(x, it, res, stall, tol, max_steps, stall_steps):
    """The minimisers' loop condition: not converged, within max_steps, finite, bounded and
    still making progress."""
    ok = jnp.isfinite(res) & (jnp.max(jnp.abs(x)) <= DIVERGENCE_BOUND)
    return (res > tol) & (it < max_steps) & ok & (stall < stall_steps)


def _progress(best, stall, v, res):
    """Steps without progress: a lower energy, or (below the energy's round-off) a smaller
    residual, resets the count. Returns ``(best, stall)``."""
    improved = (v < best[0]) | (res < best[1])
    return (jnp.minimum(best[0], v), jnp.minimum(best[1], res)), jnp.where(improved, 0, stall + 1)


def lbfgs_optax(fun, x0: jax.Array, tol: float, max_steps: int, memory: int = 10,
                stall_steps: int = 50, weight: jax.Array | None = None
                ) -> tuple[jax.Array, SolveInfo]:
    """Minimise ``fun`` from ``x0`` with ``optax.lbfgs`` (zoom line search).

    Stops when ``max|grad| <= tol`` (converged), after ``max_steps`` iterations, on a
    non-finite value, when ``max|x|`` exceeds :data:`DIVERGENCE_BOUND` (diverged: the energy
    is unbounded below), or when the energy has not decreased for ``stall_steps`` steps.
    ``weight`` (optional, shape of x) measures the residual as ``max|weight * grad|`` (for a
    change of variables, so the rule stays on the true forces).
    """
    opt = optax.lbfgs(memory_size=memory)
    vg = optax.value_and_grad_from_state(fun)

    def res_of(g):
        return jnp.max(jnp.abs(g if weight is None else weight * g))

    def cond(c):
        x, state, it, res, stall, best, evals = c
        return _running(x, it, res, stall, tol, max_steps, stall_steps)

    def body(c):
        x, state, it, res, stall, best, evals = c
        v, g = vg(x, state=state)
        upd, state = opt.update(g, state, x, value=v, grad=g, value_fn=fun)
        x = optax.apply_updates(x, upd)
        v_new = optax.tree.get(state, "value")
        g_new = optax.tree.get(state, "grad")
        res_new = res_of(g_new)
        best, stall = _progress(best, stall, v_new, res_new)
        evals = evals + jnp.asarray(optax.tree.get(state, "num_linesearch_steps"), jnp.int32)
        return (x, state, it + 1, res_new, stall, best, evals)

    state = opt.init(x0)
    v0, g0 = jax.value_and_grad(fun)(x0)
    zero = jnp.asarray(0, jnp.int32)
    c = (x0, state, zero, res_of(g0), zero, (v0, res_of(g0)), zero + 1)
    x, state, it, res, stall, _, evals = jax.lax.while_loop(cond, body, c)
    status = _final_status(res, x, it, max_steps, tol, stall >= stall_steps)
    return x, SolveInfo(status, it, res, evals)


def lbfgs_preconditioned(fun, x0: jax.Array, tol: float, max_steps: int, precond,
                         memory: int = 10, stall_steps: int = 50
                         ) -> tuple[jax.Array, SolveInfo]:
    r"""Minimise ``fun`` by L-BFGS with the initial inverse Hessian ``H_0 = M`` (``precond``,
    a symmetric positive-definite linear map ``r -> M r``).

    The direction is the two-loop recursion (Nocedal & Wright, Alg. 7.4) with ``M`` in the
    middle, ``d_k = -H_k g_k``; the step length comes from optax's zoom line search (strong
    Wolfe conditions, first guess 1). With ``M`` the inverse of the linear (reference)
    stiffness, a quadratic energy is minimised in one step, and a mildly nonlinear one
    (full springs at small load, one-sided springs with few open contacts) in a handful: the
    history only has to learn ``H^{-1} - M``. Pairs with ``s.y <= 1e-12 |s| |y|`` are not
    stored (H_k stays positive definite); a direction that is not a descent direction is
    replaced by ``-M g``.

    Stops as :func:`lbfgs_optax` (``max|grad| <= tol``, ``max_steps``, non-finite, diverged,
    stalled after ``stall_steps`` steps without progress).
    """
    m = int(memory)
    ls = optax.scale_by_zoom_linesearch(max_linesearch_steps=15, initial_guess_strategy="one")
    dt = x0.dtype

    def direction(g, S, Y, rho, k):
        def newest_first(i, c):
            q, a = c
            j = (k - 1 - i) % m
            ai = rho[j] * jnp.vdot(S[j], q)
            return q - ai * Y[j], a.at[j].set(ai)

        q, a = jax.lax.fori_loop(0, m, newest_first, (g, jnp.zeros(m, dt)))
        r = precond(q)

        def oldest_first(i, r):
            j = (k - m + i) % m
            return r + S[j] * (a[j] - rho[j] * jnp.vdot(Y[j], r))

        d = -jax.lax.fori_loop(0, m, oldest_first, r)
        # a cond, not a where: the fallback's M g (a host solve) runs only when needed
        return jax.lax.cond(jnp.vdot(d, g) < 0, lambda: d, lambda: -precond(g))

    def cond(c):
        x, v, g, S, Y, rho, k, lss, it, res, stall, best, evals = c
        return _running(x, it, res, stall, tol, max_steps, stall_steps)

    def body(c):
        x, v, g, S, Y, rho, k, lss, it, res, stall, best, evals = c
        d = direction(g, S, Y, rho, k)
        upd, lss = ls.update(d, lss, x, value=v, grad=g, value_fn=fun)
        x_new = x + upd
        v_new = optax.tree.get(lss, "value")
        g_new = optax.tree.get(lss, "grad")
        s, y = x_new - x, g_new - g
        sy = jnp.vdot(s, y)
        keep = sy > 1e-12 * jnp.linalg.norm(s) * jnp.linalg.norm(y)
        slot = k % m
        S = jnp.where(keep, S.at[slot].set(s), S)
        Y = jnp.where(keep, Y.at[slot].set(y), Y)
        rho = jnp.where(keep, rho.at[slot].set(1.0 / jnp.where(keep, sy, 1.0)), rho)
        k = k + keep.astype(k.dtype)
        res_new = jnp.max(jnp.abs(g_new))
        best, stall = _progress(best, stall, v_new, res_new)
        evals = evals + jnp.asarray(optax.tree.get(lss, "num_linesearch_steps"), jnp.int32)
        return (x_new, v_new, g_new, S, Y, rho, k, lss, it + 1, res_new, stall, best, evals)

    n = x0.shape[0]
    v0, g0 = jax.value_and_grad(fun)(x0)
    zero = jnp.asarray(0, jnp.int32)
    res0 = jnp.max(jnp.abs(g0))
    c = (x0, v0, g0, jnp.zeros((m, n), dt), jnp.zeros((m, n), dt), jnp.zeros(m, dt), zero,
         ls.init(x0), zero, res0, zero, (v0, res0), zero + 1)
    out = jax.lax.while_loop(cond, body, c)
    x, it, res, stall, evals = out[0], out[8], out[9], out[10], out[12]
    status = _final_status(res, x, it, max_steps, tol, stall >= stall_steps)
    return x, SolveInfo(status, it, res, evals)


def conjugate_gradient(matvec, b: jax.Array, tol: float, max_steps: int,
                       precond: jax.Array | None = None, x0: jax.Array | None = None
                       ) -> tuple[jax.Array, SolveInfo]:
    """Solve ``A x = b`` for a symmetric positive-definite operator ``matvec`` by
    preconditioned conjugate gradients, stopping when ``max|b - A x| <= tol``.

    ``precond``: None, an array (Jacobi: the inverse diagonal, applied elementwise) or a
    callable ``r -> M r`` (any SPD approximation of ``A^{-1}``). When the recursive residual
    meets ``tol`` but the true one does not (round-off floor) the status is ``stalled``."""
    if precond is None:
        M = lambda r: r
    elif callable(precond):
        M = precond
    else:
        M = lambda r: precond * r
    x = jnp.zeros_like(b) if x0 is None else x0
    r = b - matvec(x) if x0 is not None else b
    z = M(r)
    c = (x, r, z, z, jnp.vdot(r, z), jnp.asarray(0))

    def cond(c):
        x, r, z, p, rz, it = c
        res = jnp.max(jnp.abs(r))
        return (res > tol) & (it < max_steps) & jnp.isfinite(res)

    def body(c):
        x, r, z, p, rz, it = c
        Ap = matvec(p)
        alpha = rz / jnp.vdot(p, Ap)
        x = x + alpha * p
        r = r - alpha * Ap
        z = M(r)
        rz_new = jnp.vdot(r, z)
        p = z + (rz_new / rz) * p
        return x, r, z, p, rz_new, it + 1

    x, r, _, _, _, it = jax.lax.while_loop(cond, body, c)
    res = jnp.max(jnp.abs(b - matvec(x)))
    status = _final_status(res, x, it, max_steps, tol, stall=it < max_steps)
    return x, SolveInfo(status, it, res, it + 1)


def stiffness_diagonal(model: Model, theta: dict) -> jax.Array:
    """Diagonal of the scaled linear stiffness on the free dofs ``(n,)`` (for Jacobi
    preconditioning): ``sum_b k_b/k n_b n_b`` on both ends (+ floor springs)."""
    N, D = model.positions.shape
    n = model.ref_vec / model.ref_len[:, None]
    w = (bond_constants(model, theta) / model.k_scale)[:, None] * n * n
    d = (jax.ops.segment_sum(w, model.bond_i, N) + jax.ops.segment_sum(w, model.bond_j, N))
    d = d.ravel()[model.free_dof]
    if model.compliant:
        d = d.at[model.floor_free].add(theta["floor_stiffness"] / model.k_scale)
    return d
