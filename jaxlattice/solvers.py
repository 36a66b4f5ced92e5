"""Minimisers and linear solvers for the scaled energy, each reporting a status.

* :func:`lbfgs` -- L-BFGS in a jitted ``lax.while_loop``: compact-form directions (around a
  preconditioner such as the factorised linear stiffness where one is given), the full step
  when it satisfies strong Wolfe, optax's zoom line search otherwise.
* :func:`lbfgs_optax` -- ``optax.lbfgs`` (zoom line search) in a jitted ``lax.while_loop``.
* :func:`conjugate_gradient` -- matrix-free (Jacobi-preconditioned) CG on a linear operator.
* :func:`direct_solve` -- sparse direct solve of the assembled stiffness (CHOLMOD or SuperLU on
  the host, through a Python callback; see :mod:`jaxlattice.sparse`): the exact linear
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
           "SolveInfo", "lbfgs", "lbfgs_optax", "conjugate_gradient",
           "direct_solve", "stiffness_diagonal", "status_name"]

CONVERGED, MAX_STEPS, NONFINITE, DIVERGED, STALLED = 0, 1, 2, 3, 4
#: status code -> name. ``stalled``: the line search can make no more progress (round-off
#: floor, e.g. float32 asked for a tolerance below its precision); the residual says how far
#: it got.
STATUS = {CONVERGED: "converged", MAX_STEPS: "max_steps", NONFINITE: "nonfinite",
          DIVERGED: "diverged", STALLED: "stalled"}
#: scaled displacement (u k / F) beyond which a minimisation is declared diverged
DIVERGENCE_BOUND = 1e8
#: the L-BFGS of ``backend = "optax"`` without a preconditioner: "compact" (:func:`lbfgs`:
#: compact-form directions, full step when it satisfies strong Wolfe, optax's zoom line
#: search otherwise) or "optax.lbfgs" (:func:`lbfgs_optax`, optax's own solver; the same
#: iterates up to round-off, ~2x slower per step on large lattices). Read when a solve is
#: compiled; benchmarks switch it in a fresh process.
LBFGS_ENGINE = "compact"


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


def lbfgs(fun, x0: jax.Array, tol: float, max_steps: int, precond=None, memory: int = 10,
          stall_steps: int = 50, start=None) -> tuple[jax.Array, SolveInfo]:
    r"""Minimise ``fun`` by L-BFGS (Nocedal & Wright, Alg. 7.4/7.5) with the initial inverse
    Hessian ``H_0 = M`` (``precond``: a symmetric positive-definite linear map ``r -> M r``)
    or, without one, ``H_0 = gamma I``, ``gamma = s.y / y.y`` of the newest pair (where no
    pair can be stored -- no curvature along the step -- ``H_0`` grows by the line search's
    step factor, so an unbounded energy is reported ``diverged``).

    The direction ``d = -H_k g_k`` comes from the compact representation of ``H_k`` (Byrd,
    Nocedal & Schnabel 1994) around ``H_0``: one application of M per step, the rows
    ``M y`` of the history taken from differences of successive ``M g``.

    Each step tries the full step ``x + d`` first and keeps it when it
    satisfies the strong Wolfe conditions (``c1 = 1e-4``, ``c2 = 0.9``): one evaluation, no
    line-search bookkeeping. Otherwise optax's zoom line search (strong Wolfe, first guess
    1) finds the step. Pairs with ``s.y <= 1e-12 |s| |y|`` are not stored (``H_k`` stays
    positive definite); a direction that is not a descent direction is replaced by
    ``-gamma g``. With ``M`` the inverse of the linear (reference) stiffness, a quadratic
    energy is minimised in one step and a mildly nonlinear one (full springs at small load,
    one-sided springs with few open contacts) in a handful: the history only has to learn
    ``H^{-1} - M``.

    Stops as :func:`lbfgs_optax` (``max|grad| <= tol``, ``max_steps``, non-finite, diverged,
    stalled after ``stall_steps`` steps without progress). ``start``: the value and gradient
    of ``fun`` at ``x0`` when the caller knows them (an unstressed network at zero
    displacement: 0 and minus the load), saving one evaluation.
    """
    m = int(memory)
    ls = optax.scale_by_zoom_linesearch(max_linesearch_steps=15, initial_guess_strategy="one")
    dt = x0.dtype
    vg = jax.value_and_grad(fun)
    pre = precond is not None

    def compact(g, Mg, S, Y, MY, SY, YMY, k, gamma):
        # Byrd, Nocedal & Schnabel (1994), eq. (2.6) with H_0 = gamma M (M = I without a
        # preconditioner), in chronological order (empty slots first; their rows are zero and
        # decouple):
        #   H g = gamma M g + S^T u - gamma (M Y)^T t,  t = R^{-1} S g,
        #   u = R^{-T} ((D + gamma Y M Y^T) t - gamma (M Y) g),
        # R = triu(S Y^T), D = diag(S Y^T): seven matrix-vector products with the (m, n)
        # history, one application of M (the rows M y come from differences of M g), instead
        # of the two-loop recursion's 4m dependent dot/axpy passes
        idx = (k + jnp.arange(m)) % m
        empty = jnp.arange(m) < m - jnp.minimum(k, m)
        a, b = (S @ g)[idx], (MY @ g)[idx]
        SYc, YYc = SY[idx][:, idx], YMY[idx][:, idx]
        R = jnp.triu(SYc) + jnp.diag(empty.astype(dt))
        t = jax.scipy.linalg.solve_triangular(R, a, lower=False)
        u = jax.scipy.linalg.solve_triangular(
            R, jnp.diag(SYc) * t + gamma * (YYc @ t) - gamma * b, trans="T", lower=False)
        us = jnp.zeros(m, dt).at[idx].set(u)
        ws = jnp.zeros(m, dt).at[idx].set(-t)
        return gamma * Mg + us @ S + gamma * (ws @ MY)

    def cond(c):
        x, v, g, Mg, S, Y, MY, SY, YMY, k, gamma, pend, it, res, stall, best, evals = c
        return _running(x, it, res, stall, tol, max_steps, stall_steps)

    def body(c):
        x, v, g, Mg_prev, S, Y, MY, SY, YMY, k, gamma, pend, it, res, stall, best, evals = c
        if pre:
            # M appears once per step (a host solve, or a multigrid V-cycle compiled inline);
            # the pair stored last step gets its row M y = M g - M g_prev now
            Mg = precond(g)
            slot = (k - 1) % m
            my = Mg - Mg_prev
            MY = MY.at[slot].set(jnp.where(pend, my, MY[slot]))
            col = Y @ my
            YMY = jnp.where(pend, YMY.at[slot, :].set(col).at[:, slot].set(col), YMY)
        else:
            Mg = g
        d = -compact(g, Mg, S, Y, MY, SY, YMY, k, gamma)
        # not a descent direction (round-off in the history): -gamma g
        d = jnp.where(jnp.vdot(d, g) < 0, d, -gamma * g)
        gd = jnp.vdot(g, d)
        x1 = x + d
        v1, g1 = vg(x1)
        wolfe = ((v1 <= v + 1e-4 * gd) & (jnp.abs(jnp.vdot(g1, d)) <= 0.9 * jnp.abs(gd))
                 & jnp.isfinite(v1))

        def zoom():
            lss = ls.init(x)
            upd, lss = ls.update(d, lss, x, value=v, grad=g, value_fn=fun)
            n_ls = jnp.asarray(optax.tree.get(lss, "num_linesearch_steps"), jnp.int32)
            return x + upd, optax.tree.get(lss, "value"), optax.tree.get(lss, "grad"), n_ls

        no_ls = jnp.asarray(0, jnp.int32)
        x_new, v_new, g_new, n_ls = jax.lax.cond(wolfe, lambda: (x1, v1, g1, no_ls), zoom)
        s, y = x_new - x, g_new - g
        sy, yy, ns = jnp.vdot(s, y), jnp.vdot(y, y), jnp.linalg.norm(s)
        keep = sy > 1e-12 * ns * jnp.sqrt(yy)
        slot = k % m
        # in-place updates of the history (a where over the whole buffer would copy it)
        S = S.at[slot].set(jnp.where(keep, s, S[slot]))
        Y = Y.at[slot].set(jnp.where(keep, y, Y[slot]))
        # the small matrices, one row/column per pair
        ys, sy_col = Y @ s, S @ y
        SY = jnp.where(keep, SY.at[slot, :].set(ys).at[:, slot].set(sy_col), SY)
        if not pre:
            yy_col = Y @ y
            YMY = jnp.where(keep, YMY.at[slot, :].set(yy_col).at[:, slot].set(yy_col), YMY)
        # H_0's scale: s.y / y.y from the newest pair (no preconditioner); when no pair can
        # be stored (no curvature along d: a flat or unbounded direction) and the line search
        # went further than d, H_0 grows by that factor, so an unbounded energy is followed
        # geometrically and reported diverged instead of crawling to max_steps
        alpha = ns / jnp.maximum(jnp.linalg.norm(d), jnp.finfo(dt).tiny)
        grown = jnp.where(alpha > 1.0, gamma * alpha, gamma)
        if pre:
            gamma = jnp.where(keep, gamma, grown)
        else:
            gamma = jnp.where(keep, sy / jnp.where(keep, yy, 1.0), grown)
        k = k + keep.astype(k.dtype)
        res_new = jnp.max(jnp.abs(g_new))
        best, stall = _progress(best, stall, v_new, res_new)
        evals = evals + 1 + n_ls
        return (x_new, v_new, g_new, Mg, S, Y, MY if pre else Y, SY, YMY, k, gamma, keep,
                it + 1, res_new, stall, best, evals)

    n = x0.shape[0]
    v0, g0 = vg(x0) if start is None else start
    zero = jnp.asarray(0, jnp.int32)
    res0 = jnp.max(jnp.abs(g0))
    hist = lambda: jnp.zeros((m, n), dt)
    c = (x0, v0, g0, jnp.zeros_like(g0), hist(), hist(), hist(), jnp.zeros((m, m), dt),
         jnp.zeros((m, m), dt), zero, jnp.asarray(1.0, dt), jnp.asarray(False), zero, res0,
         zero, (v0, res0), zero + 1)
    out = jax.lax.while_loop(cond, body, c)
    x, it, res, stall, evals = out[0], out[12], out[13], out[14], out[16]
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
        return x + alpha * p, r - alpha * Ap, p, rz_new, it + 1

    x, r, _, _, it = jax.lax.while_loop(cond, body, c)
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
