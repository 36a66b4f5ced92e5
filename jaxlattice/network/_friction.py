r"""Frictional contacts: tangential springs on the contact points and particle rotations.

A frictional contact between particles i and j (reference unit normal ``n = (r_i - r_j) /
|r_i - r_j|``, radii ``R_i``, ``R_j``) resists the relative displacement of its two contact
points in the tangent plane. With translations ``u`` and rotations ``theta`` (one angle per
disk in 2D, about z; a rotation vector per sphere in 3D), that tangential displacement is,
to first order,

.. math::  \delta_t = (I - n n^T)(u_i - u_j) - (R_i \theta_i + R_j \theta_j) \times n,

LAMMPS' convention for its granular pair styles (the lever arms are the radii; the
relative velocity of ``gran/hooke/history`` is ``v_t - (R_i \omega_i + R_j \omega_j) \times
n``). In an orthonormal basis ``t_a`` of the tangent plane (``t = e_z \times n`` in 2D) its
components are

.. math::  \delta_a = t_a\cdot(u_i - u_j) + w_a\cdot(R_i\theta_i + R_j\theta_j),
   \qquad w_a = -(n \times t_a) \;(3D), \quad w = -1 \;(2D).

A tangential spring of stiffness ``k_t`` prestressed with the reference tangential force
``T`` on i (``T_a = T \cdot t_a``) has the energy

.. math::  E_t = \tfrac12 k_t \sum_a \delta_a^2 - \sum_a T_a \delta_a :

at ``delta = 0`` it pushes i with ``T`` and turns it with the torque ``-R_i n \times T``,
the DEM's state. ``k_t`` is ``ratio * k_b``, the bond's normal constant times its
tangential ratio (a fit that scales the normal constants scales the tangential ones with
them).

Contacts at the Coulomb limit (``|T| = mu f_n``, :func:`~jaxlattice.network.packing_network`)
are elastic in the energy (sticking). Under a load each either sticks or slips; a slipping
contact's tangential force follows its normal force along its direction ``s = T / |T|``,
``dT . s = mu df_n`` (elastic across ``s`` in 3D), which no energy gives (the incremental
stiffness is not symmetric): :func:`jaxlattice.solvers.unit_responses` solves it, deciding
stick or slip for each such contact consistently (:attr:`Friction.slide`). The turning of
the tangential prestress with the contact (a term ``|T| / l`` against ``k_t``, ~1e-3 for the
shipped packings; not symmetric either) is :mod:`jaxlattice.network._turning`'s, which
``unit_responses`` adds and the energy leaves out. So is, for the Hertz pair styles whose
tangential force is the current contact radius times the shear history
(``gran/hertz/history``, ``granular ... tangential mindlin``), its growth with the normal
approach, ``dT = T d(delta) / (2 delta)`` (``NetworkData.tangential_growth``; not
symmetric, of the order of ``k_t`` near the Coulomb limit: 4 % of the peak of the shipped
``mindlin_h6`` packing's response). With both, the incremental stiffness is exact to first
order for ``gran/hooke/history``, ``gran/hertz/history`` and ``granular ... tangential
linear_history``, ``mindlin`` or ``mindlin/force`` (``packing_network(tangential=...)``);
the ``mindlin_rescale`` variants rescale the history on unloading only, an incremental law
that differs between loading and unloading.

Rolling: a particle whose contact points all lie on one line -- one contact (2D or 3D), or
two in 3D -- can turn about that line without moving any contact point: no spring resists it
to first order (LAMMPS' granular pair styles have no rolling resistance either, unless one is
chosen). Its stiffness is then the stress stiffness alone, of the order of the left-out
terms above, and of either sign (a grain balanced on one other, or in the groove between
two, is a saddle of the energy). In the DEM such a grain stays at rest; a force chain may
pass through it. The model keeps it and *holds* its rolling: each of its frictional contacts
gets a rolling spring on the contact's relative rotation about the axes its rolling modes
(the null vectors of its own block of contact rows, :func:`rolling_modes`) turn it about,

.. math::  E_h = \tfrac12\, k_h R_p^2 \sum_a \big(a \cdot (\theta_p - \theta_j)\big)^2,
   \qquad k_h = \mathrm{ROLLING\_HOLD}\; k_b,

(:data:`ROLLING_HOLD` times the contact's normal constant; like LAMMPS' ``rolling sds``, an
internal spring: equal and opposite torques, so the floor still carries every load). It
changes no force at the reference, and the linear response only through what couples to the
rolling mode (the stress stiffness and a load that does work on it). Such grains are reported by a
:class:`~jaxlattice.network.RollingWarning`. (Dropping them, as a frictionless network drops
its floppy particles, would cut the force chains through them.)

Unknowns: the rotations are degrees of freedom only where a scene needs them -- a particle
that is not held by the boundary and has at least one frictional contact; a frictionless
network keeps its translations alone. They follow the translations in the unknowns, scaled
like them: ``x = (u / s, theta / s)`` (``s`` the model's displacement scale, so ``R_i
theta_i / s`` is a scaled length).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["Friction", "tangential_rows", "rotation_dim", "build_friction", "local_blocks",
           "rolling_modes", "turned_particles", "ROLLING_HOLD", "RollingWarning"]

#: the stiffness of a rolling hold (module docstring), in units of its contact's normal
#: constant: small, so that it only defines a rolling mode that nothing else stiffens (a
#: stress-free network; a spin about a line through the centre) and leaves the others to
#: their stress stiffness (changes of < 1e-6 of the peak in the shipped 3D packings' floor
#: responses)
ROLLING_HOLD = 1e-9

#: a local eigenvalue below this (unit constants, lengths in units of the radius) is a
#: rolling mode
_ROLLING_EIG = 1e-9


class RollingWarning(UserWarning):
    """Particles of a frictional network that can only roll about their contact points
    (collinear contact points: one contact, or two in 3D); their rolling is held
    (:mod:`jaxlattice.network._friction`)."""


def rotation_dim(D: int) -> int:
    """Rotational degrees of freedom per particle: 1 in 2D, 3 in 3D."""
    return 1 if D == 2 else 3


def tangential_rows(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tangent basis ``t (B, D-1, D)`` and the rotational coefficients ``w (B, D-1, R)``
    of unit normals ``unit (B, D)`` (module docstring): ``delta_a = t_a . du + w_a . (R_i
    theta_i + R_j theta_j)``."""
    from ._stiffness import transverse_basis

    ts = transverse_basis(unit)
    t = np.stack(ts, axis=1)
    if unit.shape[1] == 2:
        return t, -np.ones((len(unit), 1, 1))
    w = -np.cross(unit[:, None, :], t)
    return t, w


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Friction:
    """The frictional contacts of a model (module docstring). Shapes: B bonds, D
    dimensions, R = 1 (2D) or 3 (3D) rotations per particle, n_r free rotations.

    Attributes:
      ratio: ``(B,)`` tangential constant / normal constant of each bond (0: frictionless).
      t: ``(B, D-1, D)`` tangent basis of each bond.
      arm_i, arm_j: ``(B, D-1, R)`` the rotational coefficients times the lever arms,
        ``w_a R_i`` and ``w_a R_j``.
      force: ``(B, D-1)`` the reference tangential force on i along each ``t_a``, in units
        of the model's force scale.
      free_rot: ``(n_r,)`` flat indices (into the ``N * R`` rotations) of the free rotations.
      slide: ``(B, D-1)`` for contacts at the Coulomb limit, ``mu s`` in the tangent basis
        (``s`` the unit direction of the tangential force on i), zero elsewhere; or None.
      hold_particle: ``(H,)`` for each rolling hold (module docstring), the particle that
        can only roll; or None (no particle rolls).
      hold_bond: ``(H,)`` its contact, whose normal constant (times :data:`ROLLING_HOLD`)
        is the hold's.
      hold_cols: ``(H, 2R)`` the columns of the rotations of the particle and of its
        contact partner among the unknowns (-1: not an unknown).
      hold_vals: ``(H, 2R)`` ``(R_p a, -R_p a)`` on them (``a`` a unit axis; zero where
        the column is -1): the hold's energy is ``1/2 k_h (hold_vals . x[hold_cols])^2``.
      hold_ratio: ``(H,)`` ``k_h`` over its contact's normal constant
        (:data:`ROLLING_HOLD`).
      growth: ``(B,)`` ``d ln|T| / d delta`` of each contact's tangential force (1 /
        length, physical; :mod:`jaxlattice.network._turning`), or None (0).
    """

    ratio: np.ndarray
    t: np.ndarray
    arm_i: np.ndarray
    arm_j: np.ndarray
    force: np.ndarray
    free_rot: np.ndarray
    slide: np.ndarray | None = None
    hold_particle: np.ndarray | None = None
    hold_bond: np.ndarray | None = None
    hold_cols: np.ndarray | None = None
    hold_vals: np.ndarray | None = None
    hold_ratio: np.ndarray | None = None
    growth: np.ndarray | None = None

    @property
    def n_rot(self) -> int:
        return int(self.free_rot.shape[0])


