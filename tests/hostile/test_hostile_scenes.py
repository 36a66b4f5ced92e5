"""Hostile scenes: every key of a scene with a wrong type, a bad value or a bad choice, unknown
keys and sections, impossible combinations, huge lattices, bad sources (directories, missing
files, invalid TOML) and network scenes.

Every case asserts the exact outcome: a ``ValueError`` whose message names the key (with its
``[section]``) and what is wrong, or, for the few controls, the exact value that was loaded.
Nothing here solves a scene (milliseconds per case).
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import build_model

NAN, INF = math.nan, math.inf
BASE = {"lattice": {"width": 5, "layers": 3}}


def scene_with(section: str, key: str, value, base=None) -> dict:
    data = copy.deepcopy(BASE if base is None else base)
    data.setdefault(section, {})[key] = value
    return data


def refused(source, match: str):
    with pytest.raises(ValueError, match=match) as err:
        jl.load_scene(source)
    return str(err.value)


# -- integer keys --------------------------------------------------------------------------

INT_KEYS = [("lattice", "width", 1), ("lattice", "layers", 2), ("lattice", "depth", 1),
            ("lattice", "seed", 0), ("solver", "max_steps", 1), ("solver", "memory", 1)]


def _int_cases():
    for sec, key, lo in INT_KEYS:
        name = re.escape(f"[{sec}] {key}")
        must = rf"{name} must be an integer >= {lo}"
        yield pytest.param(sec, key, "2", rf"{must}, got '2' \(a string\)", id=f"{key}-string")
        yield pytest.param(sec, key, True, rf"{must}, got True \(a bool\)", id=f"{key}-bool")
        yield pytest.param(sec, key, [3], rf"{name} must be an integer >= {lo}, got \[3\]",
                           id=f"{key}-list")
        yield pytest.param(sec, key, 9.0, rf"{name} must be an integer >= {lo}, got 9\.0",
                           id=f"{key}-float-9.0")
        yield pytest.param(sec, key, NAN, rf"{name} must be an integer >= {lo}, got nan",
                           id=f"{key}-nan")
        yield pytest.param(sec, key, INF, rf"{name} must be an integer >= {lo}, got inf",
                           id=f"{key}-inf")
        yield pytest.param(sec, key, lo - 1, rf"{name} must be >= {lo}, got {lo - 1}",
                           id=f"{key}-below-minimum")
        if key != "depth":  # depth = None means "= width"
            yield pytest.param(sec, key, None, rf"{name} must be an integer >= {lo}, got None",
                               id=f"{key}-None")


@pytest.mark.parametrize("section, key, value, match", list(_int_cases()))
def test_integer_key_refused(section, key, value, match):
    refused(scene_with(section, key, value), match)


# -- real-number keys ----------------------------------------------------------------------

# (section, key, rule, None allowed): rule "pos" (> 0), "nonneg" (>= 0), "any"
FLOAT_KEYS = [("lattice", "amplitude", "nonneg", False), ("lattice", "cutoff", "pos", False),
              ("lattice", "spacing", "pos", False), ("springs", "k", "pos", False),
              ("springs", "k_horizontal", "pos", True), ("springs", "k_oblique", "pos", True),
              ("springs", "k_nearest", "pos", True), ("springs", "k_diagonal", "pos", True),
              ("load", "force", "nonneg", False), ("load", "gravity", "nonneg", False),
              ("load", "offset", "any", False), ("boundary", "floor_stiffness", "pos", False),
              ("solver", "tol", "pos", False), ("solver", "divergence_bound", "pos", False)]


def _float_cases():
    for sec, key, rule, none_ok in FLOAT_KEYS:
        name = re.escape(f"[{sec}] {key}")
        yield pytest.param(sec, key, "2.0", rf"{name} must be a number, got '2\.0' \(a string\)",
                           id=f"{key}-string")
        yield pytest.param(sec, key, True, rf"{name} must be a number, got True \(a bool\)",
                           id=f"{key}-bool")
        yield pytest.param(sec, key, [0.1], rf"{name} must be a number, got \[0\.1\]",
                           id=f"{key}-list")
        yield pytest.param(sec, key, NAN, rf"{name} must be finite, got nan", id=f"{key}-nan")
        yield pytest.param(sec, key, INF, rf"{name} must be finite, got inf", id=f"{key}-inf")
        if not none_ok:
            yield pytest.param(sec, key, None, rf"{name} must be a number, got None",
                               id=f"{key}-None")
        if rule == "pos":
            yield pytest.param(sec, key, 0.0, rf"{name} must be > 0, got 0", id=f"{key}-zero")
            yield pytest.param(sec, key, -1.0, rf"{name} must be > 0, got -1", id=f"{key}-neg")
        elif rule == "nonneg":
            yield pytest.param(sec, key, -1.0, rf"{name} must be >= 0, got -1", id=f"{key}-neg")


@pytest.mark.parametrize("section, key, value, match", list(_float_cases()))
def test_number_key_refused(section, key, value, match):
    refused(scene_with(section, key, value), match)


# -- choices ---------------------------------------------------------------------------------

CHOICES = [("lattice", "kind", "triangular, random, cubic, network"),
           ("lattice", "floppy", "drop, raise"),
           ("springs", "law", "harmonic, one-sided"),
           ("boundary", "floor", "rough, frictionless, compliant"),
           ("boundary", "walls", "free, frictionless, periodic"),
           ("solver", "method", "auto, lbfgs, linear, cg"),
           ("solver", "backend", "optax, jaxopt"),
           ("solver", "dtype", "float64, float32"),
           ("solver", "precondition", "none, jacobi, factor, multigrid, amg"),
           ("solver", "direct_backend", "auto, cholmod, superlu"),
           ("solver", "engine", "compact, optax")]


@pytest.mark.parametrize("value", ["bogus", True, None, 1], ids=["bogus", "bool", "None", "int"])
@pytest.mark.parametrize("section, key, allowed", CHOICES, ids=[c[1] for c in CHOICES])
def test_choice_refused(section, key, allowed, value):
    refused(scene_with(section, key, value),
            rf"{re.escape(f'[{section}] {key}')} must be one of {re.escape(allowed)}; got "
            rf"{re.escape(repr(value))}")


@pytest.mark.parametrize("value", ["true", 1, None, "yes"])
def test_linear_must_be_a_bool(value):
    refused(scene_with("springs", "linear", value),
            rf"\[springs\] linear must be true or false, got {re.escape(repr(value))}")


def test_precondition_toml_boolean_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[lattice]\nwidth = 5\nlayers = 3\n[solver]\nprecondition = true\n")
    refused(str(path), r"\[solver\] precondition must be one of none, jacobi, factor, "
                       r"multigrid, amg; got True")


# -- the same refusals from TOML files --------------------------------------------------------

TOML_CASES = [
    ("[lattice]\nwidth = 9.0\n", r"\[lattice\] width must be an integer >= 1, got 9\.0"),
    ("[lattice]\nlayers = 1\n", r"\[lattice\] layers must be >= 2, got 1"),
    ('[springs]\nk = "2.0"\n', r"\[springs\] k must be a number, got '2\.0' \(a string\)"),
    ("[springs]\nk_oblique = nan\n", r"\[springs\] k_oblique must be finite, got nan"),
    ("[springs]\nk_horizontal = -inf\n", r"\[springs\] k_horizontal must be finite, got -inf"),
    ("[load]\ndirection = [0.0, 0.0]\n", r"\[load\] direction must be a non-zero vector"),
    ("[load]\noffset = 1.25\n", r"\[load\] offset must be within \[-1, 1\]"),
    ("[solver]\ntol = 0\n", r"\[solver\] tol must be > 0, got 0"),
    ("[solver]\nmax_steps = 1e3\n", r"\[solver\] max_steps must be an integer >= 1, got 1000\.0"),
    ("[lattice]\nwidht = 5\n", r"unknown key\(s\) in \[lattice\]: widht; allowed: amplitude,"),
    ("[extra]\na = 1\n", r"unknown scene section\(s\): extra; allowed: lattice, springs, load"),
    ('solver = "cg"\n', r"\[solver\] must be a table of keys, got str"),
]


@pytest.mark.parametrize("text, match", TOML_CASES,
                         ids=[f"toml{i}" for i in range(len(TOML_CASES))])
def test_toml_file_refused(tmp_path, text, match):
    path = tmp_path / "s.toml"
    path.write_text(text)
    refused(str(path), match)


# -- unknown keys and sections --------------------------------------------------------------

@pytest.mark.parametrize("data, match", [
    ({"lattice": {"widht": 5}}, r"unknown key\(s\) in \[lattice\]: widht; allowed: .*width"),
    ({"springs": {"K": 1.0}}, r"unknown key\(s\) in \[springs\]: K; allowed: .*k_oblique"),
    ({"load": {"weight": 1.0}}, r"unknown key\(s\) in \[load\]: weight; allowed: .*gravity"),
    ({"boundary": {"wall": "free"}}, r"unknown key\(s\) in \[boundary\]: wall; allowed: .*walls"),
    ({"solver": {"tolerance": 1e-6}}, r"unknown key\(s\) in \[solver\]: tolerance; allowed: .*tol"),
    ({"lattices": {"width": 5}}, r"unknown scene section\(s\): lattices; allowed: lattice"),
    ({"lattice": {"width": 5}, "extra": {}}, r"unknown scene section\(s\): extra"),
    ({"solver": "cg"}, r"\[solver\] must be a table of keys, got str"),
    ({"lattice": [5, 3]}, r"\[lattice\] must be a table of keys, got list"),
    ({"load": 1.0}, r"\[load\] must be a table of keys, got float"),
], ids=["lattice-key", "springs-key", "load-key", "boundary-key", "solver-key",
        "section-typo", "extra-section", "section-str", "section-list", "section-float"])
def test_unknown_key_or_section(data, match):
    refused(data, match)


@pytest.mark.parametrize("name", [
    pytest.param([1]),
    pytest.param(None),
])
def test_name_must_be_a_string(name):
    refused({**BASE, "name": name}, r"name must be a string")


# -- layer_factors and direction --------------------------------------------------------------

@pytest.mark.parametrize("value, match", [
    ([1.0, 1.0], r"\[springs\] layer_factors must have one entry per layer \(3\), got 2"),
    ([1.0] * 4, r"\[springs\] layer_factors must have one entry per layer \(3\), got 4"),
    ([1.0, "a", 1.0], r"\[springs\] layer_factors\[1\] must be a number, got 'a' \(a string\)"),
    ("1,1,1", r"\[springs\] layer_factors must be a list of numbers, got '1,1,1'"),
    (1.0, r"\[springs\] layer_factors must be a list of numbers, got 1\.0"),
    ({"a": 1}, r"\[springs\] layer_factors must be a list of numbers, got \{'a': 1\}"),
    ([1.0, 0.0, 1.0], r"\[springs\] layer_factors\[1\] must be > 0, got 0"),
    ([1.0, -2.0, 1.0], r"\[springs\] layer_factors\[1\] must be > 0, got -2"),
    ([1.0, 1.0, NAN], r"\[springs\] layer_factors\[2\] must be finite, got nan"),
    ([INF, 1.0, 1.0], r"\[springs\] layer_factors\[0\] must be finite, got inf"),
    ([True, 1.0, 1.0], r"\[springs\] layer_factors\[0\] must be a number, got True \(a bool\)"),
    ([[1.0, 1.0, 1.0]],
     r"\[springs\] layer_factors\[0\] must be a number, got \[1\.0, 1\.0, 1\.0\]"),
    pytest.param(None, r"\[springs\] layer_factors must be a list of numbers \(one per "
                       r"layer\), got None"),
], ids=["short", "long", "string-entry", "string", "number", "dict", "zero", "negative", "nan",
        "inf", "bool-entry", "nested", "None"])
def test_layer_factors_refused(value, match):
    refused(scene_with("springs", "layer_factors", value), match)


CUBIC = {"lattice": {"kind": "cubic", "width": 3, "layers": 2}}


@pytest.mark.parametrize("base, value, match", [
    (BASE, [0.0, -1.0, 0.0], r"\[load\] direction must have 2 components for a triangular "
                             r"lattice, got 3"),
    (BASE, [1.0], r"\[load\] direction must have 2 components for a triangular lattice, got 1"),
    (CUBIC, [0.0, -1.0], r"\[load\] direction must have 3 components for a cubic lattice, got 2"),
    (BASE, [0.0, 0.0], r"\[load\] direction must be a non-zero vector"),
    (CUBIC, [0.0, 0.0, 0.0], r"\[load\] direction must be a non-zero vector"),
    (BASE, "down", r"\[load\] direction must be a list of numbers, got 'down'"),
    (BASE, 1.0, r"\[load\] direction must be a list of numbers, got 1\.0"),
    (BASE, ["a", -1.0], r"\[load\] direction must be a number, got 'a' \(a string\)"),
    (BASE, [NAN, -1.0], r"\[load\] direction must be finite, got nan"),
    (BASE, [0.0, -INF], r"\[load\] direction must be finite, got -inf"),
    (BASE, [True, -1.0], r"\[load\] direction must be a number, got True \(a bool\)"),
], ids=["3-in-2D", "1-in-2D", "2-in-3D", "zero-2D", "zero-3D", "string", "number",
        "string-entry", "nan", "inf", "bool"])
def test_direction_refused(base, value, match):
    refused(scene_with("load", "direction", value, base), match)


@pytest.mark.parametrize("offset", [1.0000001, -1.0000001, 1.25, -3.0, 1e300])
def test_offset_beyond_one_spacing_refused(offset):
    refused(scene_with("load", "offset", offset),
            rf"\[load\] offset must be within \[-1, 1\] lattice spacings of the middle top "
            rf"particle \(the force is shared linearly with its top-row neighbour\), got "
            rf"{re.escape(repr(offset))}")


@pytest.mark.parametrize("offset", [1.0, -1.0, 0.8, 0.5, -0.5, 0.0])
def test_offset_within_one_spacing_loads(offset):
    assert jl.load_scene(scene_with("load", "offset", offset)).load.offset == offset


def test_offset_of_the_scene_is_the_load_offset_parameter():
    """[load] offset = 0.8 solves as the parameter load_offset = 0.8 (the same range)."""
    base = {"lattice": {"width": 7, "layers": 3}}
    by_scene = jl.floor_reaction_z({**base, "load": {"offset": 0.8}})
    by_param = jl.floor_reaction_z(base, {"load_offset": 0.8})
    np.testing.assert_allclose(np.asarray(by_scene), np.asarray(by_param), rtol=0, atol=1e-13)


# -- combinations ---------------------------------------------------------------------------

@pytest.mark.parametrize("data, match", [
    ({"springs": {"law": "one-sided"}, "load": {"gravity": 1.0}},
     r"one-sided springs under gravity with free side walls have no equilibrium .*set "
     r"\[boundary\] walls = 'frictionless'"),
    ({"springs": {"law": "one-sided"}, "load": {"gravity": 0.5, "force": 0.0}},
     r"one-sided springs under gravity with free side walls have no equilibrium"),
    ({"load": {"force": 0.0, "gravity": 0.0}},
     r"\[load\] force and gravity are both 0: nothing loads the lattice"),
    ({"springs": {"linear": False}, "solver": {"method": "linear"}},
     r"\[solver\] method = 'linear' needs a linear scene \(law = 'harmonic' and linear = "
     r"true\); use method = 'lbfgs'"),
    ({"springs": {"linear": False}, "solver": {"method": "cg"}},
     r"\[solver\] method = 'cg' needs a linear scene"),
    ({"springs": {"law": "one-sided"}, "solver": {"method": "linear"}},
     r"\[solver\] method = 'linear' needs a linear scene"),
    ({"springs": {"law": "one-sided"}, "solver": {"method": "cg"}},
     r"\[solver\] method = 'cg' needs a linear scene"),
    ({"lattice": {"kind": "random"}, "solver": {"precondition": "amg", "method": "linear"}},
     r"\[solver\] precondition = 'amg' applies to method = 'cg' or 'lbfgs'"),
    ({"lattice": {"kind": "cubic"}, "solver": {"precondition": "multigrid", "method": "linear"}},
     r"\[solver\] precondition = 'multigrid' applies to method = 'cg' or 'lbfgs'"),
    ({"lattice": {"kind": "cubic", "width": 5, "layers": 3}, "boundary": {"floor": "frictionless"},
      "solver": {"precondition": "multigrid"}},
     r"\[solver\] precondition = 'multigrid' does not support a frictionless floor with free "
     r"walls"),
    ({"solver": {"precondition": "jacobi", "method": "cg"}},
     r"\[solver\] precondition = 'jacobi' applies to method = 'lbfgs' .* not 'cg'"),
    ({"solver": {"precondition": "jacobi", "method": "linear"}},
     r"\[solver\] precondition = 'jacobi' applies to method = 'lbfgs' .* not 'linear'"),
    ({"solver": {"precondition": "factor", "method": "linear"}},
     r"\[solver\] precondition = 'factor' applies to method = 'lbfgs' .* not 'linear'"),
    ({"solver": {"precondition": "factor", "method": "cg"}},
     r"\[solver\] precondition = 'factor' applies to method = 'lbfgs' .* not 'cg'"),
    ({"solver": {"precondition": "jacobi", "backend": "jaxopt"}},
     r"\[solver\] precondition needs backend = 'optax'"),
    ({"lattice": {"kind": "cubic"}, "solver": {"precondition": "multigrid", "backend": "jaxopt"}},
     r"\[solver\] precondition needs backend = 'optax'"),
    ({"solver": {"precondition": "factor", "engine": "optax"}},
     r"\[solver\] engine = 'optax' takes no preconditioner but 'jacobi'"),
    ({"lattice": {"kind": "cubic"}, "solver": {"precondition": "multigrid", "engine": "optax"}},
     r"\[solver\] engine = 'optax' takes no preconditioner but 'jacobi'"),
    ({"lattice": {"file": "net.npz"}},
     r"\[lattice\] file is for kind = 'network' \(got kind = 'triangular'\)"),
], ids=["one-sided-gravity-free", "one-sided-gravity-only", "no-load", "linear-on-full",
        "cg-on-full", "linear-on-one-sided", "cg-on-one-sided",
        "multigrid-random", "multigrid-linear", "multigrid-frictionless-free", "jacobi-cg",
        "jacobi-linear", "factor-linear", "factor-cg", "jacobi-jaxopt", "multigrid-jaxopt",
        "optax-factor", "optax-multigrid", "file-on-triangular"])
def test_combination_refused(data, match):
    refused(data, match)


def test_one_sided_gravity_with_frictionless_walls_loads():
    s = jl.load_scene({"springs": {"law": "one-sided"}, "load": {"gravity": 1.0},
                       "boundary": {"walls": "frictionless"}})
    assert (s.springs.law, s.load.gravity, s.boundary.walls) == ("one-sided", 1.0, "frictionless")


# -- huge lattices: refused by the memory estimate before anything is built ------------------

@pytest.mark.parametrize("lattice, count, what, gb", [
    ({"width": 10**7, "layers": 10**6}, "1e+13", "width x layers", "1e+07"),
    ({"width": 10**9, "layers": 2}, "2e+09", "width x layers", "2e+03"),
    ({"kind": "cubic", "width": 10**4, "layers": 10**3}, "1e+11", "width x layers x depth",
     "3e+05"),
    ({"kind": "cubic", "width": 10**4, "depth": 10**4, "layers": 10**4}, "1e+12",
     "width x layers x depth", "3e+06"),
], ids=["2D-1e13", "2D-wide", "cubic-1e11", "cubic-1e12"])
def test_huge_lattice_refused_with_particles_and_gb(lattice, count, what, gb):
    msg = refused({"lattice": lattice},
                  rf"\[lattice\] {re.escape(count)} particles \({what}\) need at least "
                  rf"~{re.escape(gb)} GB, more than this machine's [0-9.e+]+ GB; use a smaller "
                  rf"lattice")
    assert "GB" in msg


# -- bad sources ---------------------------------------------------------------------------------

def test_directory_as_scene(tmp_path):
    d = tmp_path / "scene.toml"
    d.mkdir()
    refused(str(d), rf"scene {re.escape(repr(str(d)))} is a directory; give a scene file")


@pytest.mark.parametrize("name", ["missing.toml", "miss[1].toml", "a=b.toml", "[x].toml",
                                  "k=v", "paper-fig99"])
def test_missing_file_says_no_such_file(tmp_path, name):
    path = str(tmp_path / name) if name.endswith(".toml") else name
    refused(path, rf"scene {re.escape(repr(path))}: no such file or built-in scene")


@pytest.mark.parametrize("text, match", [
    ("[lattice]\nwidth = \n", r"scene TOML string: invalid TOML: Invalid value"),
    ("[lattice]\nwidth = 5\nwidth = 6\n", r"scene TOML string: invalid TOML: Cannot overwrite"),
    ("[lattice\nwidth = 5\n", r"scene TOML string: invalid TOML"),
    ("[lattice]\nkind = triangular\n", r"scene TOML string: invalid TOML"),
], ids=["empty-value", "duplicate", "open-table", "bare-string"])
def test_invalid_toml_string(text, match):
    refused(text, match)


def test_invalid_toml_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[lattice\nwidth = 5\n")
    refused(str(path), rf"scene file {re.escape(str(path))}: invalid TOML: Expected ']'")


def test_undecodable_scene_file(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfe\x00[lattice]")
    refused(str(path), rf"scene file {re.escape(str(path))}: cannot be read \('utf-8' codec")


@pytest.mark.parametrize("source", [5, None, ["lattice"], 2.5])
def test_scene_of_the_wrong_type(source):
    refused(source, rf"scene must be a path, a TOML string, a mapping or a Scene, got "
                    rf"{type(source).__name__}")


# -- replace ------------------------------------------------------------------------------------

@pytest.mark.parametrize("changes, match", [
    ({"foo": {"a": 1}}, r"unknown scene section 'foo'; allowed: lattice, springs"),
    ({"lattice": {"width": 9.0}}, r"\[lattice\] width must be an integer >= 1, got 9\.0"),
    ({"solver": {"tol": -1.0}}, r"\[solver\] tol must be > 0, got -1"),
    ({"lattice": {"widht": 1}}, r"unknown key\(s\) in \[lattice\]: widht"),
    pytest.param({"solver": "cg"}, r"\[solver\] must be a table of keys"),
], ids=["section", "width-float", "tol", "key", "section-not-table"])
def test_replace_refused(changes, match):
    scene = jl.load_scene(BASE)
    with pytest.raises(ValueError, match=match):
        jl.replace(scene, **changes)


# -- network scenes ------------------------------------------------------------------------------

NET = {"kind": "network", "file": "/nonexistent/jaxlattice-net.npz"}


@pytest.mark.parametrize("lattice, extra, match", [
    ({"kind": "network"}, {}, r"\[lattice\] kind = 'network' needs file = 'PATH'"),
    ({"kind": "network", "file": ["a.npz"]}, {}, r"\[lattice\] kind = 'network' needs file"),
    ({**NET, "floor_type": 1, "floor_below": 0.5}, {},
     r"\[lattice\] give floor_type or floor_below, not both"),
    ({**NET, "format": "xyz"}, {},
     r"\[lattice\] format must be one of , npz, csv, lammps-data, lammps-dump; got 'xyz'"),
    ({**NET, "dimension": 4}, {}, r"\[lattice\] dimension must be one of 2, 3; got 4"),
    ({**NET, "dimension": True}, {},
     r"\[lattice\] dimension must be an integer >= 2, got True \(a bool\)"),
    pytest.param({**NET, "dimension": 2.0}, {}, r"\[lattice\] dimension must be"),
    ({**NET, "contact_law": "linear"}, {},
     r"\[lattice\] contact_law must be one of constant, hertz; got 'linear'"),
    ({**NET, "floor_type": -1}, {}, r"\[lattice\] floor_type must be >= 0, got -1"),
    ({**NET, "floor_type": 1.0}, {}, r"\[lattice\] floor_type must be an integer >= 0, got 1\.0"),
    ({**NET, "floor_below": NAN}, {}, r"\[lattice\] floor_below must be finite, got nan"),
    ({**NET, "floor_below": "0.5"}, {}, r"\[lattice\] floor_below must be a number, got '0\.5'"),
    ({**NET, "load_id": -1}, {}, r"\[lattice\] load_id must be >= 0, got -1"),
    ({**NET, "load_id": 2.0}, {}, r"\[lattice\] load_id must be an integer >= 0, got 2\.0"),
    ({**NET, "contact_tolerance": -1.0}, {}, r"\[lattice\] contact_tolerance must be >= 0"),
    (NET, {"boundary": {"walls": "frictionless"}},
     r"\[boundary\] walls = 'frictionless' is not defined for a network"),
    (NET, {"load": {"offset": 0.25}}, r"\[load\] offset is not defined for a network"),
], ids=["no-file", "file-list", "both-floor-keys", "format", "dimension-4", "dimension-bool",
        "dimension-float", "contact-law", "floor-type-neg", "floor-type-float",
        "floor-below-nan", "floor-below-str", "load-id-neg", "load-id-float", "tolerance-neg",
        "walls", "offset"])
def test_network_scene_refused(lattice, extra, match):
    refused({"lattice": lattice, **extra}, match)


def test_network_missing_file_is_refused_when_built():
    scene = jl.load_scene({"lattice": NET})  # the file is read when the model is built
    with pytest.raises(ValueError, match=r"\[lattice\] file '/nonexistent/jaxlattice-net\.npz': "
                                         r"no such file"):
        build_model(scene)


def test_network_file_relative_to_scene_file(tmp_path):
    path = tmp_path / "net.toml"
    path.write_text('[lattice]\nkind = "network"\nfile = "gone.npz"\n')
    with pytest.raises(ValueError, match=rf"\[lattice\] file "
                                         rf"{re.escape(repr(str(tmp_path / 'gone.npz')))}: "
                                         rf"no such file"):
        jl.solve(str(path))


def test_multi_line_toml_string_is_a_scene_not_a_file_name():
    """A TOML string longer than a file name may be (issue 30's doc test: the example
    scene file of scene-format.md, passed as a string, raised 'File name too long')."""
    text = "name = \"long\"\n" + "".join(f"# comment line {i} to make it long\n"
                                           for i in range(20)) + "[lattice]\nwidth = 7\n"
    assert len(text) > 300
    scene = jl.load_scene(text)
    assert (scene.name, scene.lattice.width) == ("long", 7)
