"""The one place that validates user numbers.

Every entry point (scene files, solver options, spring parameters, stress points and widths,
continuum profiles, fitting options) checks what a user gives it with these functions, so
each rule is written once and every refusal reads the same: a ``ValueError`` that names the
parameter, says what is required and what was given.

* :func:`number`: a real number (not a string, not a bool), finite, optionally positive,
  non-negative or an integer;
* :func:`integer`: an integer (not a bool, not 2.0) at least ``minimum``, at most ``maximum``;
* :func:`choice`: one of a set of names;
* :func:`array`: a concrete array of the right shape, finite, optionally positive or
  non-negative; traced values (inside ``jit``/``grad``/``vmap``) cannot be checked in Python
  and pass through -- see :func:`valid` for the traceable test that turns them into NaN.

Example:
  >>> number("[springs] k", 2.0, positive=True)
  2.0
  >>> number("[springs] k", "2.0")
  Traceback (most recent call last):
  ...
  ValueError: [springs] k must be a number, got '2.0' (a string)
"""

from __future__ import annotations

import math
import numbers
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["number", "integer", "choice", "array", "is_traced", "valid", "user_stacklevel"]


def _kind(value) -> str:
    if isinstance(value, str):
        return " (a string)"
    if isinstance(value, bool):
        return " (a bool)"
    return ""


def number(name: str, value, *, positive: bool = False, nonneg: bool = False,
           integer: bool = False, maximum: float | None = None) -> float:
    """``value`` as a float, or a ValueError naming ``name``. Strings and bools are refused
    (``"2.0"`` and ``true`` are not numbers), as are NaN and infinities."""
    if isinstance(value, (str, bool, np.bool_)) or not isinstance(value, numbers.Real):
        if isinstance(value, (np.ndarray, jax.Array)) and np.ndim(value) == 0 and \
                not isinstance(value, jax.core.Tracer) and np.issubdtype(
                    np.asarray(value).dtype, np.number):
            value = float(value)
        else:
            raise ValueError(f"{name} must be a number, got {value!r}{_kind(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v:g}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v:g}")
    if integer and v != int(v):
        raise ValueError(f"{name} must be a whole number, got {v:g}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be <= {maximum:g}, got {v:g}")
    return v


def integer(name: str, value, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int (a Python or numpy integer; not a bool, not a float), within
    ``[minimum, maximum]``, or a ValueError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        bound = f" >= {minimum}" if minimum is not None else ""
        raise ValueError(f"{name} must be an integer{bound}, got {value!r}{_kind(value)}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {v}")
    return v


def choice(name: str, value, allowed) -> str:
    """``value`` if it is one of ``allowed``, else a ValueError naming ``name`` and listing
    the allowed values."""
    if isinstance(value, bool) or value not in tuple(allowed):
        raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}; got "
                         f"{value!r}")
    return value


def is_traced(*values) -> bool:
    """True when any leaf of ``values`` is a JAX tracer (its value is unknown in Python)."""
    return any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(values))


def array(name: str, value, *, shape: tuple | None = None, positive: bool = False,
          nonneg: bool = False, dtype=None):
    """A concrete ``value`` as a numpy array checked for its shape (``None`` entries match
    any size), finiteness and sign, or a ValueError naming ``name``; a traced value is
    returned unchanged (its shape is still checked)."""
    if isinstance(value, str) or (isinstance(value, (list, tuple)) and any(
            isinstance(v, str) for v in np.ravel(np.asarray(value, dtype=object)))):
        raise ValueError(f"{name} must be numbers, got {value!r}")
    traced = is_traced(value)
    if not traced and (isinstance(value, (bool, np.bool_)) or (
            isinstance(value, (list, tuple)) and any(
                isinstance(v, (bool, np.bool_)) for v in np.ravel(np.asarray(value,
                                                                           dtype=object))))):
        raise ValueError(f"{name} must be numbers, got {value!r} (a bool)")
    if not traced:
        try:
            arr = np.asarray(value, dtype=float if dtype is None else dtype)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of numbers, got {value!r}") from None
        if arr.dtype == bool:
            raise ValueError(f"{name} must be numbers, got booleans")
    else:
        arr = value
    if shape is not None:
        got = tuple(np.shape(arr))
        ok = len(got) == len(shape) and all(s is None or s == g
                                            for s, g in zip(shape, got, strict=True))
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + \
                   ("," if len(shape) == 1 else "") + ")"
            raise ValueError(f"{name} must have shape {want}, got {got}")
    if traced:
        return value
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist() if arr.size < 20 else arr}")
    got = f"{float(arr):g}" if arr.ndim == 0 else f"min {arr.min():g}"
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0, got {got}")
    if nonneg and np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0, got {got}")
    return arr


def valid(value, *, positive: bool = False, nonneg: bool = False) -> jax.Array:
    """Traceable: a bool scalar, True where every entry of ``value`` is finite (and positive
    or non-negative when asked). Entry points multiply their traced results by
    ``where(valid, 1, nan)`` so that bad input gives NaN, never a silent number."""
    v = jnp.asarray(value)
    ok = jnp.all(jnp.isfinite(v))
    if positive:
        ok &= jnp.all(v > 0)
    if nonneg:
        ok &= jnp.all(v >= 0)
    return ok


def user_stacklevel() -> int:
    """The ``stacklevel`` of a warning that points at the first frame outside jaxlattice
    (the user's call), not at the library's own lines nor at the ``__init__`` a dataclass
    generates (file ``<string>``)."""
    root = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(1), 1
    inside = lambda f: (f.f_code.co_filename == "<string>"
                        or os.path.abspath(f.f_code.co_filename).startswith(root))
    while frame is not None and inside(frame):
        frame, level = frame.f_back, level + 1
    return level
