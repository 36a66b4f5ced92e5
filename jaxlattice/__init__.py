"""jaxlattice: differentiable lattice mechanics in JAX."""

from . import _x64  # noqa: F401  (switches on float64; see jaxlattice/_x64.py)

__version__ = "0.1.0"
