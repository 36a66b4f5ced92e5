"""``jaxlattice fit`` / ``run_fit``: fit.json keys and values, figure files, exit codes."""

import argparse
import json
import os

import numpy as np
import pytest

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.app.cli import main
from jaxlattice.app.fit_cli import run_fit
from jaxlattice.fitting import data

REQUIRED = ("params", "uncertainty", "loss", "status", "history", "data", "fit", "chi2_dof",
            "covariance", "model")


def _args(**kw):
    base = dict(data=None, scene=None, model="anisotropy", forward="continuum", out=None,
                optimizer="trf", n_layers=4, smoothness=0.0, max_steps=200)
    base.update(kw)
    return argparse.Namespace(**base)


@pytest.fixture(scope="module")
def lattice_csv(tmp_path_factory):
    """Two lattice curves (K2/K1 = 2, rows 6 and 8, width 21) with 1 % noise, as a CSV."""
    rng = np.random.default_rng(11)
    curves = []
    for rows in (6, 8):
        eq = jl.solve({"lattice": {"width": 21, "layers": rows},
                       "springs": {"k_oblique": 2.0}, "solver": {"method": "linear"}})
        x = np.linspace(-9.0, 9.0, 61)
        p = np.asarray(jl.floor_profile(eq, x, w=1.0))
        sd = 0.01 * p.max()
        curves.append(data.make_curve(x, p + rng.normal(0, sd, x.size), h=eq.height, error=sd,
                                      w=1.0))
    path = tmp_path_factory.mktemp("cli") / "lattice.csv"
    data.write_curves(path, curves, source="synthetic: test_fitting_cli lattice K2/K1 = 2")
    scene = path.parent / "small.toml"
    scene.write_text('[lattice]\nkind = "triangular"\nwidth = 21\nlayers = 6\n'
                     '[solver]\nmethod = "linear"\n')
    return path, scene


def test_run_fit_lattice_writes_fit_json_and_figure(lattice_csv, tmp_path):
    path, scene = lattice_csv
    out = tmp_path / "out"
    rc = run_fit(_args(data=str(path), scene=str(scene), forward="lattice", out=str(out)))
    assert rc == 0
    js = json.loads((out / "fit.json").read_text())
    for key in REQUIRED:
        assert key in js, key
    assert js["status"] == "converged"
    assert set(js["params"]) == set(js["uncertainty"]) >= {"k_ratio", "amplitude", "shift"}
    r, s = js["params"]["k_ratio"], js["uncertainty"]["k_ratio"]
    print(f"CLI lattice fit: K2/K1 = {r:.4f} +- {s:.4f} (true 2)")
    assert abs(r - 2.0) < 3 * s and s < 0.1
    assert js["model"]["nuisance"] == ["amplitude", "shift"]   # lattice: no thickness offset
    assert [e["layers"] for e in js["lattice"]] == [6, 8]
    assert len(js["data"]) == 2 and len(js["fit"]) == 2
    assert len(js["fit"][0]["stress"]) == len(js["data"][0]["x"]) == 61
    # trf: one history entry per accepted iteration, steps = residual evaluations
    assert 1 <= len(js["history"]["loss"]) <= js["steps"]
    assert js["loss"] == pytest.approx(min(js["history"]["loss"]), rel=1e-9)
    for ext in ("png", "pdf"):
        assert (out / f"fit.{ext}").stat().st_size > 10_000


