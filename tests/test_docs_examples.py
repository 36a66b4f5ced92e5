"""Every fenced Python and shell example of ``README.md`` and ``docs/*.md`` runs, and its
shown output matches where it is deterministic; every name the docs cite exists.

The conventions (``docs/contributing-docs.md``):

* A fence must name its language. ``python`` blocks run, in order, in one fresh
  interpreter per page (a page's blocks share their names, as a reader types them one after
  the other); ``bash`` / ``sh`` / ``shell`` blocks run in ``bash -e``. Both run in a
  temporary folder where ``jaxlattice/data`` is the repository's, with the persistent
  compilation cache off. Other languages (``text``, ``toml``, ...) are not run.
* ``<!-- not run: REASON -->`` on the line before a fence: the block is not run (an install,
  a long run, several hosts). The reason is required.
* A ``text`` block that follows a run block (only blank lines between) is its output, and
  is compared with what the block printed: whitespace is normalised, ``...`` matches any
  text, and numbers match to a relative 1e-6 or an absolute 1e-12.
  ``<!-- output not compared: REASON -->`` before that ``text`` block: not compared (timings,
  paths of the machine).
"""

from __future__ import annotations

import ast
import dataclasses
import glob
import importlib
import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
PAGES = ["README.md"] + sorted(os.path.relpath(p, ROOT).replace(os.sep, "/")
                               for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))
RUN = {"python": "python", "bash": "shell", "sh": "shell", "shell": "shell"}
NOT_RUN = re.compile(r"^<!--\s*not run:\s*(\S.*?)\s*-->$")
NOT_COMPARED = re.compile(r"^<!--\s*output not compared:\s*(\S.*?)\s*-->$")
FENCE = re.compile(r"^(\s*)```(.*)$")

#: the blocks of pages this test's owner may not edit (docs/fitting.md, docs/solvers.md)
#: that cannot be run or compared as they stand: (page, first line of the block's code) ->
#: ("not run" | "output not compared", reason). They belong in the page as <!-- ... -->
#: marks; the page's owner moves them there. None now: docs/fitting.md's `jaxlattice fit`
#: transcript (its line 47) shows no time and is compared whole (its numbers are those of a
#: converged fit, the same on every machine to the digits shown).
EXCEPTIONS: dict[tuple[str, str], tuple[str, str]] = {}


@dataclasses.dataclass
class Block:
    page: str
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    skip: str | None = None  # the reason it is not run
    output: str | None = None  # the text block shown after it
    output_line: int = 0
    not_compared: str | None = None


def _mark(lines: list[str], fence: int, pattern) -> str | None:
    """The reason of a ``<!-- ... -->`` mark on the line before ``fence`` (0-based)."""
    if fence == 0:
        return None
    m = pattern.match(lines[fence - 1].strip())
    return m.group(1) if m else None


def parse(page: str) -> list[Block]:
    """The fenced blocks of ``page`` with their marks and shown outputs."""
    lines = open(os.path.join(ROOT, page), encoding="utf-8").read().split("\n")
    raw, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, lang = m.group(1), m.group(2).strip().split(" ")[0]
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith("```"):
            j += 1
        assert j < len(lines), f"{page}:{i + 1}: the fence is never closed"
        code = "\n".join(ln[len(indent):] for ln in lines[i + 1:j])
        raw.append((i, j, lang, code))
        i = j + 1
    blocks: list[Block] = []
    for k, (start, _, lang, code) in enumerate(raw):
        b = Block(page, start + 1, lang, code, skip=_mark(lines, start, NOT_RUN))
        exc = EXCEPTIONS.get((page, code.split("\n")[0]))
        if exc and exc[0] == "not run":
            b.skip = exc[1]
        if lang in RUN and k + 1 < len(raw) and raw[k + 1][2] == "text":
            nstart = raw[k + 1][0]
            between = lines[raw[k][1] + 1:nstart]
            marked = _mark(lines, nstart, NOT_COMPARED)
            if all(not s.strip() for s in between[:-1]) and (
                    not between or not between[-1].strip() or marked):
                b.output, b.output_line = raw[k + 1][3], nstart + 1
                b.not_compared = marked or (exc[1] if exc and exc[0] ==
                                            "output not compared" else None)
        blocks.append(b)
    return blocks


ALL = [b for page in PAGES for b in parse(page)]


# ------------------------------------------------------------------------------ the rules


