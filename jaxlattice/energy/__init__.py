"""The energy of a spring network as a JAX function of the scaled unknowns, with its bond
forces and floor reactions (harmonic or one-sided springs, linearised or full)."""

from ._springs import (
    bond_extension,
    bond_forces,
    displacement_field,
    energy,
    energy_and_grad,
    floor_reactions,
    particle_spring_forces,
)

__all__ = ["bond_extension", "bond_forces", "displacement_field", "energy", "energy_and_grad",
           "floor_reactions", "particle_spring_forces"]
