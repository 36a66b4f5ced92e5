"""Hostile fitting input: measured-curve CSV files with bad rows, headers and units (the
message names the file and the line), curves and models with bad values, fits with fewer
points than parameters or bad options, ``jaxlattice fit`` on such files, and pure-noise data
(the fit must say that it determined nothing: a ``FitQualityWarning``, ``result.quality``,
and no absurdly small uncertainty).

Only the pure-noise cases run a fit (one compile of a 9-particle-wide lattice forward model,
shared by the seeds); every refusal happens before anything is compiled.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from jaxlattice import fitting
from jaxlattice.app.cli import main
from jaxlattice.fitting import FitQualityWarning, load_curves, make_curve, make_model

NAN, INF = math.nan, math.inf
HEADER = "# source: synthetic test curve\n# h: 4.0\n"
GOOD_ROWS = "x,stress,error\n-1.0,0.15,0.01\n0.0,0.20,0.01\n1.0,0.15,0.01\n"


def write(tmp_path, text, name="data.csv", bom=False):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8-sig" if bom else "utf-8")
    return path


# -- load_curves: the message names the file and the line -------------------------------------

LOAD_CASES = [
    (HEADER + "x,stress,error\n0.0,0.2,0.01\n1.0,nan,0.01\n",
     r"line 5: NaN in column 'stress'; remove the row or give a finite value"),
    (HEADER + "x,stress,error\nnan,0.2,0.01\n", r"line 4: NaN in column 'x'"),
    (HEADER + "x,stress,error\n0.0,0.2,0.01\n1.0,inf,0.01\n", r"line 5: inf in column 'stress'"),
    (HEADER + "x,stress,error\n0.0,-inf,0.01\n", r"line 4: inf in column 'stress'"),
    (HEADER + "x,stress,error\n0.0,0.2,NaN\n", r"line 4: NaN in column 'error'"),
    (HEADER + "x,stress,error\n0.0,0.2,0.01\n1.0,abc,0.01\n",
     r"line 5: bad row: column 'stress' = 'abc' is not a number"),
    (HEADER + "x,stress,error\n1;0,0.2,0.01\n", r"line 4: bad row: column 'x' = '1;0' is not "
                                                r"a number"),
    (HEADER + "x,stress,error\n0.0,0.2\n", r"line 4: bad row: 2 fields, the column header "
                                           r"\(line 3\) has 3 \(x,stress,error\)"),
    (HEADER + "x,stress,error\n0.0,0.2,0.01,7\n", r"line 4: bad row: 4 fields"),
    (HEADER + "x,stress,error\n0.0,0.2,0.01\n1.0,0.1,0\n",
     r"line 5: error must be > 0 \(one standard deviation\); got 0"),
    (HEADER + "x,stress,error\n0.0,0.2,-0.01\n", r"line 4: error must be > 0 \(one standard "
                                                 r"deviation\); got -0\.01"),
    ("# source: s\n# h: 4.0\nx,stress,h\n0.0,0.2,0\n", r"line 4: h \(thickness\) must be > 0"),
    (HEADER, r"no column header found; the first non-comment line must name the columns"),
    (HEADER + "x,stress,error\n", r"no data rows after the column header"),
    (HEADER + "x,sigma\n0,1\n", r"line 3: missing column 'stress' in the column header"),
    (HEADER + "x,stress,x\n0,1,2\n", r"line 3: column\(s\) \['x'\] appear more than once"),
    (HEADER + "# h: 5.0\nx,stress\n0,1\n", r"line 3: header key 'h' given twice \(first on "
                                           r"line 2\)"),
    ("# source: s\nx,stress\n0,1\n", r"line 2: no thickness: add '# h: VALUE'"),
    ("# source: s\n# h: -1\nx,stress\n0,1\n", r"line 2: h \(thickness\) must be > 0; got -1"),
    ("# source: s\n# h: abc\nx,stress\n0,1\n", r"line 2: 'h' must be a number, got 'abc'"),
    ("# source: s\n# h: 4, 6\nx,stress\n0,1\n", r"line 2: several thicknesses in '# h:' need "
                                                r"an 'h' column"),
    ("# source: s\n# h: 4\nx,stress,h\n0,1,5\n", r"line 2: the h column has thickness\(es\) "
                                                 r"\[.*5.*\] not listed in '# h: 4'"),
    (HEADER + "# units: x=ft\nx,stress\n0,1\n", r"line 3: unknown length unit 'ft' for x"),
    (HEADER + "# units: x mm\nx,stress\n0,1\n", r"line 3: units must be 'name=unit' pairs"),
    (HEADER + "# units: error=Pa\nx,stress\n0,1\n", r"line 3: 'error' takes the unit of stress"),
    (HEADER + "# units: load=N\nx,stress\n0,1\n", r"line 3: unknown quantity 'load' in units"),
    (HEADER + "# units: x=mm, stress=1/mm\nx,stress\n0,1\n",
     r"line 3: lengths in 'mm' need the header line '# d: VALUE'"),
    (HEADER + "# units: x=mm, stress=1/mm\n# d: -2\nx,stress\n0,1\n", r"line 4: d must be > 0"),
    (HEADER + "# units: x=mm, stress=Pa\n# d: 2\nx,stress\n0,1\n",
     r"line 3: stress in 'Pa' needs the applied force: add '# force: VALUE'"),
    (HEADER + "# units: x=mm, stress=Pa, force=N\n# d: 2\n# force: 0\nx,stress\n0,1\n",
     r"line 5: force must be > 0; got 0"),
    (HEADER + "# units: x=d, stress=1/mm\nx,stress\n0,1\n",
     r"line 3: x in 'd' and stress in '1/mm' mix lattice spacings with physical lengths"),
    (HEADER + "# units: stress=1/d^3\nx,stress\n0,1\n", r"line 3: stress unit '1/d\^3': the "
                                                        r"length power must be 1"),
    (HEADER + "# units: stress=furlong\nx,stress\n0,1\n", r"line 3: unknown stress unit "
                                                          r"'furlong'"),
    (HEADER + "# w: -1\nx,stress\n0,1\n", r"line 3: w must be >= 0 \(0 for point values\); "
                                          r"got -1"),
    (HEADER + "# dim: 4\nx,stress\n0,1\n", r"line 3: dim must be 2 or 3; got '4'"),
    (HEADER + "# dim: 3\nx,stress\n0,1\n", r"line 3: dim = 3 contradicts the stress unit"),
]


@pytest.mark.parametrize("text, match", LOAD_CASES, ids=[f"csv{i}" for i in range(len(LOAD_CASES))])
def test_load_curves_refused(tmp_path, text, match):
    path = write(tmp_path, text)
    where = re.escape(str(path)) + (", " if match.startswith("line") else ": ")
    with pytest.raises(ValueError, match=where + match):
        load_curves(path)


@pytest.mark.parametrize("as_path", [
    False,
    pytest.param(True,
          id="pathlib"),
], ids=["str", "pathlib"])
def test_load_curves_missing_file(tmp_path, as_path):
    path = tmp_path / "missing.csv"
    with pytest.raises(ValueError, match=rf"data file {re.escape(repr(str(path)))} not found "
                                         rf"\(shipped examples: synthetic_layered"):
        load_curves(path if as_path else str(path))


@pytest.mark.parametrize("text, source", [(HEADER + GOOD_ROWS, "synthetic test curve"),
                                          ("# source: s\n# h: 4.0\n\n" + GOOD_ROWS, "s")],
                         ids=["header", "blank-line"])
def test_load_curves_with_bom(tmp_path, text, source):
    path = write(tmp_path, text, bom=True)
    assert path.read_bytes()[:3] == b"\xef\xbb\xbf"
    (curve,) = load_curves(path)
    assert curve.h == 4.0 and curve.has_error and curve.dim == 2
    assert curve.x.tolist() == [-1.0, 0.0, 1.0]
    assert curve.stress.tolist() == [0.15, 0.20, 0.15]
    assert curve.error.tolist() == [0.01, 0.01, 0.01]
    assert curve.source == source


def test_bom_on_the_column_header(tmp_path):
    # no header lines: the BOM sits on the column header, which must still name x and stress
    path = write(tmp_path, "x,stress,h\n0.0,0.2,4.0\n1.0,0.1,4.0\n", bom=True)
    (curve,) = load_curves(path)
    assert curve.h == 4.0 and curve.x.tolist() == [0.0, 1.0]


# -- make_curve ---------------------------------------------------------------------------------

X3 = [-1.0, 0.0, 1.0]
S3 = [0.1, 0.2, 0.1]


@pytest.mark.parametrize("kwargs, match", [
    ({"x": [-1.0, NAN, 1.0]}, r"x\[1\] is not finite \(nan\); remove or fix that point"),
    ({"stress": [INF, 0.2, 0.1]}, r"stress\[0\] is not finite \(inf\)"),
    ({"error": [0.01, 0.01, 0.0]}, r"error\[2\] must be finite and > 0 \(one standard "
                                   r"deviation\); got 0\.0; drop the error column"),
    ({"error": -0.01}, r"error\[0\] must be finite and > 0 \(one standard deviation\); got "
                       r"-0\.01"),
    ({"error": [0.01, NAN, 0.01]}, r"error\[1\] must be finite and > 0"),
    ({"h": 0.0}, r"h \(layer thickness\) must be finite and > 0; got 0\.0"),
    ({"h": -2.0}, r"h \(layer thickness\) must be finite and > 0; got -2\.0"),
    ({"h": NAN}, r"h \(layer thickness\) must be finite and > 0; got nan"),
    ({"w": -1.0}, r"w \(sensor / smoothing width\) must be finite and >= 0; got -1\.0"),
    ({"w": INF}, r"w \(sensor / smoothing width\) must be finite and >= 0; got inf"),
    ({"dim": 4}, r"dim must be 2 or 3; got 4"),
    ({"stress": [0.1, 0.2]}, r"x and stress must be 1D arrays of the same length; got shapes "
                             r"\(3,\) and \(2,\)"),
    ({"x": [], "stress": []}, r"a curve needs at least one point"),
], ids=["x-nan", "stress-inf", "error-zero", "error-neg", "error-nan", "h-zero", "h-neg",
        "h-nan", "w-neg", "w-inf", "dim", "shapes", "empty"])
def test_make_curve_refused(kwargs, match):
    args = {"x": X3, "stress": S3, "h": 4.0, "error": 0.01, **kwargs}
    with pytest.raises(ValueError, match=match):
        make_curve(args.pop("x"), args.pop("stress"), args.pop("h"), args.pop("error"), **args)


# -- models ------------------------------------------------------------------------------------

TINY = {"lattice": {"width": 9, "layers": 2}, "solver": {"method": "linear"}}


@pytest.mark.parametrize("args, kwargs, match", [
    (("bogus", "continuum"), {},
     r"model must be one of anisotropy, layers, isotropic, transverse; got 'bogus'"),
    (("anisotropy", "fem"), {}, r"forward must be one of .*; got 'fem'"),
    (("anisotropy", "continuum"), {"n_groups": 3}, r"n_groups \(--n-layers\) applies to the "
                                                   r"layers model only"),
    (("layers", "continuum"), {"n_groups": 0}, r"n_groups \(--n-layers\) must be an integer "
                                               r">= 1; got 0"),
    (("layers", "continuum"), {"n_groups": True}, r"n_groups \(--n-layers\) must be an integer"),
    (("layers", "continuum"), {"n_groups": 2.5}, r"n_groups \(--n-layers\) must be an integer"),
    (("layers", "continuum"), {"smoothness": -1.0}, r"smoothness must be a finite number >= 0"),
    (("layers", "continuum"), {"smoothness": NAN}, r"smoothness must be a finite number >= 0"),
    (("anisotropy", "continuum"), {"nuisance": ("scale",)}, r"unknown nuisance parameter\(s\) "
                                                            r"\['scale'\]"),
    (("anisotropy", "continuum"), {"nuisance": ("shift", "shift")},
     r"nuisance parameters listed twice"),
    (("anisotropy", "continuum"), {"fixed": {"offset": 1.0}}, r"unknown fixed parameter\(s\) "
                                                              r"\['offset'\]"),
    (("anisotropy", "continuum"), {"nuisance": ("amplitude",), "fixed": {"amplitude": 2.0}},
     r"\['amplitude'\] are both fitted \(nuisance\) and fixed"),
    (("anisotropy", "continuum"), {"nuisance": (), "fixed": {"amplitude": 0.0}},
     r"fixed amplitude must be > 0; got 0\.0"),
    (("anisotropy", "continuum"), {"floor": "sticky"}, r"floor must be 'rough' or "
                                                       r"'frictionless'; got 'sticky'"),
    (("anisotropy", "continuum"), {"floor": "compliant"}, r"the continuum forward supports "
                                                          r"floor = 'rough' or 'frictionless'"),
    (("anisotropy", "lattice"), {"scene": TINY, "floor": "frictionless"},
     r"floor='frictionless' contradicts the scene's \[boundary\] floor = 'rough'"),
    (("anisotropy", "lattice"), {"nuisance": ("amplitude", "thickness_offset")},
     r"thickness_offset applies to the continuum forward only"),
    (("anisotropy", "lattice"), {"scene": {"lattice": {"kind": "random", "width": 9,
                                                       "layers": 2}}},
     r"the anisotropy model needs a regular lattice"),
    (("anisotropy", "lattice"), {"scene": {**TINY, "load": {"force": 0.0, "gravity": 1.0}}},
     r"the lattice forward needs \[load\] force > 0"),
    (("anisotropy", "lattice"), {"lattice_w": 0.0}, r"lattice_w must be > 0"),
    (("anisotropy", "lattice"), {"lattice_w": NAN}, r"lattice_w must be > 0"),
    (("anisotropy", "lattice"), {"scene": {"lattice": {"width": 9.0}}},
     r"\[lattice\] width must be an integer >= 1, got 9\.0"),
], ids=["kind", "forward", "groups-anisotropy", "groups-0", "groups-bool", "groups-float",
        "smooth-neg", "smooth-nan", "nuisance", "nuisance-twice", "fixed-unknown",
        "fixed-and-fitted", "fixed-amplitude", "floor", "compliant-continuum", "floor-scene",
        "offset-lattice", "random", "no-force", "lattice-w-0", "lattice-w-nan", "scene"])
def test_make_model_refused(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_model(*args, **kwargs)


# -- fit: refused before anything is compiled --------------------------------------------------

def _curve(n, error=0.01):
    x = np.linspace(-5.0, 5.0, n)
    return make_curve(x, np.exp(-x**2 / 8.0) / 5.0, 4.0, error)


@pytest.mark.parametrize("n, nuisance, params", [
    (1, ("amplitude", "shift"), 3), (2, ("amplitude", "shift"), 3), (3, ("amplitude", "shift"), 3),
    (1, (), 1), (2, ("amplitude",), 2),
], ids=["1-for-3", "2-for-3", "3-for-3", "1-for-1", "2-for-2"])
def test_fit_fewer_points_than_parameters(n, nuisance, params):
    model = make_model("anisotropy", "continuum", nuisance=nuisance)
    with pytest.raises(ValueError, match=rf"{n} data point\(s\) for {params} fitted "
                                         rf"parameter\(s\) \(.*log_k_ratio.*\): a fit needs "
                                         rf"more points than parameters"):
        fitting.fit([_curve(n)], model, progress=False)


def test_fit_layers_fewer_points_than_groups():
    model = make_model("layers", "continuum", n_groups=4, nuisance=("amplitude",))
    with pytest.raises(ValueError, match=r"3 data point\(s\) for 4 fitted parameter\(s\) "
                                         r"\(log_amplitude, log_factors\[0\], log_factors\[1\], "
                                         r"log_factors\[2\]\)"):
        fitting.fit([_curve(3)], model, progress=False)


@pytest.mark.parametrize("kwargs, match", [
    ({"optimizer": "sgd"}, r"optimizer must be one of trf, lm, lbfgs, adam; got 'sgd'"),
    ({"max_steps": 0}, r"max_steps must be an integer >= 1; got 0"),
    ({"max_steps": True}, r"max_steps must be an integer >= 1; got True"),
    ({"max_steps": 2.5}, r"max_steps must be an integer >= 1; got 2\.5"),
    ({"learning_rate": 0.0}, r"learning_rate must be > 0; got 0\.0"),
    ({"learning_rate": NAN}, r"learning_rate must be > 0; got nan"),
    ({"params0": {"k": 1.0}}, r"params0 must have the keys and shapes of "
                              r"models\.init_params\(model\)"),
], ids=["optimizer", "steps-0", "steps-bool", "steps-float", "lr-0", "lr-nan", "params0"])
def test_fit_options_refused(kwargs, match):
    model = make_model("anisotropy", "continuum")
    with pytest.raises(ValueError, match=match):
        fitting.fit([_curve(9)], model, progress=False, **kwargs)


@pytest.mark.parametrize("curves, match", [
    ([], r"no curves to fit"),
    ([np.zeros(3)], r"curves must be MeasuredCurve objects \(data\.load_curves / "
                    r"data\.make_curve\); got ndarray"),
    (["data.csv"], r"curves must be MeasuredCurve objects .*; got str"),
], ids=["empty", "array", "path"])
def test_fit_bad_curves(curves, match):
    with pytest.raises(ValueError, match=match):
        fitting.fit(curves, make_model("anisotropy", "continuum"), progress=False)


@pytest.mark.parametrize("kwargs, match", [
    ({"k_ratio": 0.0}, r"start k_ratio must be > 0; got 0\.0"),
    ({"k_ratio": -1.0}, r"start k_ratio must be > 0; got -1\.0"),
    ({"amplitude": 0.0}, r"start amplitude must be > 0; got 0\.0"),
], ids=["k0", "kneg", "amp0"])
def test_init_params_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        fitting.init_params(make_model("anisotropy", "continuum"), **kwargs)


# -- pure noise: the fit must say it determined nothing ------------------------------------------

NOISE_MODEL = make_model("anisotropy", "lattice", scene=TINY, nuisance=("amplitude",))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pure_noise_fit_says_so(seed):
    rng = np.random.default_rng(seed)
    x = np.linspace(-4.0, 4.0, 9)
    h = math.sqrt(3.0)  # a lattice height (3 rows): no rescaling warning
    curve = make_curve(x, rng.normal(0.0, 0.01, x.size), h=h, error=0.01)
    with pytest.warns(FitQualityWarning) as record:
        result = fitting.fit([curve], NOISE_MODEL, progress=False, max_steps=30)
    assert result.quality, "a pure-noise fit must carry a quality warning"
    assert not result.good
    warned = [str(w.message) for w in record if issubclass(w.category, FitQualityWarning)]
    assert sorted(warned) == sorted(result.quality)
    assert any("consistent with 0" in q or "bound of its range" in q or "not resolved" in q
               for q in result.quality)
    assert not any("edge of its range" in q for q in result.quality)
    assert result.status != "converged" or result.quality
    k, dk = float(result.params["k_ratio"]), float(result.uncertainty["k_ratio"])
    # never outside its range; the uncertainty not absurdly small: undetermined (NaN / inf),
    # at least half the value itself, or the value a bound (status at_bound)
    assert 1e-3 <= k <= 1e3
    assert math.isnan(dk) or dk >= 0.5 * k or result.status == "at_bound", (k, dk)
    a, da = float(result.params["amplitude"]), float(result.uncertainty["amplitude"])
    assert da > 0 and abs(a) <= 2.0 * da  # the amplitude is consistent with no response


# -- jaxlattice fit ------------------------------------------------------------------------------

@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JAXLATTICE_CACHE_DIR", "none")
    monkeypatch.chdir(tmp_path)

    def run(*argv):
        try:
            code = main(list(argv))
        except SystemExit as exit_:
            code = exit_.code
        out, err = capsys.readouterr()
        return code, out, err

    return run


def _error_line(err):
    lines = [ln for ln in err.splitlines() if ln.startswith("jaxlattice: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def test_fit_cli_missing_csv(cli):
    code, _, err = cli("fit", "missing.csv", "--out", "o")
    assert code == 1
    assert _error_line(err).startswith("jaxlattice: error: data file 'missing.csv' not found "
                                       "(shipped examples: ")


@pytest.mark.parametrize("bom", [True, False], ids=["bom", "plain"])
def test_fit_cli_one_row_refused(cli, tmp_path, bom):
    # with a BOM the header must still be read (else: "no thickness"): the refusal that comes
    # is the one of the fit, fewer points than parameters (point values: amplitude only)
    write(tmp_path, HEADER + "x,stress,error\n0.0,0.2,0.01\n", name="one.csv", bom=bom)
    code, _, err = cli("fit", "one.csv", "--out", "o")
    assert code == 1
    assert _error_line(err).startswith("jaxlattice: error: 1 data point(s) for 2 fitted "
                                       "parameter(s) (log_amplitude, log_k_ratio): a fit "
                                       "needs more points than parameters")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("rows, line", [
    ("0.0,0.2,0.01\n1.0,abc,0.01\n", "line 5: bad row: column 'stress' = 'abc' is not a number"),
    ("0.0,0.2,0.01\n1.0,nan,0.01\n", "line 5: NaN in column 'stress'"),
    ("0.0,0.2,0.01\n1.0,0.1,0\n", "line 5: error must be > 0 (one standard deviation); got 0"),
    ("0.0,0.2,-1e-3\n1.0,0.1,0.01\n", "line 4: error must be > 0 (one standard deviation); "
                                      "got -1e-3"),
    ("0.0,0.2,0.01\n1.0,0.1\n", "line 5: bad row: 2 fields"),
], ids=["text", "nan", "zero-error", "negative-error", "short"])
def test_fit_cli_bad_rows_name_the_line(cli, tmp_path, rows, line):
    write(tmp_path, HEADER + "x,stress,error\n" + rows, name="bad.csv")
    code, _, err = cli("fit", "bad.csv", "--out", "o")
    assert code == 1
    assert _error_line(err).startswith(f"jaxlattice: error: bad.csv, {line}")


@pytest.mark.parametrize("argv, match", [
    (("--max-steps", "0"), r"max_steps must be an integer >= 1; got 0"),
    (("--nuisance", "scale"), r"unknown nuisance parameter\(s\) \['scale'\]"),
    (("--model", "layers", "--n-layers", "0"), r"n_groups \(--n-layers\) must be an integer "
                                               r">= 1; got 0"),
    (("--smoothness", "-1"), r"smoothness must be a finite number >= 0"),
    (("--forward", "lattice", "--scene", "missing.toml"), r"scene 'missing\.toml': no such file"),
], ids=["steps", "nuisance", "groups", "smoothness", "scene"])
def test_fit_cli_bad_options_exit_1(cli, tmp_path, argv, match):
    write(tmp_path, HEADER + GOOD_ROWS, name="good.csv")
    code, _, err = cli("fit", "good.csv", "--out", "o", *argv)
    assert code == 1
    assert re.match(r"jaxlattice: error: " + match, _error_line(err))


@pytest.mark.parametrize("argv, what", [
    (("--max-steps", "x"), "argument --max-steps: invalid int value: 'x'"),
    (("--model", "bogus"), "argument --model: invalid choice: 'bogus'"),
    (("--forward", "fem"), "argument --forward: invalid choice: 'fem'"),
    (("--optimizer", "sgd"), "argument --optimizer: invalid choice: 'sgd'"),
], ids=["steps", "model", "forward", "optimizer"])
def test_fit_cli_argparse_exit_1(cli, argv, what):
    """Bad input, argparse's included, exits 1 (2 means: the fit ran and did not converge)."""
    code, _, err = cli("fit", "good.csv", *argv)
    assert code == 1
    assert what in err


