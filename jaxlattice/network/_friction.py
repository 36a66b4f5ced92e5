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
stick or slip for each such contact consistently (:attr:`Friction.slide`). Left out, as in
the reference solves the DEM comparisons check: the rotation of the
tangential prestress with the contact (a term ``|T| / l`` against ``k_t``, ~1e-3 for the
shipped packings) and, for the Hertz pair styles whose tangential force scales with the
current contact radius (``gran/hertz/history``, ``granular ... tangential mindlin``), the
coupling ``dT = T d(delta) / (2 delta)`` to the normal approach (non-symmetric, of the
order of ``k_t`` near the Coulomb limit). Exact to first order for ``gran/hooke/history``
and ``granular ... tangential mindlin_rescale``.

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

__all__ = ["Friction", "tangential_rows", "rotation_dim", "build_friction"]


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
    """

    ratio: np.ndarray
    t: np.ndarray
    arm_i: np.ndarray
    arm_j: np.ndarray
    force: np.ndarray
    free_rot: np.ndarray
    slide: np.ndarray | None = None

    @property
    def n_rot(self) -> int:
        return int(self.free_rot.shape[0])


def build_friction(ref_vec: np.ndarray, bonds: np.ndarray, ratio, force, radii,
                   fixed: np.ndarray, force_scale: float, dtype,
                   slide=None) -> Friction | None:
    """The :class:`Friction` of a network's bonds, or None when no bond has tangential
    stiffness or prestress. ``ratio (B,)``, ``force (B, D)`` (physical, on the bond's first
    particle; None: zero), ``radii (N,)``, ``fixed (N, D)`` the held translations (a
    particle held in every direction keeps its rotation too)."""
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
    turned = np.zeros(N, bool)
    fr = ratio > 0
    turned[bi[fr]] = turned[bj[fr]] = True
    free = turned & ~fixed.all(axis=1)
    free_rot = (np.flatnonzero(free)[:, None] * R + np.arange(R)).ravel()
    Tt = np.einsum("bad,bd->ba", t, force)
    s = None
    if slide is not None and np.any(slide > 0):
        norm = np.linalg.norm(Tt, axis=1, keepdims=True)
        s = (np.asarray(slide, np.float64)[:, None] * Tt / np.where(norm > 0, norm, 1.0)
             ).astype(dtype)
    return Friction(ratio=ratio.astype(dtype), t=t.astype(dtype),
                    arm_i=(w * r[bi][:, None, None]).astype(dtype),
                    arm_j=(w * r[bj][:, None, None]).astype(dtype),
                    force=(Tt / force_scale).astype(dtype),
                    free_rot=free_rot.astype(np.int32), slide=s)
