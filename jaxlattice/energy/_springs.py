r"""Spring-network energies as JAX functions of the (scaled) free displacements.

With ``u = s x`` (``s = F/k``, see :mod:`jaxlattice.model`), a bond b joining i and j with
reference vector ``X_b = r_i - r_j``, rest length ``l_b`` and constant ``k_b`` has the
scaled extension ``e_b = (|X_b + s du_b| - l_b) / s``, ``du_b = x_i - x_j``, evaluated in
displacement form,

.. math::  e_b = \frac{2 X_b\cdot du_b + s |du_b|^2}{|X_b + s\,du_b| + |X_b|}
               + \frac{|X_b| - l_b}{s},

so that no large numbers cancel however small the load. The scaled energy is

.. math::  \hat E(x) = \sum_b \tfrac12 \frac{k_b}{k} \epsilon(e_b)^2
           - \hat f\cdot x \;[+\; \tfrac12 \frac{k_f}{k} \sum_{floor} |x_i|^2],

The linear model (``linear = true``) is the exact second-order expansion of this energy
about the reference configuration: with ``n_b = X_b / |X_b|``, ``e^0_b = (|X_b| - l_b)/s``
(the prestrain, zero unless a network's rest lengths differ from its lengths) and the
transverse part ``du_perp = du - (n_b . du) n_b``,

.. math::  e_b = e^0_b + n_b\cdot du_b + \frac{s}{2|X_b|} |du_\perp|^2 + O(du^3)
   \;\Rightarrow\;
   \tfrac12 e_b^2 \simeq \tfrac12 (e^0_b + n_b\cdot du_b)^2 + \tfrac12 c_b |du_\perp|^2,

``c_b = s e^0_b / |X_b| = (|X_b| - l_b)/|X_b|`` (:func:`~jaxlattice.network.stress_ratio`):
the axial spring plus the stress (geometric) stiffness ``-(f_b/|X_b|)(I - n_b n_b)`` of the
bond's reference force, which makes the linear response of a prestressed network (a packing
carrying its weight) the exact small-load limit of the full one. One-sided springs take
``epsilon`` of the axial part and the stress stiffness of the bonds compressed at the
reference.

with ``epsilon(e) = e`` (harmonic) or ``min(e, 0)`` (one-sided: compression only), ``f^ =
f/F`` the load and gravity, and the last term only for a compliant floor. Its gradient is
the residual force in units of ``F``; the physical energy is ``E^ F^2 / k``.

Bond force (a scalar, positive in compression): ``f_b = -k_b s epsilon(e_b)``.

Derivatives. :func:`energy` is a ``jax.custom_jvp`` whose rule uses the hand-written gradient
of :func:`energy_and_grad`, ``dE/dx = sum_b (k_b/k) epsilon(e_b) dir_b (on i; minus on j) -
f^ [+ k_f/k x on the floor]``, with ``dir_b = d e_b / d du_b`` (``n_b`` for linearised springs,
the deformed unit vector ``(X_b + s du_b) / |X_b + s du_b|`` otherwise). It is one fused pass
over the bonds instead of autodiff's reverse sweep (3x faster for full springs on the CPU);
higher derivatives (Hessian-vector products, implicit differentiation with respect to the
spring constants) differentiate that gradient, and derivatives with respect to ``theta``
come from the energy formula itself. ``_energy_formula`` is the plain definition the tests
compare against.

Regular lattices (triangular, simple cubic: ``model.block_vec`` set) evaluate that pass as
a stencil (:func:`_stencil_springs`): each block of bonds is a shifted slice of the site
grid, one array per displacement component, the block's reference vectors compile-time
constants, the forces returned to the sites by padding: on the CPU several times faster
than the ``(B, D)`` bond-list form (``experiments/bench_equilibrium.py`` measures it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from ..network import (
    Model,
    Params,
    block_constants,
    bond_constants,
    external_force,
    free_part,
    pad_config,
)

__all__ = ["displacement_field", "rotation_field", "bond_extension", "energy",
           "energy_and_grad", "bond_forces", "tangential_forces", "particle_spring_forces",
           "floor_reactions"]


def displacement_field(x: jax.Array, model: Model) -> jax.Array:
    """Scaled free unknowns ``(n,)`` -> scaled displacement of every particle ``(N, D)``
    (a frictional network's rotations, which follow the translations, left out)."""
    N, D = model.positions.shape
    if model.friction is not None:
        x = x[:model.n_translations]
    if model.free_range:  # contiguous free dofs (rough floor): a pad, no scatter
        a, b = model.free_range
        return jnp.pad(x, (a, N * D - b)).reshape(N, D)
    return jnp.zeros(N * D, x.dtype).at[model.free_dof].set(x).reshape(N, D)


def rotation_field(x: jax.Array, model: Model) -> jax.Array:
    """Scaled free unknowns ``(n,)`` -> scaled rotation of every particle ``(N, R)`` (R = 1
    in 2D: the angle about z, counter-clockwise; 3 in 3D: the rotation vector), zero where
    the model has no rotation (frictionless networks: ``(N, R)`` zeros). Radians times
    ``1 / s``: the physical rotation is ``s`` times it."""
    N, D = model.positions.shape
    R = 1 if D == 2 else 3
    z = jnp.zeros(N * R, x.dtype)
    if model.friction is None:
        return z.reshape(N, R)
    return z.at[model.friction.free_rot].set(x[model.n_translations:]).reshape(N, R)


def free_external(model: Model, theta) -> jax.Array:
    """The external force / F on the unknowns ``(n,)`` (zero on a frictional network's
    rotations: no external torque)."""
    f = external_force(model, theta)[model.free_dof]
    if model.friction is None:
        return f
    return jnp.concatenate([f, jnp.zeros(model.friction.n_rot, f.dtype)])


def _tangential_slips(x: jax.Array, du: jax.Array, model: Model) -> jax.Array:
    """The scaled tangential displacements of the contact points ``(B, D-1)`` (module
    docstring of :mod:`jaxlattice.network._friction`)."""
    fr = model.friction
    phi = rotation_field(x, model)
    return (jnp.einsum("bad,bd->ba", fr.t, du)
            + jnp.einsum("bar,br->ba", fr.arm_i, phi[model.bond_i])
            + jnp.einsum("bar,br->ba", fr.arm_j, phi[model.bond_j]))


def _friction_term(x: jax.Array, du: jax.Array, kb: jax.Array, model: Model):
    """A frictional network's tangential springs: their scaled energy ``sum 1/2 kt d^2 -
    T d``, the forces on the bonds' translations ``(B, D)`` (as the axial ones: ``+`` on
    i, ``-`` on j) and the gradient on the free rotations ``(n_r,)``."""
    fr = model.friction
    N, D = model.positions.shape
    d = _tangential_slips(x, du, model)
    kt = (kb * fr.ratio)[:, None]
    q = kt * d - fr.force  # dE/d(slip) per bond and direction
    E = jnp.sum(0.5 * kt * d * d - fr.force * d)
    F = jnp.einsum("ba,bad->bd", q, fr.t)
    tor = (jax.ops.segment_sum(jnp.einsum("ba,bar->br", q, fr.arm_i), model.bond_i, N)
           + jax.ops.segment_sum(jnp.einsum("ba,bar->br", q, fr.arm_j), model.bond_j, N))
    return E, F, tor.reshape(-1)[fr.free_rot]


def _rolling_holds(x: jax.Array, kb: jax.Array, model: Model):
    """The springs that hold the rolling modes of a frictional network's particles that can
    only roll (:mod:`jaxlattice.network._friction`): their scaled energy ``sum 1/2 k_h
    (g . x)^2`` and its gradient ``(n,)``; ``(0, None)`` when there is none."""
    fr = model.friction
    if fr is None or fr.hold_bond is None:
        return 0.0, None
    cols = jnp.maximum(fr.hold_cols, 0)  # a held dof's column (-1) has a zero coefficient
    kh = kb[fr.hold_bond] * fr.hold_ratio
    s = jnp.sum(fr.hold_vals * x[cols], axis=1)
    g = jnp.zeros_like(x).at[cols].add((kh * s)[:, None] * fr.hold_vals)
    return 0.5 * jnp.sum(kh * s * s), g


def tangential_forces(x: jax.Array, model: Model, theta) -> jax.Array:
    """Tangential contact force on each bond's first particle ``(B, D)`` (physical units;
    zero on a frictionless network): ``-(k_t d - T)`` along the tangent basis."""
    if model.friction is None:
        return jnp.zeros((model.bond_i.shape[0], model.dim), x.dtype)
    du = _bond_differences(displacement_field(x, model), model)
    kb = bond_constants(model, theta) / model.k_scale
    # the translational gradient on the bonds is minus the force on i, in units of F
    return -model.force_scale * _friction_term(x, du, kb, model)[1]


def _safe_norm(v: jax.Array) -> jax.Array:
    sq = jnp.sum(v * v, axis=-1)
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def bond_extension(U: jax.Array, model: Model) -> tuple[jax.Array, jax.Array]:
    """Scaled extensions ``e (B,)`` (positive when stretched) and bond directions ``(B, D)``
    (unit vectors along ``r_i - r_j``: reference for linearised springs, deformed otherwise).
    For the linear model ``e`` is the axial part ``e^0 + n . du`` (module docstring)."""
    return _extension(_bond_differences(U, model), model)


def _extension(du: jax.Array, model: Model) -> tuple[jax.Array, jax.Array]:
    """:func:`bond_extension` of the bond differences ``du (B, D)``."""
    X, L0 = model.ref_vec, model.ref_len
    if model.linear:
        n = X / L0[:, None]
        e = jnp.sum(n * du, axis=1)
        if model.prestressed:
            e = e + (L0 - model.rest_len) / model.disp_scale
        return e, n
    s = model.disp_scale
    b = X + s * du
    L = _safe_norm(b)
    e = (2.0 * jnp.sum(X * du, axis=1) + s * jnp.sum(du * du, axis=1)) / (L + L0)
    n = b / jnp.where(L > 0, L, 1.0)[:, None]
    if model.plane is not None:  # a contact with a plane: along its fixed normal
        n0 = X / L0[:, None]
        e = jnp.where(model.plane, jnp.sum(n0 * du, axis=1), e)
        n = jnp.where(model.plane[:, None], n0, n)
    if model.prestressed:
        e = e + (L0 - model.rest_len) / s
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


def _stress_stiffness(model: Model) -> bool:
    """Whether the energy has the stress-stiffness term (the linear model of a prestressed
    network)."""
    return model.linear and model.stress_ratio is not None


def _transverse(du: jax.Array, n: jax.Array, kb: jax.Array, model: Model):
    """The stress stiffness's energy ``sum_b c_b kb_b |du_perp|^2 / 2`` and its gradient on
    the bonds ``(B, D)`` (module docstring)."""
    g = kb * model.stress_ratio
    perp = du - jnp.sum(n * du, axis=1, keepdims=True) * n
    return 0.5 * jnp.sum(g * jnp.sum(perp * perp, axis=1)), g[:, None] * perp


def _energy_formula(x: jax.Array, model: Model, theta: Params) -> jax.Array:
    """Scaled energy ``E^(x)`` by its definition (see module docstring)."""
    U = displacement_field(x, model)
    du = _bond_differences(U, model)
    e, n = _extension(du, model)
    e = _active(e, model)
    kb = bond_constants(model, theta) / model.k_scale
    E = 0.5 * jnp.sum(kb * e * e) - jnp.dot(free_external(model, theta), x)
    if _stress_stiffness(model):
        E = E + _transverse(du, n, kb, model)[0]
    if model.friction is not None:
        E = E + _friction_term(x, du, kb, model)[0] + _rolling_holds(x, kb, model)[0]
    if model.compliant:
        xf = x[model.floor_free]
        E = E + 0.5 * theta.floor_stiffness / model.k_scale * jnp.sum(xf * xf)
    return E


def _bond_scatter(F: jax.Array, model: Model) -> jax.Array:
    """Transpose of :func:`_bond_differences`: ``(B, D)`` bond vectors -> ``(N, D)``,
    ``+F_b`` on i and ``-F_b`` on j (shifted adds on the site grid for stencil lattices)."""
    N, D = model.positions.shape
    if not model.blocks:
        return (jax.ops.segment_sum(F, model.bond_i, N)
                - jax.ops.segment_sum(F, model.bond_j, N))
    G = jnp.zeros(model.grid + (D,), F.dtype)
    off = 0
    for _, ea, eb in model.blocks:
        sa = tuple(slice(*t) for t in ea)
        shape = tuple(len(range(*t)) for t in ea) + (D,)
        m = int(np.prod(shape[:-1]))
        Fb = F[off:off + m].reshape(shape)
        off += m
        G = G.at[sa].add(Fb).at[tuple(slice(*t) for t in eb)].add(-Fb)
    return G.reshape(N, D)


def _row_constant(values, ndim: int, dtype):
    """Per-row constants of a stencil block: a float when all rows agree, else an array
    ``(rows, 1, ...)`` of ``dtype`` that broadcasts over the block."""
    values = np.asarray(values, np.float64)
    if np.all(values == values[0]):
        return float(values[0])
    return values.reshape((-1,) + (1,) * (ndim - 1)).astype(dtype)


def _is_const_zero(c) -> bool:
    return isinstance(c, float) and c == 0.0


def _stencil_springs(x: jax.Array, model: Model, theta: Params):
    """Spring energy and ``V (N, D)``, its gradient with respect to every particle's scaled
    displacement, on a regular lattice: every stencil block is a shifted slice of the site
    grid, with one array per displacement component (no ``(B, D)`` arrays, whose short
    minor axis the CPU backend handles 5-10x slower) and the block's reference vector a
    compile-time constant; forces go back to the sites by padding, not scatter."""
    N, D = model.positions.shape
    G = displacement_field(x, model).reshape(model.grid + (D,))
    comps = [G[..., c] for c in range(D)]
    s = model.disp_scale
    consts = block_constants(model, theta)
    E = jnp.zeros((), x.dtype)
    acc = [jnp.zeros(model.grid, x.dtype) for _ in range(D)]
    off = 0
    for (_, ea, eb), rows, (kb, _) in zip(model.blocks, model.block_vec, consts, strict=True):
        shape = tuple(len(range(*t)) for t in ea)
        m = int(np.prod(shape))
        if m == 0:
            continue
        sa, sb = tuple(slice(*t) for t in ea), tuple(slice(*t) for t in eb)
        du = [u[sa] - u[sb] for u in comps]
        X = [_row_constant(r, len(shape), x.dtype) for r in rows]
        L0 = _row_constant(np.sqrt(np.sum(np.square(rows), axis=0)), len(shape), x.dtype)
        if model.linear:
            n = [Xc / L0 for Xc in X]
            e = sum(nc * dc for nc, dc in zip(n, du, strict=True) if not _is_const_zero(nc))
            if model.prestressed:
                e = e + (L0 - model.rest_len[off:off + m].reshape(shape)) / s
        else:
            b = [Xc + s * dc for Xc, dc in zip(X, du, strict=True)]
            # |b| floored at sqrt(tiny) > 0: a collapsed bond (b = 0) gets n = 0 and finite
            # derivatives, at the cost of one max instead of two selects
            L = jnp.sqrt(jnp.maximum(sum(bc * bc for bc in b), np.finfo(x.dtype).tiny))
            e = (2.0 * sum(Xc * dc for Xc, dc in zip(X, du, strict=True) if not _is_const_zero(Xc))
                 + s * sum(dc * dc for dc in du)) / (L + L0)
            if model.prestressed:
                e = e + (L0 - model.rest_len[off:off + m].reshape(shape)) / s
            inv = 1.0 / L
            n = [bc * inv for bc in b]
        e = _active(e, model)
        ke = kb * e
        E = E + 0.5 * jnp.sum(ke * e)
        pa, pb = pad_config(ea, model.grid), pad_config(eb, model.grid)
        zero = jnp.zeros((), x.dtype)
        for c in range(D):
            if _is_const_zero(n[c]):
                continue
            Fc = ke * n[c]
            acc[c] = acc[c] + jax.lax.pad(Fc, zero, pa) - jax.lax.pad(Fc, zero, pb)
        off += m
    return E, jnp.stack(acc, axis=-1).reshape(N, D)


def _stencil_energy_and_grad(x: jax.Array, model: Model, theta: Params):
    """:func:`energy_and_grad` on a regular lattice (see :func:`_stencil_springs`), without
    the floor term."""
    E, V = _stencil_springs(x, model, theta)
    N, D = model.positions.shape
    fext = free_part(external_force(model, theta).reshape(N, D), model)
    return E - jnp.dot(fext, x), free_part(V, model) - fext


def _bond_list_energy_and_grad(x: jax.Array, model: Model, theta: Params):
    """:func:`energy_and_grad` over the bond list (any network), without the floor term."""
    E, V, rot = _bond_list_springs(x, model, theta)
    fext = free_external(model, theta)
    g = free_part(V, model)
    if rot is not None:
        g = jnp.concatenate([g, rot])
        Eh, gh = _rolling_holds(x, bond_constants(model, theta) / model.k_scale, model)
        if gh is not None:
            E, g = E + Eh, g + gh
    return E - jnp.dot(fext, x), g - fext


def _bond_list_springs(x: jax.Array, model: Model, theta: Params):
    """Spring energy, its gradient ``V (N, D)`` with respect to every particle's scaled
    displacement and (frictional networks; else None) its gradient on the free rotations
    ``(n_r,)``, over the bond list (any network; with the stress stiffness of a prestressed
    linear model)."""
    # the directions _extension returns are d e_b / d du_b (reference n_b when
    # linearised, the deformed unit vector otherwise)
    du = _bond_differences(displacement_field(x, model), model)
    e, n = _extension(du, model)
    e = _active(e, model)
    kb = bond_constants(model, theta) / model.k_scale
    ke = kb * e
    E, F = 0.5 * jnp.sum(ke * e), ke[:, None] * n
    if _stress_stiffness(model):
        Et, Ft = _transverse(du, n, kb, model)
        E, F = E + Et, F + Ft
    rot = None
    if model.friction is not None:
        Ef, Ff, rot = _friction_term(x, du, kb, model)
        E, F = E + Ef, F + Ff
    return E, _bond_scatter(F, model), rot


def energy_and_grad(x: jax.Array, model: Model, theta: Params):
    """Scaled energy and its gradient with respect to ``x`` in one pass (see module
    docstring): ``(E^ (), dE^/dx (n,))``, the gradient being minus the residual force / F."""
    if model.block_vec and not _stress_stiffness(model) and model.friction is None:
        E, g = _stencil_energy_and_grad(x, model, theta)
    else:
        E, g = _bond_list_energy_and_grad(x, model, theta)
    if model.compliant:
        kf = theta.floor_stiffness / model.k_scale
        xf = x[model.floor_free]
        E = E + 0.5 * kf * jnp.sum(xf * xf)
        g = g.at[model.floor_free].add(kf * xf)
    return E, g


@jax.custom_jvp
def energy(x: jax.Array, model: Model, theta: Params) -> jax.Array:
    """Scaled energy ``E^(x)`` (see module docstring); ``x`` has shape ``(n_free,)``.
    Differentiable in ``x`` (to any order) and in ``theta``; not in the model's arrays."""
    return energy_and_grad(x, model, theta)[0]  # (the unused gradient is dead code)


def _is_zero(t) -> bool:
    return all(isinstance(a, SymbolicZero) for a in jax.tree.leaves(
        t, is_leaf=lambda a: isinstance(a, SymbolicZero)))


def _energy_jvp(primals, tangents):
    x, model, theta = primals
    dx, dmodel, dtheta = tangents
    if not _is_zero(dmodel):
        raise NotImplementedError("jaxlattice.energy: derivatives with respect to the model's "
                                  "arrays are not supported; differentiate with respect to "
                                  "x or theta (spring constants)")
    E, g = energy_and_grad(x, model, theta)
    dE = jnp.zeros((), E.dtype)
    if not isinstance(dx, SymbolicZero):
        dE = dE + jnp.vdot(g, dx)
    if not _is_zero(dtheta):
        zeros = lambda t, p: (jnp.zeros_like(p) if isinstance(t, SymbolicZero) else t)
        dth = jax.tree.map(zeros, dtheta, theta,
                           is_leaf=lambda a: isinstance(a, SymbolicZero))
        dE = dE + jax.jvp(lambda th: _energy_formula(x, model, th), (theta,), (dth,))[1]
    return E, dE


energy.defjvp(_energy_jvp, symbolic_zeros=True)


def bond_forces(x: jax.Array, model: Model, theta: Params):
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


#: regular lattices from this many particles on compute floor reactions by the stencil
#: pass; below, by a scatter of the bond forces (the paper scene's first solve: 1.14 ->
#: 1.01 s, median of 7 fresh processes each, interleaved; its compile is ~0.1 s shorter)
STENCIL_REACTIONS_MIN = 20_000


def floor_reactions(x: jax.Array, f: jax.Array, n: jax.Array, model: Model,
                    theta: Params) -> jax.Array:
    """Force the support exerts on each floor particle ``(Nf, D)`` (vertical part positive
    up). On held degrees of freedom it balances the springs and external forces; on a
    compliant floor it is the floor spring's force ``-k_f u``. ``f, n`` (from
    :func:`bond_forces`) give the spring forces on bond-list models and small lattices;
    regular lattices of at least :data:`STENCIL_REACTIONS_MIN` particles recompute them by
    the stencil pass, which runs faster than a scatter over the bonds but has many more
    operations to compile."""
    N, D = model.positions.shape
    if model.compliant:
        U = displacement_field(x, model)[model.floor_index]
        return -theta.floor_stiffness * model.disp_scale * U
    if _stress_stiffness(model) or model.friction is not None:
        # the linear response includes the bond forces' rotation; the tangential forces
        F = -model.force_scale * _bond_list_springs(x, model, theta)[1].ravel()
    elif model.block_vec and N >= STENCIL_REACTIONS_MIN:  # no scatter over the bond list
        F = -model.force_scale * _stencil_springs(x, model, theta)[1].ravel()
    else:
        F = particle_spring_forces(f, n, model).ravel()
    R = -(F + external_force(model, theta) * model.force_scale)
    held = jnp.zeros(N * D, bool).at[model.fixed_dof].set(True)
    R = jnp.where(held, R, 0.0).reshape(N, D)
    return R[model.floor_index]
