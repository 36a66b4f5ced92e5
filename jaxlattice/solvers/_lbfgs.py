"""L-BFGS minimisers of the scaled energy, each reporting a :class:`~.Status`.

* :func:`lbfgs` -- L-BFGS in a jitted ``lax.while_loop``: compact-form directions (around a
  preconditioner such as the factorised linear stiffness where one is given), the full step
  when it satisfies strong Wolfe, optax's zoom line search otherwise.
* :func:`lbfgs_optax` -- ``optax.lbfgs`` (zoom line search) in a jitted ``lax.while_loop``:
  the same iterates as :func:`lbfgs` without a preconditioner, kept as a reference.

Both stop on the largest residual force on a free degree of freedom, relative to the load
scale (the max-norm of the scaled gradient), below ``tol``; when ``max|x|`` exceeds
``bound`` (diverged); on a non-finite value; or after ``stall_steps`` steps without progress.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from ._progress import monitor_in_loop
from ._status import SolveInfo, final_status

__all__ = ["lbfgs", "lbfgs_optax"]

#: the energy's round-off band of the approximate Wolfe test, in units of eps |E|
_APPROX_EPS = 100.0


def _running(x, it, res, stall, tol, max_steps, stall_steps, bound):
    """The minimisers' loop condition: not converged, within max_steps, finite, bounded and
    still making progress."""
    ok = jnp.isfinite(res) & (jnp.max(jnp.abs(x)) <= bound)
    return (res > tol) & (it < max_steps) & ok & (stall < stall_steps)


def _progress(best, stall, v, res):
    """Steps without progress: a lower energy, or (below the energy's round-off) a smaller
    residual, resets the count. Returns ``(best, stall)``."""
    improved = (v < best[0]) | (res < best[1])
    return (jnp.minimum(best[0], v), jnp.minimum(best[1], res)), jnp.where(improved, 0, stall + 1)


def lbfgs_optax(fun, x0: jax.Array, tol: float, max_steps: int, memory: int = 10,
                stall_steps: int = 200, weight: jax.Array | None = None, bound: float = 1e8,
                progress: bool = False) -> tuple[jax.Array, SolveInfo]:
    """Minimise ``fun`` from ``x0`` with ``optax.lbfgs`` (zoom line search).

    Stops when ``max|grad| <= tol`` (converged), after ``max_steps`` iterations, on a
    non-finite value, when ``max|x|`` exceeds ``bound`` (diverged: the energy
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
        return _running(x, it, res, stall, tol, max_steps, stall_steps, bound)

    def body(c):
        x, state, it, res, stall, best, evals = c
        v, g = vg(x, state=state)
        upd, state = opt.update(g, state, x, value=v, grad=g, value_fn=fun)
        x = optax.apply_updates(x, upd)
        v_new = optax.tree.get(state, "value")
        g_new = optax.tree.get(state, "grad")
        res_new = res_of(g_new)
        best, stall = _progress(best, stall, v_new, res_new)
        if progress:
            monitor_in_loop(it + 1, res_new)
        evals = evals + jnp.asarray(optax.tree.get(state, "num_linesearch_steps"), jnp.int32)
        return (x, state, it + 1, res_new, stall, best, evals)

    state = opt.init(x0)
    v0, g0 = jax.value_and_grad(fun)(x0)
    zero = jnp.asarray(0, jnp.int32)
    c = (x0, state, zero, res_of(g0), zero, (v0, res_of(g0)), zero + 1)
    x, state, it, res, stall, _, evals = jax.lax.while_loop(cond, body, c)
    status = final_status(res, x, tol, bound, stall >= stall_steps)
    return x, SolveInfo(status, it, res, evals)


def _accept_full_step(v, gd, v1, g1, d) -> jax.Array:
    """Whether the full step (energy ``v1``, gradient ``g1`` at ``x + d``; ``v``, ``gd = g.d``
    at x) is kept: strong Wolfe (``c1 = 1e-4``, ``c2 = 0.9``), or, where the energy's change
    is within its rounding, the approximate Wolfe conditions on the slope (Hager & Zhang
    2005): near the minimum of a heavily loaded scene (gravity) the energy's decrease falls
    below ``eps |E|`` long before the forces reach tol."""
    g1d = jnp.vdot(g1, d)
    finite = jnp.isfinite(v1) & jnp.all(jnp.isfinite(g1))
    wolfe = (v1 <= v + 1e-4 * gd) & (jnp.abs(g1d) <= 0.9 * jnp.abs(gd))
    band = _APPROX_EPS * jnp.finfo(g1.dtype).eps * jnp.abs(v)
    approx = (v1 <= v + band) & ((2 * 1e-4 - 1) * gd >= g1d) & (g1d >= 0.9 * gd)
    return finite & (wolfe | approx)


def _store_pair(s, y, d, S, Y, SY, YMY, k, gamma, m: int, pre: bool):
    """The step's pair ``(s, y)`` into the history (slot ``k mod m``) when it has curvature
    (``s.y > 1e-12 |s| |y|``), the small matrices ``S Y^T`` (and ``Y Y^T`` without a
    preconditioner) updated by one row and column, and H_0's scale: ``s.y / y.y`` of the
    newest pair without a preconditioner; when no pair can be stored (no curvature along d:
    a flat or unbounded direction) and the line search went further than d, H_0 grows by
    that factor, so an unbounded energy is followed geometrically and reported diverged
    instead of crawling to max_steps. Returns ``(S, Y, SY, YMY, keep, gamma)``."""
    sy, yy, ns = jnp.vdot(s, y), jnp.vdot(y, y), jnp.linalg.norm(s)
    keep = sy > 1e-12 * ns * jnp.sqrt(yy)
    slot = k % m
    # in-place updates of the history (a where over the whole buffer would copy it)
    S = S.at[slot].set(jnp.where(keep, s, S[slot]))
    Y = Y.at[slot].set(jnp.where(keep, y, Y[slot]))
    ys, sy_col = Y @ s, S @ y
    SY = jnp.where(keep, SY.at[slot, :].set(ys).at[:, slot].set(sy_col), SY)
    if not pre:
        yy_col = Y @ y
        YMY = jnp.where(keep, YMY.at[slot, :].set(yy_col).at[:, slot].set(yy_col), YMY)
    alpha = ns / jnp.maximum(jnp.linalg.norm(d), jnp.finfo(s.dtype).tiny)
    grown = jnp.where(alpha > 1.0, gamma * alpha, gamma)
    if pre:
        gamma = jnp.where(keep, gamma, grown)
    else:
        gamma = jnp.where(keep, sy / jnp.where(keep, yy, 1.0), grown)
    return S, Y, SY, YMY, keep, gamma


def _compact_direction(g, Mg, S, MY, SY, YMY, k, gamma, m: int):
    """``H_k g`` from the compact representation (see :func:`lbfgs`)."""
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
    R = jnp.triu(SYc) + jnp.diag(empty.astype(g.dtype))
    t = jax.scipy.linalg.solve_triangular(R, a, lower=False)
    u = jax.scipy.linalg.solve_triangular(
        R, jnp.diag(SYc) * t + gamma * (YYc @ t) - gamma * b, trans="T", lower=False)
    us = jnp.zeros(m, g.dtype).at[idx].set(u)
    ws = jnp.zeros(m, g.dtype).at[idx].set(-t)
    return gamma * Mg + us @ S + gamma * (ws @ MY)


def lbfgs(fun, x0: jax.Array, tol: float, max_steps: int, precond=None, memory: int = 10,
          stall_steps: int = 200, start=None, bound: float = 1e8, progress: bool = False
          ) -> tuple[jax.Array, SolveInfo]:
    r"""Minimise ``fun`` by L-BFGS (Nocedal & Wright, Alg. 7.4/7.5) with the initial inverse
    Hessian ``H_0 = M`` (``precond``: a symmetric positive-definite linear map ``r -> M r``)
    or, without one, ``H_0 = gamma I``, ``gamma = s.y / y.y`` of the newest pair (where no
    pair can be stored -- no curvature along the step -- ``H_0`` grows by the line search's
    step factor, so an unbounded energy is reported ``diverged``).

    The direction ``d = -H_k g_k`` comes from the compact representation of ``H_k`` (Byrd,
    Nocedal & Schnabel 1994) around ``H_0``: one application of M per step, the rows
    ``M y`` of the history taken from differences of successive ``M g``.

    Each step tries the full step ``x + d`` first and keeps it when it
    satisfies the strong Wolfe conditions (``c1 = 1e-4``, ``c2 = 0.9``), or, where the
    energy's change is within its round-off (``100 eps |E|``), Hager & Zhang's approximate
    Wolfe conditions on the slope, ``(2 c1 - 1) g.d >= g_1.d >= c2 g.d``: one evaluation, no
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
    displacement: 0 and minus the load), saving one evaluation. ``progress``: report the
    iteration and residual to :mod:`._progress` as it goes.
    """
    m = int(memory)
    ls = optax.scale_by_zoom_linesearch(max_linesearch_steps=15, initial_guess_strategy="one")
    dt = x0.dtype
    vg = jax.value_and_grad(fun)
    pre = precond is not None

    def cond(c):
        x, v, g, Mg, S, Y, MY, SY, YMY, k, gamma, pend, it, res, stall, best, evals = c
        return _running(x, it, res, stall, tol, max_steps, stall_steps, bound)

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
        d = -_compact_direction(g, Mg, S, MY, SY, YMY, k, gamma, m)
        # not a descent direction (round-off in the history): -gamma g
        d = jnp.where(jnp.vdot(d, g) < 0, d, -gamma * g)
        gd = jnp.vdot(g, d)
        x1 = x + d
        v1, g1 = vg(x1)
        wolfe = _accept_full_step(v, gd, v1, g1, d)

        def zoom():
            lss = ls.init(x)
            upd, lss = ls.update(d, lss, x, value=v, grad=g, value_fn=fun)
            n_ls = jnp.asarray(optax.tree.get(lss, "num_linesearch_steps"), jnp.int32)
            return x + upd, optax.tree.get(lss, "value"), optax.tree.get(lss, "grad"), n_ls

        no_ls = jnp.asarray(0, jnp.int32)
        x_new, v_new, g_new, n_ls = jax.lax.cond(wolfe, lambda: (x1, v1, g1, no_ls), zoom)
        S, Y, SY, YMY, keep, gamma = _store_pair(x_new - x, g_new - g, d, S, Y, SY, YMY, k,
                                                 gamma, m, pre)
        k = k + keep.astype(k.dtype)
        res_new = jnp.max(jnp.abs(g_new))
        best, stall = _progress(best, stall, v_new, res_new)
        if progress:
            monitor_in_loop(it + 1, res_new)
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
    status = final_status(res, x, tol, bound, stall >= stall_steps)
    return x, SolveInfo(status, it, res, evals)