def turned_particles(bonds: np.ndarray, ratio: np.ndarray, N: int) -> np.ndarray:
    """``(N,)`` bool: the particles a frictional contact (``ratio > 0``) turns -- those
    whose rotation is an unknown unless the boundary holds them in every direction."""
    turned = np.zeros(N, bool)
    fr = np.asarray(ratio) > 0
    turned[bonds[fr, 0]] = turned[bonds[fr, 1]] = True
    return turned


def local_blocks(unit: np.ndarray, bonds: np.ndarray, ratio: np.ndarray,
                 N: int) -> np.ndarray:
    """Each particle's own block of its contact rows with unit constants, ``A (N, D+R,
    D+R)`` in the coordinates ``(u, R theta)`` (lever arms of 1: lengths in units of the
    particle's radius).

    A bond contributes its normal row (``+n`` on i's translation, ``-n`` on j's) and, where
    ``ratio > 0``, its tangential rows (``+t_a`` on i, ``-t_a`` on j, ``w_a`` on the
    rotations of both; module docstring). ``unit (B, D)`` reference unit normals, ``bonds
    (B, 2)``, ``ratio (B,)``."""
    D = unit.shape[1]
    R = rotation_dim(D)
    t, w = tangential_rows(unit)
    fr = ratio > 0
    A = np.zeros((N, D + R, D + R))
    for end, sign in ((0, 1.0), (1, -1.0)):
        p = bonds[:, end]
        rows = [np.concatenate([sign * unit, np.zeros((len(unit), R))], axis=1)]
        for a in range(D - 1):
            rows.append(np.where(fr[:, None], np.concatenate([sign * t[:, a], w[:, a]],
                                                             axis=1), 0.0))
        for row in rows:
            np.add.at(A, p, row[:, :, None] * row[:, None, :])
    return A


