"""JAX's persistent compilation cache, offered to Python users in one call.

Compiling a solve is most of a first call's time (the paper scene: about a second, the 3D
multigrid paths several); with the cache a later process reuses the compiled code from
disk. The cache changes no result: it stores executables keyed by everything that went
into them.
"""

from __future__ import annotations

import os

__all__ = ["enable_compile_cache", "DEFAULT_CACHE_DIR"]

DEFAULT_CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "jaxlattice", "jax")


def enable_compile_cache(path: str | None = None, min_compile_seconds: float = 0.2) -> str:
    """Switch on JAX's persistent compilation cache in ``path`` (default
    ``~/.cache/jaxlattice/jax``) for this process; returns the folder. Executables that took
    at least ``min_compile_seconds`` to compile are stored.

    Example:
      >>> import jaxlattice as jl
      >>> folder = jl.enable_compile_cache()      # doctest: +SKIP
    """
    import jax

    where = os.fspath(path or DEFAULT_CACHE_DIR)
    try:
        os.makedirs(where, exist_ok=True)
    except OSError as err:
        raise ValueError(f"enable_compile_cache: cannot create {where!r} ({err})") from None
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return where
