"""Built-in scenes shipped with the package (``jaxlattice/scene/builtin/*.toml``)."""

from __future__ import annotations

import re
import tomllib
from importlib import resources

__all__ = ["builtin_path", "list_scenes", "DEFAULT_SCENE"]

#: the built-in scene of ``jaxlattice run`` without a scene: the paper's first system
#: (triangular harmonic lattice 41 x 15, unit point load, rough floor)
DEFAULT_SCENE = "paper-fig1"


def _dir():
    return resources.files("jaxlattice.scene") / "builtin"


#: earlier names of built-in scenes (the library numbered the paper's last figures one
#: higher than the paper does) -> the paper's numbering; loading one warns
DEPRECATED = {"paper-fig12": "paper-fig11", "paper-fig12-deep": "paper-fig11-deep"}


def builtin_path(name: str) -> str | None:
    """Path of the built-in scene ``name`` (without ``.toml``), or None. A deprecated name
    (:data:`DEPRECATED`) gives its new scene with a DeprecationWarning."""
    if not re.fullmatch(r"[\w.-]{1,200}", name) or name.endswith(".toml"):
        return None  # a path or a TOML string (a multi-line one made the name too long)
    if name in DEPRECATED:
        import warnings

        warnings.warn(f"built-in scene {name!r} is now {DEPRECATED[name]!r} (the paper's "
                      f"figure numbers); the old name will be removed", DeprecationWarning,
                      stacklevel=3)
        name = DEPRECATED[name]
    path = _dir() / f"{name}.toml"
    return str(path) if path.is_file() else None


def list_scenes() -> dict[str, str]:
    """Built-in scene names and their one-line descriptions (the file's first comment)."""
    out = {}
    for path in sorted(_dir().iterdir(), key=lambda p: p.name):
        if path.name.endswith(".toml"):
            text = path.read_text()
            first = text.splitlines()[0] if text else ""
            tomllib.loads(text)  # a broken built-in scene is a bug: fail loudly
            out[path.name[:-5]] = first.lstrip("# ").strip()
    for old, new in DEPRECATED.items():
        out[old] = f"deprecated name of {new}"
    return out
