"""jaxlattice: differentiable lattice mechanics in JAX.

Particles on triangular, randomly perturbed and simple cubic lattices joined by harmonic or
one-sided springs; equilibrium by L-BFGS (or the exact linear path); bond forces, floor
reactions, coarse-grained stress; continuum elastic references; implicit gradients for
fitting moduli to measured floor-stress curves. Conventions: lengths in lattice spacings,
forces in units of the load, stress positive in compression, the last axis points up (see
``docs/conventions.md``).

The package's layers, each a subpackage with a curated ``__init__``: :mod:`.scene`,
:mod:`.network`, :mod:`.energy`, :mod:`.solvers`, :mod:`.fields`, :mod:`.continuum`,
:mod:`.fitting`; :mod:`.plot` and :mod:`.app` (command line, paper reproduction) are
applications on top.

Importing jaxlattice switches on JAX's float64 mode (see ``jaxlattice._x64``).
"""

from . import (  # noqa: F401
    _x64,  # noqa: F401  (switches on float64)
    continuum,
    energy,
    fields,
    network,
    scene,
    solvers,
)
from ._cache import enable_compile_cache
from .fields import (
    bulk_floor_profile,
    chain_lengths,
    floor_map,
    floor_profile,
    floor_profiles,
    force_distribution,
    force_statistics,
    response,
    response_profile,
    stress,
)
from .network import (
    PARAMETERS,
    FloppyWarning,
    Lattice,
    build_model,
    cubic,
    default_params,
    random_network,
    triangular,
)
from .scene import Scene, list_scenes, load_scene, replace, scene_to_dict
from .solvers import (
    AMG,
    CG,
    LBFGS,
    STATUS,
    AdjointWarning,
    Direct,
    Equilibrium,
    Factor,
    Jacobi,
    JaxoptLBFGS,
    Multigrid,
    Status,
    UnconvergedError,
    UnconvergedWarning,
    equilibrium,
    floor_reaction_z,
    solve,
    solver_for,
    sweep,
)

__version__ = "0.1.0"

__all__ = [
    "AMG", "AdjointWarning", "CG", "Direct", "Equilibrium", "Factor", "FloppyWarning",
    "Jacobi", "JaxoptLBFGS",
    "LBFGS", "Lattice", "Multigrid", "PARAMETERS", "STATUS", "Scene", "Status",
    "UnconvergedError", "UnconvergedWarning", "build_model", "bulk_floor_profile",
    "chain_lengths", "cubic",
    "default_params", "enable_compile_cache", "equilibrium", "floor_map", "floor_profile",
    "floor_profiles",
    "floor_reaction_z", "force_distribution", "force_statistics", "list_scenes", "load_scene",
    "random_network", "replace", "response", "response_profile", "scene_to_dict", "solve",
    "solver_for", "stress", "sweep", "triangular",
]


def __getattr__(name):
    # the plotting helpers are an application on top of the engine: imported on first use
    # (``jl.plot.force_chains(eq)``), so that importing jaxlattice does not load matplotlib
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
