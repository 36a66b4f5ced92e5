"""Networks: lattice builders, the model a scene becomes, its parameters and its stiffness.

* :func:`triangular`, :func:`random_network`, :func:`cubic` build a :class:`Lattice`
  (positions, bonds, families, rows);
* :func:`build_model` turns a scene into a :class:`Model` (the unknowns, loads and arrays
  the energy needs), dropping particles without rigid support (:class:`FloppyWarning`);
* :data:`PARAMETERS` names the spring parameters and their physical meaning;
  :func:`resolve_params` turns a user's params dict into the internal pytree;
* :func:`network` / :func:`network_from_file` make a network from arrays or a file (NPZ,
  CSV, LAMMPS data or dump; ``docs/network-format.md``), :func:`read_network` reads one;
* :func:`packing_network` makes a granular packing's linear-response network (Hertz
  tangent stiffness, the contact forces as prestress, frictionless walls);
* :class:`Structure` is the hashable owner of a network's host-side sparse stiffness.
"""

from ._import import CONTACT_LAWS, network, network_from_file
from ._io import NetworkData, NetworkFormatError, read_network, write_csv, write_npz
from ._lattice import (
           DIAGONAL,
           HORIZONTAL,
           NEAREST,
           OBLIQUE,
           Lattice,
           cubic,
           random_network,
           triangular,
)
from ._model import (
           FloppyWarning,
           Model,
           block_constants,
           bond_constants,
           build_lattice,
           build_model,
           external_force,
           floor_constant,
           gather_form,
           stress_ratio,
)
from ._packing import packing_network
from ._params import PARAM_KEYS, PARAMETERS, default_params, resolve_params
from ._rigidity import drop_particles, floppy_particles, mechanism_particles
from ._stiffness import Structure, stiffness_matrix, transverse_basis

__all__ = ["block_constants", "bond_constants", "build_lattice", "floor_constant",
           "stress_ratio", "transverse_basis", "build_model", "CONTACT_LAWS", "cubic",
           "default_params", "DIAGONAL", "drop_particles", "external_force", "floppy_particles",
           "FloppyWarning", "gather_form", "HORIZONTAL", "Lattice", "mechanism_particles",
           "Model", "NEAREST", "network", "network_from_file", "NetworkData",
           "NetworkFormatError", "OBLIQUE", "packing_network", "PARAM_KEYS", "PARAMETERS",
           "random_network",
           "read_network", "resolve_params", "stiffness_matrix", "Structure", "triangular",
           "write_csv", "write_npz"]
