"""jaxlattice: differentiable lattice mechanics in JAX.

Particles on triangular, randomly perturbed and simple cubic lattices joined by harmonic or
one-sided springs; equilibrium by L-BFGS (or the exact linear path); bond forces, floor
reactions, coarse-grained stress; continuum elastic references; implicit gradients for
fitting moduli to measured floor-stress curves. Conventions: lengths in lattice spacings,
forces in units of the load, stress positive in compression, the last axis points up.

Importing jaxlattice switches on JAX's float64 mode (see ``jaxlattice._x64``).
"""

from . import _x64  # noqa: F401  (switches on float64)
from .batch import sweep
from .builtin import list_scenes
from .equilibrium import Equilibrium, UnconvergedError, equilibrium, floor_reaction_z, solve
from .fields import (
                     bulk_floor_profile,
                     chain_lengths,
                     floor_map,
                     floor_profiles,
                     force_distribution,
                     force_statistics,
                     response,
                     stress,
)
from .lattice import Lattice, cubic, random_network, triangular
from .model import FloppyWarning, build_model, default_params
from .profiles import floor_profile, response_profile
from .scene import Scene, load_scene, replace, scene_to_dict
from .solvers import STATUS

__version__ = "0.1.0"

__all__ = [
    "Equilibrium", "FloppyWarning", "Lattice", "STATUS", "Scene", "UnconvergedError",
    "build_model", "bulk_floor_profile", "chain_lengths", "cubic", "default_params",
    "equilibrium", "floor_map", "floor_profile", "floor_profiles", "floor_reaction_z",
    "force_distribution", "force_statistics", "list_scenes", "load_scene", "random_network",
    "replace", "response", "response_profile", "scene_to_dict", "solve", "stress", "sweep",
    "triangular",
]
