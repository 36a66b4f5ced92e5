"""The energy of a spring network as a JAX function of the scaled unknowns, with its bond
forces and floor reactions (harmonic or one-sided springs, linearised or full), and
:class:`Stiffness`, its Hessian at the reference configuration: the one linear operator every
solver consumes."""

from ._operator import BlockStiffness, LatticeLevel, Stiffness
from ._springs import (
    bond_extension,
    bond_forces,
    displacement_field,
    energy,
    energy_and_grad,
    floor_reactions,
    particle_spring_forces,
    rotation_field,
    tangential_forces,
)

__all__ = ["BlockStiffness", "LatticeLevel", "Stiffness", "bond_extension", "bond_forces",
           "displacement_field", "energy", "energy_and_grad", "floor_reactions",
           "particle_spring_forces", "rotation_field", "tangential_forces"]
