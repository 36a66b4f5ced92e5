"""``jaxlattice fit`` exits 0 only for a good fit (issue 26: "The CLI exits 0 only for
converged (2 otherwise, 1 on bad input)"; "Misspecified data ... are flagged, never a plain
converged"): a fit that converges but is flagged by a quality note exits 2, its status
stays the optimizer's ``converged``, and the terminal's ``verdict:`` line, fit.json
(``verdict``, ``flagged``, ``exit_code``, ``quality``) and the exit status agree; fit.json
and both figures are still written, as one set. Hostile: lattice data fitted with the
continuum forward (anisotropy and layers: the model-error notes), a curve of another shape
(chi2/dof in the hundreds), a fit stopped by ``--max-steps 2``; against them in-family
fits that exit 0.

Data: independent sparse solves of small lattices (``tests/fitting/matrix_data.py``), 1 %
noise, fixed seeds."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from jaxlattice.app.cli import main
from jaxlattice.fitting import data

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fitting"))
from matrix_data import lattice_curve  # noqa: E402

FILES = ["fit.json", "fit.pdf", "fit.png"]


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """``(exit status, stdout, stderr, fit.json or None)`` of ``jaxlattice fit ARGV``."""
    monkeypatch.setenv("JAXLATTICE_CACHE_DIR", "none")
    monkeypatch.chdir(tmp_path)

    def run(*argv, out="o"):
        try:
            code = main(["fit", *map(str, argv), "--out", out])
        except SystemExit as exit_:
            code = exit_.code
        cap = capsys.readouterr()
        path = tmp_path / out / "fit.json"
        js = json.loads(path.read_text()) if path.exists() else None
        return code, cap.out, cap.err, js

    return run


def _csv(tmp_path, curves, name, source):
    return data.write_curves(tmp_path / name, curves, source=source)


def _scene(tmp_path, width=21):
    path = tmp_path / "small.toml"
    path.write_text(f'[lattice]\nkind = "triangular"\nwidth = {width}\nlayers = 5\n'
                    '[solver]\nmethod = "linear"\n')
    return path


def _agree(code, out, js, verdict):
    """The exit status, the terminal and fit.json say the same; the files are one set."""
    assert js is not None, "fit.json not written"
    assert js["verdict"] == verdict and js["exit_code"] == code
    assert js["flagged"] is bool(js["quality"])
    assert js["good"] is (code == 0)
    lines = out.splitlines()
    assert lines[-1] == "wrote o/fit.json, o/fit.png, o/fit.pdf"
    assert lines[-2].startswith(f"verdict: {verdict}")
    assert f"exit status {code}" in lines[-2]
    for note in js["quality"]:  # every note once in full, its head in the verdict line
        assert out.count(note) == 1
        assert note.split(": ", 1)[0] in lines[-2]
    assert sorted(os.listdir("o")) == FILES
    assert all(os.path.getsize(os.path.join("o", f)) > 1000 for f in FILES)


@pytest.fixture(scope="module")
def smoothed_lattice_curves():
    """Gaussian-smoothed floor reactions (w = 1 d) of two triangular lattices (21 wide, 7
    and 10 rows) with K2/K1 = 2: independent sparse solves, 1 % noise."""
    return [lattice_curve("smoothed", 2, 21, rows, 60 + rows, k_ratio=2.0) for rows in (7, 10)]


def test_lattice_data_with_the_continuum_forward_exit_2_flagged(cli, tmp_path,
                                                                 smoothed_lattice_curves):
    """Lattice data, continuum forward: the fit converges with a fine chi2/dof, but the
    model-error note flags it: exit 2, status converged, verdict flagged, files written."""
    path = _csv(tmp_path, smoothed_lattice_curves, "lat.csv",
                "synthetic: sparse-solve lattice, K2/K1 = 2")
    code, out, _, js = cli(path, "--forward", "continuum")
    print(out)
    assert code == 2
    assert js["status"] == "converged"
    assert any(q.startswith("model error:") for q in js["quality"])
    _agree(code, out, js, "flagged")
    assert "status: converged" in out


def test_the_same_data_with_the_lattice_forward_exit_0(cli, tmp_path,
                                                      smoothed_lattice_curves):
    """In family: the same data with the lattice forward (the data's own lattice as the
    template): good, exit 0, verdict good, fit.json says so."""
    path = _csv(tmp_path, smoothed_lattice_curves, "lat.csv",
                "synthetic: sparse-solve lattice, K2/K1 = 2")
    code, out, _, js = cli(path, "--forward", "lattice", "--scene", _scene(tmp_path))
    print(out)
    assert code == 0, js["quality"]
    assert js["status"] == "converged" and js["quality"] == [] and not js["flagged"]
    _agree(code, out, js, "good")
    assert abs(js["params"]["k_ratio"] - 2.0) < 2 * js["uncertainty"]["k_ratio"]


def test_layered_lattice_data_with_the_layered_continuum_exit_2(cli, tmp_path):
    """The layers model's model-error note: two-group lattice data (factors 2, 0.5: an
    independent sparse solve) fitted with the layered continuum converge and are flagged;
    exit 2 with the files written."""
    curves = [lattice_curve("smoothed", 2, 21, rows, 70 + rows, factors=[2.0, 0.5])
              for rows in (7, 10)]
    path = _csv(tmp_path, curves, "layers.csv", "synthetic: sparse-solve two-group lattice")
    code, out, _, js = cli(path, "--model", "layers", "--n-layers", "2")
    print(out)
    assert code == 2
    assert js["status"] == "converged"
    notes = [q for q in js["quality"] if q.startswith("model error:")]
    assert len(notes) == 1 and "fitted layer factors" in notes[0]
    _agree(code, out, js, "flagged")


def test_a_curve_of_another_shape_exit_2(cli, tmp_path):
    """A box-shaped response (chi2/dof in the hundreds): flagged whatever the status, and
    the uncertainties scaled; exit 2, the files written."""
    x = np.linspace(-10.0, 10.0, 41)
    s = np.where(np.abs(x) < 4.0, 1 / 8.0, 0.0) + np.random.default_rng(5).normal(0, 1e-3, 41)
    path = _csv(tmp_path, [data.make_curve(x, s, h=4.0, error=1e-3, w=1.0)], "box.csv",
                "synthetic: a box, not a floor profile")
    code, out, _, js = cli(path)
    print(out)
    assert code == 2
    assert js["chi2_dof"] > 100 and js["uncertainty_scaling"] == "sqrt(chi2/dof)"
    _agree(code, out, js, "flagged" if js["status"] == "converged" else "not converged")


def test_max_steps_exit_2_not_converged_and_replaces_a_good_set(cli, tmp_path):
    """A good fit's files, then a fit stopped by --max-steps 2 into the same folder: exit 2,
    verdict not converged, and all three files are the new fit's (one set)."""
    curves = [lattice_curve("point", 2, 21, 7, 81, k_ratio=1.5)]
    path = _csv(tmp_path, curves, "point.csv", "synthetic: sparse-solve lattice, K2/K1 = 1.5")
    scene = _scene(tmp_path)
    code, out, _, js = cli(path, "--forward", "lattice", "--scene", scene)
    assert code == 0
    _agree(code, out, js, "good")
    before = {f: (tmp_path / "o" / f).read_bytes() for f in FILES}
    code, out, _, js = cli(path, "--forward", "lattice", "--scene", scene, "--max-steps", "2",
                           "--no-scan")
    print(out)
    assert code == 2 and js["status"] == "max_steps"
    _agree(code, out, js, "not converged")
    assert "status max_steps" in out.splitlines()[-2]
    assert all((tmp_path / "o" / f).read_bytes() != before[f] for f in FILES)


def test_bad_input_exit_1_nothing_written(cli, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# h: 4\nx,stress\n0,1\n1,oops\n")
    code, _, err, js = cli(bad)
    assert code == 1 and js is None and "line 4" in err
    assert not (tmp_path / "o").exists()