def rolling_modes(A: np.ndarray, unknown: np.ndarray, which: np.ndarray):
    """The rolling modes of the particles ``which (P,)``: the null vectors of their blocks
    ``A`` (:func:`local_blocks`) restricted to their unknowns ``unknown (N, D+R)`` (bool),
    unit vectors in ``(u, R theta)`` with zeros on the held dofs. Returns ``(particle (H,),
    g (H, D+R))``."""
    parts, modes = [], []
    for p in which:
        f = np.flatnonzero(unknown[p])
        if not len(f):
            continue
        lam, vec = np.linalg.eigh(A[p][np.ix_(f, f)])
        for k in np.flatnonzero(lam < _ROLLING_EIG):
            g = np.zeros(A.shape[1])
            g[f] = vec[:, k]
            parts.append(p)
            modes.append(g)
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, A.shape[1]))
    return np.asarray(parts, np.int64), np.asarray(modes)


def build_friction(ref_vec: np.ndarray, bonds: np.ndarray, ratio, force, radii,
                   fixed: np.ndarray, force_scale: float, dtype,
                   slide=None, hold_ratio: float = ROLLING_HOLD,
                   growth=None) -> Friction | None:
    """The :class:`Friction` of a network's bonds, or None when no bond has tangential
    stiffness or prestress. ``ratio (B,)``, ``force (B, D)`` (physical, on the bond's first
    particle; None: zero), ``radii (N,)``, ``fixed (N, D)`` the held translations (a
    particle held in every direction keeps its rotation too); ``hold_ratio``: the rolling
    holds' constant over their contacts' (module docstring); ``growth (B,)``: ``d ln|T| / d
    delta`` of the tangential forces (None: 0)."""
    if ratio is None:
        return None
    B, D = ref_vec.shape
    ratio = np.asarray(ratio, np.float64)
    force = np.zeros((B, D)) if force is None else np.asarray(force, np.float64)
    if not (ratio > 0).any() and not force.any():
        return None
    unit = ref_vec / np.linalg.norm(ref_vec, axis=1, keepdims=True)
    t, w = tangential_rows(unit)
    r = np.asarray(radii, np.float64)
    bi, bj = bonds[:, 0], bonds[:, 1]
    N = len(fixed)
    R = rotation_dim(D)
    # a rotation is an unknown where a frictional contact turns it and the boundary does not
    # hold the particle
    free = turned_particles(bonds, ratio, N) & ~fixed.all(axis=1)
    free_rot = (np.flatnonzero(free)[:, None] * R + np.arange(R)).ravel()
    Tt = np.einsum("bad,bd->ba", t, force)
    s = None
    if slide is not None and np.any(slide > 0):
        norm = np.linalg.norm(Tt, axis=1, keepdims=True)
        s = (np.asarray(slide, np.float64)[:, None] * Tt / np.where(norm > 0, norm, 1.0)
             ).astype(dtype)
    hold = _holds(unit, bonds, ratio, r, fixed, free, free_rot, dtype, hold_ratio)
    return Friction(ratio=ratio.astype(dtype), t=t.astype(dtype),
                    arm_i=(w * r[bi][:, None, None]).astype(dtype),
                    arm_j=(w * r[bj][:, None, None]).astype(dtype),
                    force=(Tt / force_scale).astype(dtype),
                    free_rot=free_rot.astype(np.int32), slide=s,
                    growth=None if growth is None or not np.any(growth) else
                    np.asarray(growth, np.float64), **hold)