def test_every_fence_names_its_language():
    untagged = [f"{b.page}:{b.line}" for b in ALL if not b.lang]
    assert not untagged, f"fences without a language (python, bash, text, toml, ...): {untagged}"


def test_marks_are_on_the_line_before_a_fence():
    """A mark that is not directly before a fence marks nothing: a mistake."""
    stray = []
    for page in PAGES:
        lines = open(os.path.join(ROOT, page), encoding="utf-8").read().split("\n")
        for n, text in enumerate(lines):
            if (NOT_RUN.match(text.strip()) or NOT_COMPARED.match(text.strip())) and not (
                    n + 1 < len(lines) and FENCE.match(lines[n + 1])):
                stray.append(f"{page}:{n + 1}")
    assert not stray, f"<!-- not run / output not compared --> not before a fence: {stray}"


def test_the_run_blocks_are_many():
    """The extraction finds the examples (a broken parser would pass every other test)."""
    run = [b for b in ALL if b.lang in RUN and b.skip is None]
    assert len(run) >= 20
    assert sum(b.output is not None and b.not_compared is None for b in run) >= 15


# ------------------------------------------------------------------------------ comparing

NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _pattern(expected: str):
    """A regex for ``expected`` (whitespace runs match any whitespace, ``...`` any text,
    numbers any number, captured)."""
    parts, pos = [], 0
    for m in re.finditer(rf"\.\.\.|{NUMBER}|\s+", expected):
        parts.append(re.escape(expected[pos:m.start()]))
        tok = m.group(0)
        parts.append(r"[\s\S]*?" if tok == "..." else r"\s+" if tok.isspace() else
                     rf"({NUMBER})")
        pos = m.end()
    parts.append(re.escape(expected[pos:]))
    return re.compile("".join(parts) + r"\Z")


def _numbers(text: str) -> list[str]:
    return [m.group(0) for m in re.finditer(rf"\.\.\.|{NUMBER}", text) if m.group(0) != "..."]


def matches(expected: str, actual: str) -> bool:
    """Whether ``actual`` shows ``expected`` (the conventions of the module docstring)."""
    expected, actual = expected.strip(), actual.strip()
    m = _pattern(expected).match(actual)
    if m is None:
        return False
    for want, got in zip(_numbers(expected), m.groups(), strict=True):
        w, g = float(want), float(got)
        if abs(w - g) > max(1e-12, 1e-6 * abs(w)):
            return False
    return True


@pytest.mark.parametrize("expected, actual, same", [
    ("converged 1 8.881784197001252e-16", "converged 1 4.440892098500626e-16", True),
    ("0.06467 1.0", "0.06467  0.9999999999", True),
    ("0.06467 1.0", "0.06468 1.0", False),
    ("(41,) 9.679756995950584e-16", "(41,) 1e-15", True),
    ("time compile ... s, solve ... s\nsum", "time compile 2.8 s, solve 0.01 s\nsum", True),
    ("linear converged", "lbfgs converged", False),
    ("[1, 5, 10] 10.23", "[1, 5, 10] 10.23 extra", False),
], ids=["tiny", "spaces", "digit", "tiny-2", "ellipsis", "word", "extra"])
def test_matches(expected, actual, same):
    assert matches(expected, actual) is same


# ------------------------------------------------------------------------------ running

DRIVER = r"""
import contextlib, io, json, sys, traceback
blocks = json.load(open(sys.argv[1]))
out, ns = [], {"__name__": "__main__"}
for code in blocks:
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            exec(compile(code, "<doc block>", "exec"), ns)
        out.append({"stdout": buf.getvalue(), "error": None})
    except BaseException:
        out.append({"stdout": buf.getvalue(), "error": traceback.format_exc()})
        break
json.dump(out, open(sys.argv[2], "w"))
"""


def _workdir(tmp_path) -> str:
    """A temporary folder where ``jaxlattice/data/...`` (the paths the docs use) resolve: a
    link to the package itself (a bare ``jaxlattice/data`` folder would be imported as a
    namespace package in its place)."""
    os.symlink(os.path.join(ROOT, "jaxlattice"), tmp_path / "jaxlattice")
    return str(tmp_path)


def _env() -> dict:
    env = dict(os.environ, JAXLATTICE_CACHE_DIR="none", MPLBACKEND="Agg",
               PYTHONWARNINGS="ignore")
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    return env


