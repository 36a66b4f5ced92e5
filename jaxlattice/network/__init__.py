"""Networks: lattice builders, the model a scene becomes, its parameters and its stiffness.

* :func:`triangular`, :func:`random_network`, :func:`cubic` build a :class:`Lattice`
  (positions, bonds, families, rows);
* :func:`build_model` turns a scene into a :class:`Model` (the unknowns, loads and arrays
  the energy needs), dropping particles without rigid support (:class:`FloppyWarning`);
* :data:`PARAMETERS` names the spring parameters and their physical meaning;
  :func:`resolve_params` turns a user's params dict into the internal pytree;
* :func:`network` / :func:`network_from_file` make a network from arrays or a file (NPZ,
  CSV, LAMMPS data or dump; ``docs/network-format.md``), :func:`read_network` reads one;
* :func:`packing_network` makes a granular packing's linear-response network (the contact
  law's tangent stiffness, the contact forces as prestress, frictional contacts with
  rotations, frictionless walls or periodic sides); :func:`read_contact_forces` reads a
  packing's contact forces from a LAMMPS dump local;
* :class:`Structure` is the hashable owner of a network's host-side sparse stiffness.
"""

from ._contact_dump import CONTACT_COLUMNS, ContactForces, read_contact_forces
from ._contacts import contact_stiffness, find_contacts, floor_mask, load_index, rest_lengths
from ._friction import ROLLING_HOLD, Friction, RollingWarning
from ._import import CONTACT_LAWS, network, network_from_file
from ._io import NetworkData, NetworkFormatError, read_network, write_csv, write_npz
from ._lattice import (
    DIAGONAL,
    HORIZONTAL,
    NEAREST,
    OBLIQUE,
    Lattice,
    block_layers,
    cubic,
    cubic_blocks,
    minimum_image,
    pad_config,
    periodic,
    random_network,
    triangular,
    triangular_blocks,
)
from ._model import (
    FloppyWarning,
    Model,
    block_constants,
    bond_constants,
    build_lattice,
    build_model,
    compressed,
    external_force,
    floor_constant,
    free_part,
    gather_form,
    stress_ratio,
)
from ._packing import PACKING_LAWS, TANGENTIAL_HISTORIES, SlidingWarning, packing_network
from ._params import PARAM_KEYS, PARAMETERS, Params, default_params, resolve_params
from ._rigidity import drop_particles, floppy_particles, mechanism_particles
from ._stiffness import (
    Pattern,
    Structure,
    build_map,
    live_structures,
    stiffness_matrix,
    stiffness_to_factorise,
    transverse_basis,
)
from ._turning import turning_stiffness

__all__ = ["CONTACT_COLUMNS", "ContactForces", "Friction", "read_contact_forces",
           "ROLLING_HOLD", "RollingWarning", "turning_stiffness", "find_contacts",
           "contact_stiffness", "rest_lengths", "floor_mask", "load_index",
           "SlidingWarning", "block_constants", "block_layers", "bond_constants",
           "build_lattice", "build_map",
           "build_model", "CONTACT_LAWS", "cubic", "cubic_blocks", "default_params",
           "DIAGONAL", "drop_particles", "external_force", "floor_constant", "floppy_particles",
           "FloppyWarning", "free_part", "gather_form", "HORIZONTAL", "Lattice",
           "live_structures", "mechanism_particles", "minimum_image", "Model", "NEAREST",
           "network", "network_from_file", "NetworkData", "NetworkFormatError", "OBLIQUE",
           "PACKING_LAWS", "packing_network", "pad_config", "PARAM_KEYS", "PARAMETERS",
           "TANGENTIAL_HISTORIES",
           "Params", "Pattern", "periodic", "random_network", "read_network",
           "resolve_params", "compressed", "stiffness_matrix", "stiffness_to_factorise",
           "stress_ratio",
           "Structure", "transverse_basis", "triangular", "triangular_blocks", "write_csv",
           "write_npz"]