def test_cli_main_continuum_layers_and_exit_codes(tmp_path, capsys):
    """Through the real command line: the layered continuum model on a continuum two-layer
    stack (recovered exactly; converged, but flagged by the model-error note -- a lattice
    with these factors at h = 4, 8 d differs from the continuum by more than the errors --
    so exit code 2); ``max_steps`` too small gives exit code 2 with the outputs still
    written; a bad file gives exit code 1 and a message naming the line."""
    base = jc.triangular_moduli(1.0, 1.0)
    curves = []
    for h in (4.0, 8.0):
        x = np.linspace(-2.5 * h, 2.5 * h, 41)
        p = np.asarray(jc.layered_floor_profile(x, jc.layers_from_factors(h, base, [2.0, 0.5]),
                                                "rough", w=1.0))
        curves.append(data.make_curve(x, p, h=h, error=0.002, w=1.0))
    path = data.write_curves(tmp_path / "layers.csv", curves,
                             source="synthetic: continuum two-layer stack, factors 2, 0.5")
    out = tmp_path / "out"
    rc = main(["fit", str(path), "--model", "layers", "--forward", "continuum", "--n-layers",
               "2", "--out", str(out), "--max-steps", "300",
               "--nuisance", "amplitude,shift,thickness_offset"])
    js = json.loads((out / "fit.json").read_text())
    assert rc == 2 and js["status"] == "converged" and js["verdict"] == "flagged"
    assert any(q.startswith("model error: ") for q in js["quality"])  # (noise-free data:
    # chi2/dof is also far below 1, a note of its own)
    f = np.asarray(js["params"]["layer_factors"])
    print(f"CLI layers: factors {f}, offset {js['params']['thickness_offset']:.2e}")
    np.testing.assert_allclose(f, [2.0, 0.5], rtol=1e-4)     # noise-free: exact
    assert "thickness_offset" in js["model"]["nuisance"]       # asked for
    assert abs(js["params"]["thickness_offset"]) < 1e-4
    assert len(js["uncertainty"]["layer_factors"]) == 2
    rc = main(["fit", str(path), "--model", "layers", "--forward", "continuum", "--n-layers",
               "2", "--out", str(tmp_path / "short"), "--max-steps", "2"])
    assert rc == 2
    short = json.loads((tmp_path / "short" / "fit.json").read_text())
    assert short["status"] == "max_steps"
    # without --nuisance the CLI fits what the Python API fits by default
    from jaxlattice.fitting import DEFAULT_NUISANCE, make_model

    assert tuple(short["model"]["nuisance"]) == DEFAULT_NUISANCE == make_model(
        "layers", "continuum").nuisance
    bad = tmp_path / "bad.csv"
    bad.write_text("# h: 4\nx,stress\n0,1\n1,oops\n")
    assert main(["fit", str(bad), "--out", str(tmp_path / "bad")]) == 1
    assert "line 4" in capsys.readouterr().err


def test_fit_help_shows_defaults(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["fit", "--help"])
    assert exit_.value.code == 0
    out = " ".join(capsys.readouterr().out.split())  # help wraps lines
    for text in ("(default: trf)", "(default: anisotropy)", "(default: continuum)",
                 "(default: 200)", "(default: gcv)"):
        assert text in out, text
    # a flag shows no "(default: True)", which read backwards for --no-scan: it says the
    # scan is on by default
    assert "(default: True)" not in out and "(default: False)" not in out
    assert "--no-scan skip the coarse log scan of the shape parameters (by default the scan " \
           "runs" in out


def test_point_values_with_the_cli_defaults_recover_k_ratio(tmp_path, capsys):
    """Issue 26's first case, small: point values at the floor sites (w = 0) of an
    independent sparse solve (K2/K1 = 1.7, 21 x 10, 1 % noise) with the CLI's defaults and
    the lattice forward: recovered, converged, exit 0; the quality notes (none here) and the
    keys the issue asks for are in fit.json; no FitQualityWarning is printed twice."""
    import sys

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parents[1] / "fitting"))
    from matrix_data import lattice_curve

    curves = [lattice_curve("point", 2, 21, L, 30 + L, k_ratio=1.7) for L in (7, 10)]
    path = data.write_curves(tmp_path / "point.csv", curves,
                             source="synthetic: sparse-solve floor reactions, K2/K1 = 1.7")
    scene = tmp_path / "s.toml"
    scene.write_text('[lattice]\nkind = "triangular"\nwidth = 21\nlayers = 5\n'
                     '[solver]\nmethod = "linear"\n')
    out = tmp_path / "out"
    rc = main(["fit", str(path), "--scene", str(scene), "--forward", "lattice", "--out",
               str(out)])
    js = json.loads((out / "fit.json").read_text())
    r, s = js["params"]["k_ratio"], js["uncertainty"]["k_ratio"]
    print(f"CLI point values: K2/K1 = {r:.4f} +- {s:.4f} (true 1.7), {js['status']}")
    assert rc == 0 and js["status"] == "converged"
    assert abs(r - 1.7) < 2 * s
    assert js["model"]["nuisance"] == ["amplitude"]  # no shift on point values by default
    for key in ("singular_values", "effective_parameters", "uncertainty_scaling",
                "regularisation", "quality"):
        assert key in js, key
    assert isinstance(js["quality"], list) and js["quality"] == []
    assert js["uncertainty_scaling"] == "none" and js["uncertainty_scaled_by_chi2_dof"] is False
    assert len(js["singular_values"]) == 2


