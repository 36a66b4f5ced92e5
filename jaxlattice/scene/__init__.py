"""Scenes: the validated description of one problem (lattice, springs, load, boundary,
solver), loaded from TOML files, TOML strings, mappings or the built-in scenes. The keys and
their meaning are documented in ``docs/scene-format.md``."""

from ._builtin import DEFAULT_SCENE, DEPRECATED, builtin_path, list_scenes
from ._rules import MULTIGRID_FLOOR_FIX, check_engine, check_linear, multigrid_floor_ok
from ._spec import (
           BoundarySpec,
           LatticeSpec,
           LoadSpec,
           Scene,
           SolverSpec,
           SpringSpec,
           load_scene,
           replace,
           scene_to_dict,
)

__all__ = ["BoundarySpec", "DEFAULT_SCENE", "DEPRECATED", "LatticeSpec", "LoadSpec",
           "MULTIGRID_FLOOR_FIX", "Scene", "SolverSpec", "SpringSpec", "builtin_path",
           "check_engine", "check_linear", "list_scenes", "load_scene", "multigrid_floor_ok",
           "replace", "scene_to_dict"]
