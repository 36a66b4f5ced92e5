"""Griffe extension for the docs site: Sphinx roles become links, doctests code blocks.

jaxlattice's docstrings are Google style, but they name other objects with Sphinx roles
(``:func:`solve```, ``:class:`~jaxlattice.network.Model```, ``:mod:`.scene```), which
Markdown would print literally. This extension (loaded by mkdocstrings, see mkdocs.yml)
also takes an attribute's Sphinx ``#:`` comment as its docstring, and rewrites each role,
once the package is loaded, into an *optional* cross-reference: a link
to the object's entry in the API reference when the object is documented there, plain code
otherwise. An optional reference never fails the strict build, so a role naming a private
helper just renders as code. It also fences ``>>>`` examples as code blocks and turns
NumPy-style section titles (the continuum modules use them) into bold labels.

Targets resolve as Sphinx resolves them: ``~`` shows only the last component, a leading
``.`` is relative to the docstring's module, and a bare name is looked up in the scope of
the object whose docstring it is (its members, its module's imports, then its parents).
"""

from __future__ import annotations

import re

import griffe

DOCTEST_FLAG = re.compile(r"\s*#\s*doctest:.*$")
UNDERLINE = re.compile(r"^\s*-{3,}\s*$")
ROLE = re.compile(r":(?:func|class|meth|attr|mod|data|obj|exc):`(?P<target>[^`]+)`")

#: the modules the API reference documents, with their ``__all__``
DOCUMENTED = ["jaxlattice.scene", "jaxlattice.network", "jaxlattice.energy",
              "jaxlattice.solvers", "jaxlattice.fields", "jaxlattice.continuum",
              "jaxlattice.fitting", "jaxlattice.plot", "jaxlattice.app.paper",
              "jaxlattice.app.paper_fields", "jaxlattice.app.figures", "jaxlattice.app.export"]


def _walk(obj, seen):
    if obj.path in seen:
        return
    seen.add(obj.path)
    yield obj
    for member in obj.members.values():
        if member.is_alias:
            continue
        yield from _walk(member, seen)


def _fence_doctests(text):
    """Wrap every run of ``>>>`` lines (with their output, up to a blank line) in a ``pycon``
    code fence at the run's indentation, without doctest flags; Markdown would otherwise read
    ``>>>`` as nested block quotes."""
    out, lines, k = [], text.split("\n"), 0
    while k < len(lines):
        line = lines[k]
        if line.lstrip().startswith(">>>"):
            indent = line[: len(line) - len(line.lstrip())]
            out.append(indent + "```pycon")
            while k < len(lines) and lines[k].strip():
                out.append(DOCTEST_FLAG.sub("", lines[k]))
                k += 1
            out.append(indent + "```")
            continue
        out.append(line)
        k += 1
    return "\n".join(out)


def _numpy_headings(text):
    """NumPy-style section titles (a line underlined with dashes) as bold labels: under the
    Google parser they would become headings inside the page's table of contents."""
    lines = text.split("\n")
    for k in range(1, len(lines)):
        if UNDERLINE.match(lines[k]) and lines[k - 1].strip():
            indent = lines[k - 1][: len(lines[k - 1]) - len(lines[k - 1].lstrip())]
            lines[k - 1] = f"{indent}**{lines[k - 1].strip()}**"
            lines[k] = ""
    return "\n".join(lines)


def _final(obj):
    try:
        return obj.final_target if obj.is_alias else obj
    except Exception:  # an alias whose target is outside the loaded packages
        return None


def _comment_docstring(obj):
    """The Sphinx ``#:`` comment of an attribute (the lines just above it, or the end of its
    own line), as its docstring."""
    try:
        lines = obj.lines_collection[obj.filepath]
    except Exception:
        return None
    if not obj.lineno or obj.lineno > len(lines):
        return None
    own = lines[obj.lineno - 1]
    if "#:" in own:
        return own.split("#:", 1)[1].strip()
    above = []
    k = obj.lineno - 2
    while k >= 0 and lines[k].strip().startswith("#:"):
        above.insert(0, lines[k].strip()[2:].strip())
        k -= 1
    return " ".join(above) or None


class SphinxRoles(griffe.Extension):
    def on_package(self, *, pkg, **kwargs):
        if pkg.path != "jaxlattice":
            return
        self.pkg = pkg
        self.public = self._public_paths(pkg)
        for obj in _walk(pkg, set()):
            if obj.is_attribute and obj.docstring is None:
                text = _comment_docstring(obj)
                if text:
                    obj.docstring = griffe.Docstring(text, parent=obj)
            if obj.docstring is None:
                continue
            text = ROLE.sub(lambda m, o=obj: self._link(o, m), obj.docstring.value)
            obj.docstring.value = _fence_doctests(_numpy_headings(text))

    def _public_paths(self, pkg):
        """canonical path -> the path under which the API reference documents it"""
        public = {"jaxlattice": "jaxlattice"}
        for modpath in DOCUMENTED:
            mod = self._get(modpath)
            if mod is None:
                continue
            public[mod.path] = modpath
            for name in list(mod.exports or []):
                name = str(name)
                member = _final(mod.get_member(name)) if name in mod.members else None
                if member is None:
                    continue
                public.setdefault(member.path, f"{modpath}.{name}")
                for sub in getattr(member, "members", {}).values():
                    if not sub.is_alias and not sub.name.startswith("_"):
                        public.setdefault(sub.path, f"{modpath}.{name}.{sub.name}")
        cache = self._get("jaxlattice._cache.enable_compile_cache")
        if cache is not None:
            public[cache.path] = "jaxlattice.enable_compile_cache"
        return public

    def _get(self, path):
        obj = self.pkg
        for part in path.split(".")[1:]:
            try:
                obj = _final(obj.get_member(part))
            except (KeyError, AttributeError):
                return None
            if obj is None:
                return None
        return obj

    def _resolve(self, obj, target):
        if target.startswith("."):
            module = obj.module
            base = module.path if module.is_init_module else module.path.rpartition(".")[0]
            dots = len(target) - len(target.lstrip("."))
            for _ in range(dots - 1):
                base = base.rpartition(".")[0]
            candidates = [f"{base}.{target.lstrip('.')}"]
        elif target.startswith("jaxlattice"):
            candidates = [target]
        else:
            head, _, rest = target.partition(".")
            candidates = []
            try:
                resolved = obj.resolve(head)
                candidates.append(resolved + ("." + rest if rest else ""))
            except Exception:
                pass
            scope = obj
            while scope is not None:
                candidates.append(f"{scope.path}.{target}")
                scope = scope.parent
        for path in candidates:
            found = self._get(path) if path.startswith("jaxlattice") else None
            if found is not None:
                return self.public.get(found.path, found.path)
        return None

    def _link(self, obj, match):
        target = match["target"].strip()
        short = target.startswith("~")
        target = target.lstrip("~")
        shown = target.rpartition(".")[2] if short else target.lstrip(".")
        ident = self._resolve(obj, target) or target
        return f'<autoref identifier="{ident}" optional><code>{shown}</code></autoref>'