def test_fit_cli_out_is_a_file_refused_before_fitting(cli, tmp_path, monkeypatch):
    import jaxlattice.app.fit_cli as fit_cli

    def no_fit(*args, **kwargs):
        raise AssertionError("the fit ran although --out names a file")

    monkeypatch.setattr(fit_cli, "fit", no_fit)
    write(tmp_path, HEADER + GOOD_ROWS, name="good.csv")
    (tmp_path / "afile").write_text("keep")
    code, _, err = cli("fit", "good.csv", "--out", "afile")
    assert code == 1
    assert _error_line(err).startswith("jaxlattice: error: --out 'afile' exists and is a file")
    assert (tmp_path / "afile").read_text() == "keep"


# -- issue 26: new inputs refused with the parameter named ---------------------------------------

@pytest.mark.parametrize("text, match", [
    (HEADER + "# bin: -1\nx,stress\n0,1\n", r"line 3: bin must be >= 0 \(0: not binned\); got -1"),
    (HEADER + "# w: 1\n# bin: 3\nx,stress\n0,1\n", r"line 4: bin = 3 and w = 1: a curve is "
                                                    r"binned or smoothed, not both"),
    (HEADER + "# bin: abc\nx,stress\n0,1\n", r"line 3: 'bin' must be a number, got 'abc'"),
    (HEADER + "x,stress,realisation\n0,1,0\n1,1,0\n", r"line 4: a realisation column needs "
                                                      r"at least two realisations"),
], ids=["bin-neg", "bin-and-w", "bin-text", "one-realisation"])
def test_load_curves_new_headers_refused(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ", " + match):
        load_curves(path)


