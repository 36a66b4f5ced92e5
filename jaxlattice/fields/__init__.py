"""From an equilibrium to what is measured: the coarse-grained stress field
(Glasser-Goldhirsch), floor-stress profiles, force distributions and force chains.

* :mod:`._kernel`: the Gaussian coarse-graining kernel and its exact line integral;
* :mod:`._coarse_grain`: the stress of a set of bonds at any points (cell lists, cut-off);
* :mod:`._profiles`: floor profiles from the smeared floor reactions;
* :mod:`._fields`: the same for an :class:`~jaxlattice.Equilibrium` (stress, bulk floor
  profile, floor maps, force statistics and chains).
Stress is positive in compression (see ``docs/conventions.md``).
"""

from ._coarse_grain import (
    DEFAULT_CUTOFF,
    BondCells,
    bond_cells,
    bond_force_vectors,
    grid_points,
    grid_points_3d,
    line_points,
    plane_points,
    stress_from_bonds,
    virial,
)
from ._fields import (
    ChainStatistics,
    FloorProfile,
    ForceProfile,
    ForceStatistics,
    bond_cells_for,
    bulk_floor_bound,
    bulk_floor_profile,
    chain_lengths,
    floor_height,
    floor_map,
    floor_profiles,
    force_distribution,
    force_statistics,
    host_model,
    load_xy,
    response,
    stress,
)
from ._kernel import kernel, line_integral, truncated_mass
from ._profiles import annuli, floor_profile, radial_profile, response_profile, smear_reactions

__all__ = ["annuli", "radial_profile", "bond_cells", "bond_cells_for", "bond_force_vectors",
           "BondCells", "bulk_floor_bound",
           "bulk_floor_profile", "chain_lengths", "ChainStatistics", "DEFAULT_CUTOFF",
           "floor_height", "floor_map", "floor_profile", "floor_profiles", "FloorProfile",
           "force_distribution", "force_statistics", "ForceProfile", "ForceStatistics",
           "grid_points", "grid_points_3d", "host_model", "kernel", "line_integral",
           "line_points", "load_xy", "plane_points", "response", "response_profile",
           "smear_reactions", "stress", "stress_from_bonds", "truncated_mass", "virial"]
