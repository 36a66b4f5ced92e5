"""The documentation site's structure (fast, without building it: `.ci/run` builds it with
``mkdocs build --strict``): every page is in the navigation and every navigation entry
exists, every notebook is a tutorial, the API reference names every public name of
``jaxlattice``, and nothing points to files outside the repository."""

import ast
import glob
import os
import re

import pytest

yaml = pytest.importorskip("yaml")
pytest.importorskip("mkdocs")

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
DOCS = os.path.join(ROOT, "docs")


class _Loader(yaml.SafeLoader):
    """mkdocs.yml uses mkdocs' ``!ENV [NAME, default]`` tag: read it as its default."""


_Loader.add_constructor("!ENV", lambda loader, node: loader.construct_sequence(node)[-1])


def _config():
    with open(os.path.join(ROOT, "mkdocs.yml"), encoding="utf-8") as fh:
        return yaml.load(fh, Loader=_Loader)


def _nav_files(nav):
    for item in nav:
        if isinstance(item, str):
            yield item
        elif isinstance(item, dict):
            for value in item.values():
                yield from ([value] if isinstance(value, str) else _nav_files(value))


def _pages():
    pages = set()
    for path in glob.glob(os.path.join(DOCS, "**", "*"), recursive=True):
        rel = os.path.relpath(path, DOCS).replace(os.sep, "/")
        if rel.startswith("_") or "/_" in rel:
            continue  # docs/_ext: the build's own extensions, not pages
        if rel.endswith((".md", ".ipynb")):
            pages.add(rel)
    return pages


def test_every_page_is_in_the_nav_and_every_entry_exists():
    nav = list(_nav_files(_config()["nav"]))
    assert len(nav) == len(set(nav)), "a page is twice in the nav"
    missing = [p for p in nav if not os.path.exists(os.path.join(DOCS, p))]
    assert not missing, f"nav entries without a file: {missing}"
    left_out = sorted(_pages() - set(nav))
    assert not left_out, f"pages not in mkdocs.yml's nav: {left_out}"


def test_every_notebook_is_a_tutorial():
    notebooks = sorted(os.path.basename(p)
                       for p in glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
    assert notebooks
    nav = set(_nav_files(_config()["nav"]))
    for name in notebooks:
        page = os.path.join(DOCS, "tutorials", name)
        assert os.path.exists(page), f"notebooks/{name} has no docs/tutorials/{name}"
        assert os.path.samefile(page, os.path.join(ROOT, "notebooks", name)), \
            f"docs/tutorials/{name} must be the notebook itself (a link), not a copy"
        assert f"tutorials/{name}" in nav


def _public_names():
    """``jaxlattice.__all__``, read without importing the package (no JAX)."""
    tree = ast.parse(open(os.path.join(ROOT, "jaxlattice", "__init__.py"), encoding="utf-8").read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__"
                                                for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("jaxlattice/__init__.py has no __all__")


def test_the_api_reference_names_every_public_name():
    text = "\n".join(open(p, encoding="utf-8").read()
                     for p in glob.glob(os.path.join(DOCS, "api", "*.md")))
    # a cross-reference [`name`][jaxlattice.<module>.name] or a ::: jaxlattice.name directive
    missing = [n for n in _public_names()
               if not re.search(rf"\]\[jaxlattice(\.\w+)*\.{re.escape(n)}\]", text)
               and f"::: jaxlattice.{n}\n" not in text]
    assert not missing, f"public names missing from docs/api: {missing}"


def test_the_api_pages_document_existing_modules():
    for path in glob.glob(os.path.join(DOCS, "api", "*.md")):
        for target in re.findall(r"^::: ([\w.]+)", open(path, encoding="utf-8").read(), re.M):
            parts = target.split(".")
            base = os.path.join(ROOT, *parts)
            parent = os.path.join(ROOT, *parts[:-1])
            assert (os.path.isdir(base) or os.path.exists(base + ".py")
                    or os.path.isdir(parent) or os.path.exists(parent + ".py")), \
                f"{os.path.basename(path)}: ::: {target} names no module"


def test_nothing_points_outside_the_repository():
    files = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "mkdocs.yml")]
    files += [p for p in glob.glob(os.path.join(DOCS, "**", "*.md"), recursive=True)]
    for path in files:
        text = open(path, encoding="utf-8").read()
        assert not re.search(r"(^|[\s(`'\"/])shared/", text), \
            f"{os.path.relpath(path, ROOT)} points to shared/, which is not in the repository"


def test_the_readme_links_the_docs():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert "docs/index.md" in text and "mkdocs" in text