def test_flagged_fit_says_so_once_and_consistently(tmp_path, capsys):
    """A curve of another shape: the terminal, fit.json and the exit code agree; each
    warning line appears once."""
    x = np.linspace(-10.0, 10.0, 41)
    s = np.where(np.abs(x) < 4.0, 1 / 8.0, 0.0) + np.random.default_rng(5).normal(0, 1e-3, 41)
    path = data.write_curves(tmp_path / "box.csv",
                             [data.make_curve(x, s, h=4.0, error=1e-3, w=1.0)],
                             source="synthetic: a box, not a floor profile")
    out = tmp_path / "out"
    rc = main(["fit", str(path), "--out", str(out)])
    cap = capsys.readouterr()
    js = json.loads((out / "fit.json").read_text())
    assert js["quality"] and not js["good"]
    assert rc == 2  # flagged (or not converged): never exit 0 (issue 26)
    assert js["exit_code"] == 2 and js["verdict"] in ("flagged", "not converged")
    assert js["uncertainty_scaling"] == "sqrt(chi2/dof)"
    assert js["uncertainty_scaled_by_chi2_dof"] is True
    assert "uncertainty scaling: sqrt(chi2/dof)" in cap.out
    text = cap.out + cap.err
    for note in js["quality"]:
        assert text.count(note) == 1, note
    assert "FitQualityWarning" not in cap.err


def _files(folder):
    """{name: bytes} of every file in ``folder``."""
    return {n: (folder / n).read_bytes() for n in sorted(os.listdir(folder))}


def test_fit_writes_fit_json_and_figures_as_a_set(tmp_path, capsys, monkeypatch):
    """fit.json and the figures are one set (``output_set``, as for ``jaxlattice run``): a
    completed fit replaces an earlier fit's three files together (the user's other files
    stay); a Ctrl-C while the figures are drawn (fit.json already written) exits 130 with one
    line and leaves the earlier fit's files byte for byte, no temporary folder left."""
    import jaxlattice.app.fit_cli as fit_cli

    x = np.linspace(-10.0, 10.0, 41)
    s = np.asarray(jc.floor_profile(x, 4.0, jc.triangular_moduli(1.0, 1.5), "rough", w=1.0))
    path = data.write_curves(tmp_path / "c.csv",
                             [data.make_curve(x, s, h=4.0, error=1e-3, w=1.0)],
                             source="synthetic: one curve for the outputs-as-a-set test")
    out = tmp_path / "out"
    out.mkdir()
    earlier = {"fit.json": b'{"status": "an earlier fit"}', "fit.pdf": b"earlier pdf",
               "fit.png": b"earlier png", "notes.txt": b"mine"}
    for name, content in earlier.items():
        (out / name).write_bytes(content)
    rc = main(["fit", str(path), "--out", str(out), "--max-steps", "20"])
    assert rc in (0, 2)
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"wrote {out}/fit.json, {out}/fit.png, {out}/fit.pdf")
    done = _files(out)
    assert sorted(done) == ["fit.json", "fit.pdf", "fit.png", "notes.txt"]
    assert done["notes.txt"] == b"mine"
    for name in ("fit.json", "fit.pdf", "fit.png"):  # every file of the earlier set replaced
        assert done[name] != earlier[name], name
    assert json.loads(done["fit.json"])["data_file"] == str(path)
    assert done["fit.png"].startswith(b"\x89PNG") and done["fit.pdf"].startswith(b"%PDF")

    def interrupted(result, model, curves, path_base, **kwargs):
        assert os.path.isfile(os.path.join(os.path.dirname(path_base), "fit.json"))
        with open(path_base + ".png", "wb") as fh:  # one figure half-written, then Ctrl-C
            fh.write(b"\x89PNG half")
        raise KeyboardInterrupt

    monkeypatch.setattr(fit_cli, "plot_fit", interrupted)
    rc = main(["fit", str(path), "--out", str(out), "--max-steps", "2"])
    cap = capsys.readouterr()
    assert rc == 130
    assert cap.err == f"jaxlattice: interrupted (Ctrl-C); {str(out)!r} is as it was\n"
    assert "wrote" not in cap.out
    assert _files(out) == done  # not a new fit.json beside the old figures
    assert sorted(os.listdir(tmp_path)) == ["c.csv", "out"]  # no temporary folder left
