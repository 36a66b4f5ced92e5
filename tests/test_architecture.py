"""The package's layering: no import cycle between modules, and the engine never imports an
application module (``jaxlattice.app``, ``jaxlattice.plot``). Read from the source, so a lazy
import inside a function counts as much as one at the top of a file; an import under ``if
TYPE_CHECKING:`` is never executed (annotations only) and does not count."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxlattice"
APPS = ("jaxlattice.app", "jaxlattice.plot")


def _module(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _type_checking_only(tree) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def _imports() -> dict[str, set[str]]:
    """module -> the jaxlattice modules it imports (``from pkg import mod`` resolved to the
    module when ``pkg.mod`` is one)."""
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for mod, path in files.items():
        is_pkg = path.name == "__init__.py"
        here = mod.split(".") if is_pkg else mod.split(".")[:-1]
        out = set()
        tree = ast.parse(path.read_text())
        typing_only = _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names if a.name.startswith("jaxlattice")}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[:len(here) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if not target.startswith("jaxlattice"):
                    continue
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    out.add(sub if sub in files else target)
        graph[mod] = {m for m in out if m in files and m != mod}
    return graph


GRAPH = _imports()


def test_engine_never_imports_an_application():
    engine = [m for m in GRAPH if m != "jaxlattice" and not m.startswith(APPS)]
    bad = {m: sorted(d for d in GRAPH[m] if d.startswith(APPS)) for m in engine}
    assert {m: d for m, d in bad.items() if d} == {}


def test_no_import_cycle():
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for d in sorted(GRAPH[m]):
            visit(d)
        stack.pop()

    for m in sorted(GRAPH):
        visit(m)
    assert cycles == []


BASE = {"jaxlattice._x64", "jaxlattice._check", "jaxlattice._files"}  # utilities of every layer


@pytest.mark.parametrize("layer, allowed", [
    ("jaxlattice.scene", BASE | {"jaxlattice.scene"}),
    ("jaxlattice.network", BASE | {"jaxlattice.scene", "jaxlattice.network"}),
    ("jaxlattice.energy", BASE | {"jaxlattice.scene", "jaxlattice.network", "jaxlattice.energy"}),
    ("jaxlattice.continuum", BASE | {"jaxlattice.continuum", "jaxlattice"}),
    ("jaxlattice._check", {"jaxlattice._check"}),
    ("jaxlattice._files", {"jaxlattice._files"}),
])
def test_lower_layers_import_only_below(layer, allowed):
    mods = [m for m in GRAPH if m == layer or m.startswith(layer + ".")]
    assert mods
    bad = {m: sorted(d for d in GRAPH[m]
                     if not any(d == a or d.startswith(a + ".") for a in allowed)
                     and d != "jaxlattice")
           for m in mods}
    assert {m: d for m, d in bad.items() if d} == {}


def _private(mod: str) -> bool:
    return any(part.startswith("_") for part in mod.split(".")[1:])


def _subpackage(mod: str) -> str:
    return ".".join(mod.split(".")[:2])


def test_no_import_of_another_subpackages_private_module():
    """A subpackage's private modules are its own: every other module imports what it needs
    from the subpackage's ``__init__`` (the utilities of every layer, ``jaxlattice._check``,
    ``_files``, ``_x64``, ``_cache``, are top-level modules, not a subpackage's)."""
    bad = {}
    for mod, deps in GRAPH.items():
        for d in deps:
            if d.count(".") >= 2 and _private(d) and _subpackage(d) != _subpackage(mod):
                bad.setdefault(mod, []).append(d)
    assert bad == {}


def test_no_function_over_100_lines():
    """Long functions are split into steps that read as the algorithm (the fit, the CSV
    parser, L-BFGS, the model build, the AMG set-up, the solve were)."""
    long = []
    for path in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > 100:
                    long.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.name} "
                                f"({n} lines)")
    assert long == []