def _check_output(b: Block, printed: str) -> None:
    if b.output is None or b.not_compared:
        return
    assert matches(b.output, printed), (
        f"{b.page}:{b.line}: the output differs from the one shown at line "
        f"{b.output_line}:\n--- shown\n{b.output}\n--- printed\n{printed}")


PY_PAGES = sorted({b.page for b in ALL if b.lang == "python" and b.skip is None})


@pytest.mark.parametrize("page", PY_PAGES)
def test_python_examples_run(page, tmp_path):
    blocks = [b for b in ALL if b.page == page and b.lang == "python" and b.skip is None]
    cwd = _workdir(tmp_path)
    src, dst = tmp_path / "blocks.json", tmp_path / "results.json"
    src.write_text(json.dumps([b.code for b in blocks]))
    proc = subprocess.run([sys.executable, "-c", DRIVER, str(src), str(dst)], cwd=cwd,
                          env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(dst.read_text())
    for b, r in zip(blocks, results, strict=False):
        assert r["error"] is None, f"{b.page}:{b.line} raised:\n{r['error']}"
        _check_output(b, r["stdout"])
    assert len(results) == len(blocks)


SHELL = [b for b in ALL if RUN.get(b.lang) == "shell" and b.skip is None]


@pytest.mark.parametrize("block", SHELL, ids=[f"{b.page}:{b.line}" for b in SHELL])
def test_shell_examples_run(block, tmp_path):
    cwd = _workdir(tmp_path)
    proc = subprocess.run(["bash", "-e", "-c", block.code], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, (f"{block.page}:{block.line} exited {proc.returncode}:\n"
                                  f"{proc.stderr[-3000:]}")
    _check_output(block, proc.stdout)


def test_the_fit_transcript_is_compared():
    """docs/fitting.md's `jaxlattice fit` transcript is run and its output compared whole
    (it was exempt, for a time per step it no longer shows): a change in what the command
    prints, or in the fit, fails here."""
    fits = [b for b in ALL if b.page == "docs/fitting.md" and b.lang in ("bash", "sh", "shell")
            and b.code.startswith("jaxlattice fit ")]
    assert fits, "docs/fitting.md shows no `jaxlattice fit` run"
    b = fits[0]
    assert b.skip is None and b.output is not None and b.not_compared is None
    assert "wrote fit_wide/fit.json, fit_wide/fit.png, fit_wide/fit.pdf" in b.output


def test_every_not_run_block_says_why():
    for b in ALL:
        if b.skip is not None:
            assert len(b.skip) >= 8, f"{b.page}:{b.line}: give the reason it is not run"


# ------------------------------------------------------------------------------ names

CITED = re.compile(r"(?<![\w./])((?:jaxlattice|jl|jc)(?:\.[A-Za-z_]\w*)+)")
ALIASES = {"jl": "jaxlattice", "jc": "jaxlattice.continuum"}


def _resolve(name: str) -> bool:
    head, *rest = name.split(".")
    parts = ALIASES.get(head, head).split(".") + rest
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for attr in parts[k:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def _cited_names():
    for page in PAGES:
        text = open(os.path.join(ROOT, page), encoding="utf-8").read()
        for m in CITED.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            yield page, line, m.group(1)


#: names in pages this test's owner may not edit that do not exist (the page's owner, or
#: the code's, fixes them)
MISSING_ELSEWHERE: set = set()


def test_every_cited_name_exists():
    missing = [f"{page}:{line}: {name}" for page, line, name in _cited_names()
               if not _resolve(name) and (page, name) not in MISSING_ELSEWHERE]
    assert not missing, "names the docs cite that do not exist:\n" + "\n".join(missing)


def test_the_names_found_are_many():
    names = {name for _, _, name in _cited_names()}
    assert len(names) >= 30
    assert {"jl.solve", "jl.load_scene", "jl.PARAMETERS"} <= names


def test_python_blocks_parse():
    """Every Python block, run or not, is valid Python (a not-run block can still rot)."""
    for b in ALL:
        if b.lang == "python":
            try:
                ast.parse(textwrap.dedent(b.code))
            except SyntaxError as err:
                pytest.fail(f"{b.page}:{b.line}: {err}")


def test_scene_file_examples_load():
    """The scene files the docs show (``toml`` blocks) are valid scenes."""
    import jaxlattice as jl

    shown = [b for b in ALL if b.lang == "toml"]
    assert shown
    for b in shown:
        scene = jl.load_scene(b.code)
        assert scene.lattice.kind in ("triangular", "random", "cubic", "network"), b.line
