"""Long solves talk: with ``progress`` on, CG and L-BFGS report iteration, residual and the
time left on stderr from inside the compiled loop (after the delay; a short solve with the
default delay stays silent), and the answer is the same as without."""

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import _progress

SCENE = {"lattice": {"width": 31, "layers": 12}, "solver": {"tol": 1e-10}}


@pytest.mark.parametrize("method", ["cg", "lbfgs"])
def test_progress_lines_from_inside_the_loop(capfd, monkeypatch, method):
    """On a terminal (stderr taken for one here): one line rewritten in place per report,
    closed when the solve returns."""
    monkeypatch.setattr(_progress, "plain_lines", lambda stream: False)
    scene = {**SCENE, "solver": {**SCENE["solver"], "method": method}}
    quiet = jl.solve(scene)
    capfd.readouterr()
    eq = jl.solve(scene, progress=0.0)  # no delay: every report is shown
    err = capfd.readouterr().err
    assert eq.status == "converged"
    np.testing.assert_array_equal(np.asarray(eq.x), np.asarray(quiet.x))
    lines = [ln.strip() for ln in err.split("\r") if ln.strip()]
    n = int(eq.iterations)
    assert len(lines) >= n // _progress.EVERY - 1
    assert lines[-1].startswith(f"iteration {(n - 1) // _progress.EVERY * _progress.EVERY}")
    assert "residual" in lines[-1] and "(tol 1e-10)" in lines[-1] and "s left" in lines[-1]
    assert err.endswith("\n")  # the line is closed when the solve returns


@pytest.mark.parametrize("method", ["cg", "lbfgs"])
def test_progress_off_a_terminal_is_plain_lines(capfd, method):
    """stderr that is neither a terminal nor a notebook (pytest's capture, like a log file):
    plain newline-terminated lines, at most one every PLAIN_EVERY seconds, the first at the
    loop's first report (iteration 0 of CG, 25 of L-BFGS); no carriage return."""
    scene = {**SCENE, "solver": {**SCENE["solver"], "method": method}}
    jl.solve(scene)
    capfd.readouterr()
    eq = jl.solve(scene, progress=0.0)
    err = capfd.readouterr().err
    assert eq.status == "converged" and "\r" not in err and err.endswith("\n")
    lines = err.splitlines()
    first = {"cg": 0, "lbfgs": _progress.EVERY}[method]
    assert lines and lines[0].startswith(f"iteration {first}, residual ")
    assert all(ln.startswith("iteration ") and "(tol 1e-10)" in ln for ln in lines)


def test_short_solve_with_the_default_delay_is_silent(capfd):
    eq = jl.solve({**SCENE, "solver": {"method": "cg"}}, progress=True)
    assert eq.status == "converged"
    assert capfd.readouterr().err == ""


def test_estimate_of_the_time_left():
    rep = _progress.Report(tol=1e-8, delay=0.0)
    rep.first = 1.0
    rep.start -= 10.0  # 10 s in, residual 1 -> 1e-4: 4 decades; 4 more to go
    assert "about 10 s left" in rep.line(100, 1e-4)
