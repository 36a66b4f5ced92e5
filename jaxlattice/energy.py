r"""Spring-network energies as JAX functions of the (scaled) free displacements.

With ``u = s x`` (``s = F/k``, see :mod:`jaxlattice.model`), a bond b joining i and j with
reference vector ``X_b = r_i - r_j``, rest length ``l_b`` and constant ``k_b`` has the
scaled extension ``e_b = (|X_b + s du_b| - l_b) / s``, ``du_b = x_i - x_j``, evaluated in
displacement form,

.. math::  e_b = \frac{2 X_b\cdot du_b + s |du_b|^2}{|X_b + s\,du_b| + |X_b|}
               + \frac{|X_b| - l_b}{s},

so that no large numbers cancel however small the load. The linearised form is
``e_b = n_b . du_b`` with ``n_b = X_b / |X_b|``. The scaled energy is

.. math::  \hat E(x) = \sum_b \tfrac12 \frac{k_b}{k} \epsilon(e_b)^2
           - \hat f\cdot x \;[+\; \tfrac12 \frac{k_f}{k} \sum_{floor} |x_i|^2],

with ``epsilon(e) = e`` (harmonic) or ``min(e, 0)`` (one-sided: compression only), ``f^ =
f/F`` the load and gravity, and the last term only for a compliant floor. Its gradient is
the residual force in units of ``F``; the physical energy is ``E^ F^2 / k``.

Bond force (a scalar, positive in compression): ``f_b = -k_b s epsilon(e_b)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .model import Model, bond_constants, external_force

__all__ = ["displacement_field", "bond_extension", "energy", "bond_forces",
           "particle_spring_forces", "floor_reactions"]


def displacement_field(x: jax.Array, model: Model) -> jax.Array:
    """Scaled free unknowns ``(n,)`` -> scaled displacement of every particle ``(N, D)``."""
    N, D = model.positions.shape
    if model.free_range:  # contiguous free dofs (rough floor): a pad, no scatter
        a, b = model.free_range
        return jnp.pad(x, (a, N * D - b)).reshape(N, D)
    return jnp.zeros(N * D, x.dtype).at[model.free_dof].set(x).reshape(N, D)


def _safe_norm(v: jax.Array) -> jax.Array:
    sq = jnp.sum(v * v, axis=-1)
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def bond_extension(U: jax.Array, model: Model) -> tuple[jax.Array, jax.Array]:
    """Scaled extensions ``e (B,)`` (positive when stretched) and bond directions ``(B, D)``
    (unit vectors along ``r_i - r_j``: reference for linearised springs, deformed otherwise).
    """
    du = _bond_differences(U, model)
    X, L0 = model.ref_vec, model.ref_len
    if model.linear:
        n = X / L0[:, None]
        return jnp.sum(n * du, axis=1), n
    s = model.disp_scale
    b = X + s * du
    L = _safe_norm(b)
    e = (2.0 * jnp.sum(X * du, axis=1) + s * jnp.sum(du * du, axis=1)) / (L + L0)
    if model.prestressed:
        e = e + (L0 - model.rest_len) / s
    n = b / jnp.where(L > 0, L, 1.0)[:, None]
    return e, n


def _bond_differences(U: jax.Array, model: Model) -> jax.Array:
    """``U_i - U_j`` for every bond ``(B, D)``: shifted slices of the site grid for regular
    lattices (a stencil: no gather, and its transpose no scatter), gathers otherwise."""
    if not model.blocks:
        return U[model.bond_i] - U[model.bond_j]
    D = U.shape[1]
    G = U.reshape(model.grid + (D,))
    parts = [(G[tuple(slice(*t) for t in ea)] - G[tuple(slice(*t) for t in eb)]).reshape(-1, D)
             for _, ea, eb in model.blocks]
    return jnp.concatenate(parts, axis=0)


def _active(e: jax.Array, model: Model) -> jax.Array:
    return jnp.minimum(e, 0.0) if model.law == "one-sided" else e


def energy(x: jax.Array, model: Model, theta: dict) -> jax.Array:
    """Scaled energy ``E^(x)`` (see module docstring); ``x`` has shape ``(n_free,)``."""
    U = displacement_field(x, model)
    e, _ = bond_extension(U, model)
    e = _active(e, model)
    kb = bond_constants(model, theta) / model.k_scale
    E = 0.5 * jnp.sum(kb * e * e) - jnp.dot(external_force(model, theta)[model.free_dof], x)
    if model.compliant:
        xf = x[model.floor_free]
        E = E + 0.5 * theta["floor_stiffness"] / model.k_scale * jnp.sum(xf * xf)
    return E


def bond_forces(x: jax.Array, model: Model, theta: dict):
    """Bond forces ``f (B,)`` (physical units, positive in compression), directions
    ``(B, D)`` and scaled extensions ``e (B,)`` at the scaled unknowns ``x``."""
    U = displacement_field(x, model)
    e, n = bond_extension(U, model)
    f = -bond_constants(model, theta) * model.disp_scale * _active(e, model)
    return f, n, e


def particle_spring_forces(f: jax.Array, n: jax.Array, model: Model) -> jax.Array:
    """Net spring force on every particle ``(N, D)``: a compressed bond pushes i along
    ``+n`` (away from j) and j along ``-n``."""
    N = model.positions.shape[0]
    fv = f[:, None] * n
    return (jax.ops.segment_sum(fv, model.bond_i, N) - jax.ops.segment_sum(fv, model.bond_j, N))


def floor_reactions(x: jax.Array, f: jax.Array, n: jax.Array, model: Model,
                    theta: dict) -> jax.Array:
    """Force the support exerts on each floor particle ``(Nf, D)`` (vertical part positive
    up). On held degrees of freedom it balances the springs and external forces; on a
    compliant floor it is the floor spring's force ``-k_f u``."""
    N, D = model.positions.shape
    if model.compliant:
        U = displacement_field(x, model)[model.floor_index]
        return -theta["floor_stiffness"] * model.disp_scale * U
    F = particle_spring_forces(f, n, model).ravel()
    R = -(F + external_force(model, theta) * model.force_scale)
    held = jnp.zeros(N * D, bool).at[model.fixed_dof].set(True)
    R = jnp.where(held, R, 0.0).reshape(N, D)
    return R[model.floor_index]
