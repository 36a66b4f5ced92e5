"""Built-in scenes shipped with the package (``jaxlattice/scene/builtin/*.toml``)."""

from __future__ import annotations

import tomllib
from importlib import resources

__all__ = ["builtin_path", "list_scenes", "DEFAULT_SCENE"]

DEFAULT_SCENE = "paper-fig1"


def _dir():
    return resources.files("jaxlattice.scene") / "builtin"


def builtin_path(name: str) -> str | None:
    """Path of the built-in scene ``name`` (without ``.toml``), or None."""
    if "/" in name or name.endswith(".toml"):
        return None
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
    return out
