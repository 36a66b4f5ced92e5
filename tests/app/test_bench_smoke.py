"""Smoke tests of the benchmark scripts: each runs its smallest configuration
(``--smoke``, in one process) into a temporary folder and writes JSON with the expected
keys, a markdown table and the plots. The committed results in experiments/results are not
touched."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run(script, out):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    res = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", script), "--smoke",
                          "--out", str(out)], capture_output=True, text=True, timeout=300,
                         env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    return res


@pytest.mark.slow
def test_bench_equilibrium_smoke(tmp_path):
    _run("bench_equilibrium.py", tmp_path)
    data = json.loads((tmp_path / "bench_equilibrium.json").read_text())
    assert {"machine", "rows", "eval_cost"} <= set(data)
    rows = {r["method"]: r for r in data["rows"]}
    assert rows["linear"]["status"] == "converged"
    assert rows["linear"]["rel_error"] < 1e-10  # against the independent scipy solve
    assert rows["lbfgs"]["rel_error"] < 1e-3
    assert data["eval_cost"][0]["stencil"] > 0
    assert "| size |" in (tmp_path / "bench_equilibrium.md").read_text()


@pytest.mark.slow
def test_speed_accuracy_smoke(tmp_path):
    _run("speed_accuracy.py", tmp_path)
    data = json.loads((tmp_path / "speed_accuracy.json").read_text())
    for key in ("machine", "mode", "sizes", "rows", "first_call", "analysis", "notes",
                "target_error"):
        assert key in data, key
    assert data["mode"] == "smoke"
    rows = {r["solver"]: r for r in data["rows"]}
    ref = next(r for r in data["rows"] if r["solver"].startswith("scipy + "))
    assert ref["error"] == 0.0 and ref["time"] > 0
    lin = rows["linear (CHOLMOD)"]
    for key in ("compile", "time", "times", "iterations", "status", "error", "peak_rss_mb"):
        assert key in lin, key
    assert lin["status"] == "converged" and lin["error"] < 1e-10
    lb = rows["lbfgs"]
    assert lb["status"] == "converged" and 1e-9 < lb["error"] < 1e-3
    stress = [r for r in data["rows"] if r["solver"].startswith("stress cut-off")]
    assert stress and all(r["error"] < 1e-6 for r in stress)
    fc = data["first_call"][0]
    assert {"import", "first_call", "compile", "solve", "cache"} <= set(fc)
    assert {"targets", "equal_accuracy", "recommendations"} <= set(data["analysis"])
    for ext in ("md", "png", "pdf"):
        assert (tmp_path / f"speed_accuracy.{ext}").stat().st_size > 0


@pytest.mark.slow
def test_scale_smoke(tmp_path):
    _run("scale.py", tmp_path)
    data = json.loads((tmp_path / "scale.json").read_text())
    for key in ("machine", "mode", "rows", "slopes", "largest", "memory_target_mb", "sweeps"):
        assert key in data, key
    assert data["mode"] == "smoke"
    for r in data["rows"]:
        for key in ("size", "dim", "method", "n_particles", "time", "peak_rss_mb", "status"):
            assert key in r, (key, r)
        assert r["status"] == "converged"
    assert {s["method"] for s in data["slopes"]} == {"linear", "cg"}
    sw = data["sweeps"][0]
    assert sw["n"] == 4 and sw["statuses"] == ["converged"] and sw["max_rel_diff"] < 1e-8
    for ext in ("md", "png", "pdf"):
        assert (tmp_path / f"scale.{ext}").stat().st_size > 0
