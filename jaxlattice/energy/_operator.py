r"""The stiffness operator: the Hessian of a network's energy at its reference configuration.

One object per (model, parameters) holds every view of the linear stiffness a solver needs,
derived in one place from the energy's definition (:mod:`jaxlattice.energy._springs`):

.. math::  K = \frac{\partial^2 \hat E}{\partial x^2}\Big|_{x=0}
         = \sum_b \frac{k_b}{k}\,\big[n_b n_b^T + c_b\,(I - n_b n_b^T)\big]_{ij}
           \;[+\; \tfrac{k_f}{k} \text{ on a compliant floor}],

bond b acting on its two ends with the block ``+K_b`` on (i, i) and (j, j) and ``-K_b`` on
(i, j) and (j, i), restricted to the free degrees of freedom (plus, for a frictional
network, its tangential springs on the translations and rotations and the holds of its
rolling modes, :mod:`jaxlattice.network._friction`); ``n_b`` is the reference bond
direction and ``c_b`` (:func:`~jaxlattice.network.stress_ratio`) the prestrain ratio of a
prestressed network (its stress stiffness; zero for the stress-free lattices). The scaled
units are those of the energy: ``K`` is dimensionless, ``x = u k / F``.

Views (the lineax idea: one operator, solvers choose from its tags):

* :meth:`Stiffness.mv` -- ``K v`` (matrix-free, the stencil pass on regular lattices);
* :meth:`Stiffness.diagonal` -- ``diag K`` (Jacobi);
* :meth:`Stiffness.bond_blocks` -- the per-bond ``(D, D)`` blocks (the algebraic multigrid's
  fine level);
* :meth:`Stiffness.block_constants` -- the constants of a regular lattice's stencil blocks
  (the geometric multigrids rediscretise with them);
* :meth:`Stiffness.host_constants` / :meth:`Stiffness.as_matrix` -- the assembled sparse
  matrix of the host factorisation (:mod:`jaxlattice.network._stiffness` assembles it);
* :meth:`Stiffness.floor_reaction` -- the floor reactions of a displacement;
* tags :attr:`Stiffness.symmetric` (always) and :attr:`Stiffness.positive_definite` (a
  network held by its floor, without compressive prestress; compressive stress stiffness
  can make K indefinite: buckling).

For one-sided springs this is the stiffness of the reference state (every bond active,
stress stiffness of the bonds compressed at the reference): the preconditioners' and the
linear path's operator, the Hessian of the harmonic energy.

Example:
  >>> import jax, jax.numpy as jnp, numpy as np
  >>> import jaxlattice as jl
  >>> from jaxlattice.energy import Stiffness, energy
  >>> from jaxlattice.network import build_model, resolve_params
  >>> scene = jl.load_scene({"lattice": {"width": 5, "layers": 3}})
  >>> model, _ = build_model(scene)
  >>> theta = resolve_params(scene, None, model)
  >>> K = Stiffness(model, theta)
  >>> H = jax.hessian(energy)(jnp.zeros(model.n_free), model, theta)
  >>> bool(np.allclose(K.as_matrix().toarray(), H, atol=1e-12))
  True
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..network import (
    Model,
    block_constants,
    bond_constants,
    floor_constant,
    stiffness_matrix,
)
from . import _springs

__all__ = ["Stiffness"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Stiffness:
    """The scaled linear stiffness ``K`` of ``model`` with parameters ``theta`` (module
    docstring): a pytree, so it can be built inside a jitted solve from traced constants.

    Shapes: n free dofs, N particles, D dimensions, B bonds.
    """

    model: Model
    theta: dict

    #: K is symmetric for every network of central springs (and their stress stiffness)
    symmetric = True

    @property
    def positive_definite(self) -> bool:
        """Whether K may be assumed positive definite: no compressive prestress (a
        compressed bond's stress stiffness is negative; K stays definite while the network
        is far from buckling, which a factorisation or CG then has to find out)."""
        r = self.model.stress_ratio
        return r is None or not bool(np.any(np.asarray(r) < 0))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.model.n_free, self.model.n_free)

    # -- constants ----------------------------------------------------------------------

    def bond_constants(self) -> jax.Array:
        """Axial constants ``k_b / k`` ``(B,)``."""
        return bond_constants(self.model, self.theta) / self.model.k_scale

    def transverse_constants(self) -> jax.Array | None:
        """Stress-stiffness constants ``c_b k_b / k`` ``(B,)`` (per direction normal to the
        bond), or None for a stress-free network."""
        r = self.model.stress_ratio
        return None if r is None else self.bond_constants() * r

    def floor_constant(self):
        """``k_f / k`` of a compliant floor, or None."""
        return floor_constant(self.model, self.theta)

    def block_constants(self, blocks: tuple | None = None) -> list:
        """The axial constants in the stencil form of a regular lattice (see
        :func:`~jaxlattice.network.block_constants`): what the geometric multigrids
        rediscretise on coarser grids. Regular lattices are stress-free."""
        if self.model.stress_ratio is not None:
            raise ValueError("a prestressed network has no stencil form; use the bond list "
                             "(bond_blocks) or the assembled matrix")
        return block_constants(self.model, self.theta, blocks)

    # -- views ---------------------------------------------------------------------------

    def _harmonic(self) -> Model:
        m = self.model
        if m.law == "harmonic" and m.linear:
            return m
        return dataclasses.replace(m, law="harmonic", linear=True)

    def mv(self, v: jax.Array) -> jax.Array:
        """``K v`` for ``v (n,)``: the derivative of the linear model's energy gradient
        (the stencil pass on regular lattices, the bond list otherwise)."""
        m = self._harmonic()
        g = lambda y: _springs.energy_and_grad(y, m, self.theta)[1]
        return jax.jvp(g, (jnp.zeros_like(v),), (v,))[1]

    def __matmul__(self, v):
        return self.mv(v)

    def bond_blocks(self) -> jax.Array:
        """Per-bond blocks ``K_b = (k_b/k) [n n^T + c_b (I - n n^T)]`` ``(B, D, D)`` (central
        springs: a frictional network's blocks couple rotations, which the algebraic
        multigrid does not model)."""
        m = self.model
        if m.friction is not None:
            raise ValueError("a frictional network's stiffness couples translations and "
                             "rotations: it has no (D, D) bond blocks for the algebraic "
                             "multigrid; solve it with Direct() or CG()")
        n = m.ref_vec / m.ref_len[:, None]
        kb = self.bond_constants()
        nn = n[:, :, None] * n[:, None, :]
        t = self.transverse_constants()
        if t is None:
            return kb[:, None, None] * nn
        eye = jnp.eye(m.dim, dtype=nn.dtype)
        return kb[:, None, None] * nn + t[:, None, None] * (eye - nn)

    def diagonal(self) -> jax.Array:
        """``diag K`` ``(n,)``: ``sum_b`` of the blocks' diagonals on both ends (+ floor
        springs)."""
        m = self.model
        N = m.positions.shape[0]
        n = m.ref_vec / m.ref_len[:, None]
        w = self.bond_constants()[:, None] * n * n
        t = self.transverse_constants()
        if t is not None:
            w = w + t[:, None] * (1.0 - n * n)
        fr = m.friction
        if fr is not None:  # the tangential springs' translational part
            kt = self.bond_constants() * fr.ratio
            w = w + kt[:, None] * jnp.sum(fr.t * fr.t, axis=1)
        d = jax.ops.segment_sum(w, m.bond_i, N) + jax.ops.segment_sum(w, m.bond_j, N)
        d = d.ravel()[m.free_dof]
        if fr is not None:  # and their rotational part: kt (w_a R)^2 on each end
            rot = (jax.ops.segment_sum(kt[:, None] * jnp.sum(fr.arm_i ** 2, axis=1),
                                       m.bond_i, N)
                   + jax.ops.segment_sum(kt[:, None] * jnp.sum(fr.arm_j ** 2, axis=1),
                                         m.bond_j, N))
            d = jnp.concatenate([d, rot.ravel()[fr.free_rot]])
            if fr.hold_bond is not None:  # the rolling holds: k_h g^2 on their columns
                kh = self.bond_constants()[fr.hold_bond] * fr.hold_ratio
                d = d.at[jnp.maximum(fr.hold_cols, 0)].add(kh[:, None] * fr.hold_vals ** 2)
        kf = self.floor_constant()
        return d if kf is None else d.at[m.floor_free].add(kf)

    def host_constants(self) -> tuple[np.ndarray, float]:
        """``(kb (B,), kf)`` as float64 numpy (concrete ``theta``): what the host assembly
        (:func:`~jaxlattice.network.stiffness_matrix` of the structure's pattern, whose
        rows carry the stress stiffness) needs."""
        m = self.model
        kb = np.asarray(bond_constants(m, self.theta, host=True), np.float64) / m.k_scale
        kf = self.floor_constant()
        return kb, (0.0 if kf is None else float(np.asarray(kf)))

    def as_matrix(self):
        """K assembled on the host as a scipy CSC matrix ``(n, n)`` (concrete ``theta``; a
        model built by :func:`~jaxlattice.network.build_model`, which owns its pattern)."""
        if self.model.structure is None:
            raise ValueError("Stiffness.as_matrix needs a model built by build_model (its "
                             "structure owns the sparse pattern)")
        return stiffness_matrix(self.model.structure.pattern(), *self.host_constants())

    def floor_reaction(self, x: jax.Array) -> jax.Array:
        """Floor reactions ``(Nf, D)`` (physical units, vertical part up) of the scaled
        displacement ``x`` of the linear model, the load applied: the bond forces'
        rotation included for a prestressed network."""
        m = self._harmonic()
        f, n, _ = _springs.bond_forces(x, m, self.theta)
        return _springs.floor_reactions(x, f, n, m, self.theta)
