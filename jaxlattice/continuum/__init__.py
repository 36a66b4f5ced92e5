"""Continuum elastic references: slabs, half spaces, anisotropy, layers, 2D and 3D.

The macroscopic side of jaxlattice: the compressive floor stress below a point force on an
elastic slab, to compare with the lattice and to fit to measured response curves. Pure JAX
(float64; jit, vmap and grad with respect to every modulus, thickness, width and smoothing
width); no lattice code is needed.

Entry points (stable public API; formulas in docs/continuum.md)
---------------------------------------------------------------
floor_profile(x, h, moduli, floor="rough", dim=2, *, width=None, w=0.0, ...)
layered_floor_profile(x, layers, floor="rough", dim=2, *, floor_stiffness=None, ...)
isotropic(nu=None, E=1.0, *, lam=None, mu=None), triangular_moduli(k_horizontal, k_oblique)
cubic_moduli(k_nearest, k_diagonal), hcp_moduli(k_inplane, k_interlayer) (transversely
isotropic), born_moduli(bond_vectors, k, volume)
anisotropic_floor_profile(x, h, k_ratio, floor="rough")
smooth_profile, peak_height, fwhm, peak_positions, is_double_peaked, load_curvature

Conventions (docs/conventions.md): lengths in lattice spacings (any unit, used
consistently), stress positive in compression, per unit applied force; z up; profiles
against x - x_load.

Example
-------
>>> import jax, jax.numpy as jnp, jaxlattice.continuum as jc
>>> x = jnp.linspace(-3.0, 3.0, 201)
>>> p = jc.floor_profile(x, 1.0, jc.isotropic(nu=0.25), floor="rough")
>>> round(float(jc.fwhm(x, p)), 2)
1.12
>>> g = jax.grad(lambda r: jc.anisotropic_floor_profile(0.0, 1.0, r))(2.0)   # d P(0) / d(K2/K1)
>>> bool(jnp.isfinite(g))
True
"""

from .. import _x64  # noqa: F401  (float64 on import)
from .analysis import fwhm, is_double_peaked, peak_height, peak_positions
from .isotropic import boussinesq, flamant, g_frictionless, g_halfspace, g_rough
from .layered import (
    layered_floor_profile,
    layered_transfer,
    layers_from_factors,
    stack_layers,
    suggest_layered_quad,
)
from .moduli import (
    CubicModuli,
    Moduli,
    as_moduli,
    born_moduli,
    cubic_from_tensor,
    cubic_moduli,
    hcp_moduli,
    isotropic,
    kittel_anisotropy,
    moduli_from_tensor,
    triangular_moduli,
    voigt,
)
from .orthotropic import (
    characteristic_roots,
    half_plane_double_peaked,
    half_plane_peak_positions,
    half_plane_profile,
)
from .profile import (
    FLOORS,
    anisotropic_floor_profile,
    floor_profile,
    floor_transfer,
    load_curvature,
    suggest_quad,
)
from .smoothing import gaussian_transfer, smooth_profile
from .special import j0, j1
from .transforms import QuadRule, fft_floor_map

__all__ = [
    "FLOORS",
    "CubicModuli",
    "Moduli",
    "QuadRule",
    "anisotropic_floor_profile",
    "as_moduli",
    "born_moduli",
    "boussinesq",
    "characteristic_roots",
    "cubic_from_tensor",
    "cubic_moduli",
    "hcp_moduli",
    "fft_floor_map",
    "flamant",
    "floor_profile",
    "floor_transfer",
    "fwhm",
    "g_frictionless",
    "g_halfspace",
    "g_rough",
    "gaussian_transfer",
    "half_plane_double_peaked",
    "half_plane_peak_positions",
    "half_plane_profile",
    "is_double_peaked",
    "isotropic",
    "j0",
    "j1",
    "kittel_anisotropy",
    "layered_floor_profile",
    "layered_transfer",
    "layers_from_factors",
    "load_curvature",
    "moduli_from_tensor",
    "peak_height",
    "peak_positions",
    "smooth_profile",
    "stack_layers",
    "suggest_layered_quad",
    "suggest_quad",
    "triangular_moduli",
    "voigt",
]