def _holds(unit, bonds, ratio, r, fixed, free, free_rot, dtype, hold_ratio) -> dict:
    """The rolling holds of the particles with rotation unknowns ``free (N,)`` (module
    docstring): the :class:`Friction` fields ``hold_particle``, ``hold_bond``,
    ``hold_cols``, ``hold_vals``, ``hold_ratio`` (none when no particle rolls). One hold
    per rolling particle p, frictional contact b = (p, j) and axis a of an orthonormal basis of the
    rotations its rolling modes turn it about: ``1/2 k_b hold_ratio R_p^2 (a . (theta_p -
    theta_j))^2``, a rolling spring on the contact's relative rotation (no net force or
    torque: the floor still carries every load)."""
    N, D = fixed.shape
    R = rotation_dim(D)
    A = local_blocks(unit, bonds, ratio, N)
    unknown = np.concatenate([~fixed, np.repeat(free[:, None], R, axis=1)], axis=1)
    part, g = rolling_modes(A, unknown, np.flatnonzero(free))
    if not len(part):
        return {}
    from ._stiffness import rotation_columns

    rpos = rotation_columns(int((~fixed).sum()), free_rot, N * R)
    fb = np.flatnonzero(ratio > 0)
    rows = []  # (particle, bond, cols (2R,), vals (2R,))
    for p in np.unique(part):
        # an orthonormal basis of the axes its rolling modes turn it about
        u, sv, _ = np.linalg.svd(g[part == p, D:].T, full_matrices=False)
        axes = u[:, sv > 1e-6 * sv.max()].T
        for b in fb[(bonds[fb, 0] == p) | (bonds[fb, 1] == p)]:
            j = bonds[b, 1] if bonds[b, 0] == p else bonds[b, 0]
            cols = np.concatenate([rpos[p * R + np.arange(R)], rpos[j * R + np.arange(R)]])
            for ax in axes:
                vals = np.concatenate([ax, -ax]) * r[p]
                rows.append((p, b, cols, np.where(cols >= 0, vals, 0.0)))
    return dict(hold_particle=np.array([q[0] for q in rows], np.int32),
                hold_bond=np.array([q[1] for q in rows], np.int32),
                hold_cols=np.array([q[2] for q in rows], np.int32),
                hold_vals=np.array([q[3] for q in rows]).astype(dtype),
                hold_ratio=np.full(len(rows), hold_ratio).astype(dtype))