@pytest.mark.parametrize("kwargs, match", [
    ({"gtol": 0.0}, r"gtol must be a finite number > 0; got 0\.0"),
    ({"xtol": NAN}, r"xtol must be a finite number > 0; got nan"),
    ({"regularise": "lcurve"}, r"regularise must be one of gcv, none; got 'lcurve'"),
    ({"params0": {"log_k_ratio": 10.0, "log_amplitude": 0.0, "shift": 0.0}},
     r"the start is outside the parameters' ranges \(fitting\.bounds\.RANGES\): "
     r"log_k_ratio = 10 \(range \[-6\.908, 6\.908\]\)"),
], ids=["gtol", "xtol", "regularise", "start-outside"])
def test_fit_new_options_refused(kwargs, match):
    model = make_model("anisotropy", "continuum")
    with pytest.raises(ValueError, match=match):
        fitting.fit([_curve(9)], model, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"bin": -1.0}, r"bin \(window width of binned data\) must be finite and >= 0"),
    ({"bin": 2.0, "w": 1.0}, r"a curve is smoothed \(w = 1\.0\) or binned \(bin = 2\.0\), not "
                             r"both"),
    ({"covariance": np.eye(2)}, r"covariance must be a finite symmetric \(3, 3\) matrix"),
    ({"covariance": -np.eye(3)}, r"covariance must be positive definite"),
], ids=["bin-neg", "bin-and-w", "cov-shape", "cov-indefinite"])
def test_make_curve_new_arguments_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_curve(X3, S3, 4.0, 0.01, **kwargs)


def test_binned_3d_curves_are_annular_bins():
    """3D binned curves exist now (annuli around the radius), no longer refused."""
    c = make_curve([0.0, 1.0, 2.0], S3, 4.0, 0.01, bin=2.0, dim=3)  # radii
    assert c.kind == "binned" and c.dim == 3 and c.bin == 2.0
