"""Float64 handling.

jaxlattice works in float64 by default (the paper's linear response and the implicit
gradients need it). Importing :mod:`jaxlattice` therefore switches on JAX's 64-bit mode
(``jax_enable_x64``) unless the environment variable ``JAXLATTICE_NO_X64=1`` is set. With
x64 on, float32 is still available per scene (``[solver] dtype = "float32"``): every array
the library builds is created with the scene's dtype explicitly.
"""

import os

import jax

if os.environ.get("JAXLATTICE_NO_X64", "0") != "1":
    jax.config.update("jax_enable_x64", True)


def x64_enabled() -> bool:
    """Whether JAX's 64-bit mode is on."""
    return bool(jax.config.read("jax_enable_x64"))
