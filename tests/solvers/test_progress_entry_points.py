"""Long work talks from every entry point: ``progress=`` on ``jl.equilibrium``,
``jl.floor_reaction_z`` and ``jl.sweep`` as on ``jl.solve`` (iteration and residual of the
iterative loop on stderr; plain lines where stderr is neither a terminal nor a notebook);
nothing shown, and nothing broken, where there is nothing to show (a direct solve, a call
traced inside the caller's jit)."""

import io

import jax
import jax.numpy as jnp
import pytest

import jaxlattice as jl
from jaxlattice.solvers import _progress

SCENE = jl.load_scene({"lattice": {"width": 9, "layers": 4}, "solver": {"method": "cg"}})


@pytest.fixture
def stderr(capsys):
    """What the test wrote on stderr so far (pytest's capture: not a terminal)."""

    class Err:
        text = ""

        def getvalue(self):
            self.text += capsys.readouterr().err
            return self.text

    return Err()


def _lines(text):
    assert "\r" not in text  # a StringIO is neither a terminal nor a notebook
    return [ln for ln in text.splitlines() if ln]


def test_equilibrium_and_floor_reaction_show_the_loop(stderr):
    eq = jl.equilibrium(SCENE, progress=0.0)
    assert eq.status == "converged"
    first = _lines(stderr.getvalue())
    assert first and first[0].startswith("iteration 0, residual 1.00e+00 (tol 1e-08)")
    R = jl.floor_reaction_z(SCENE, {"k_oblique": 1.5}, progress=0.0)
    assert R.shape == (9,)
    assert len(_lines(stderr.getvalue())) > len(first)


def test_sweep_shows_the_worst_running_entry(stderr):
    eqs = jl.sweep(SCENE, {"k_oblique": jnp.array([0.5, 1.0, 2.0])}, progress=0.0)
    assert list(eqs.status) == ["converged"] * 3
    lines = _lines(stderr.getvalue())
    assert lines and all(ln.startswith("sweep of 3: iteration ") for ln in lines)


def test_nothing_to_show_stays_silent(stderr):
    """A direct solve (no loop), the default (progress off), and a call traced inside the
    caller's jit (it returns before the solve runs) print nothing and give the same
    floor reactions."""
    direct = jl.floor_reaction_z(SCENE, method="linear", progress=0.0)
    plain = jl.floor_reaction_z(SCENE)
    jitted = jax.jit(lambda k: jl.floor_reaction_z(SCENE, {"k_oblique": k}, progress=0.0))(1.0)
    assert stderr.getvalue() == ""
    assert float(jnp.max(jnp.abs(direct - plain))) < 1e-7
    assert float(jnp.max(jnp.abs(jitted - plain))) < 1e-12


def test_batched_report_takes_the_highest_iteration_and_its_worst_residual():
    """The entries of a vmapped loop report one by one: the line follows the highest
    iteration, the largest residual among the entries at it, and leaves out the entries
    that have stopped (their count is frozen)."""
    out = io.StringIO()
    rep = _progress.Report(1e-8, delay=0.0, stream=out, plain=False, batched=True)
    with rep:
        for it, res in ((0, 1.0), (0, 2.0), (25, 1e-3), (0, 5.0), (25, 4e-3), (25, 2e-3)):
            rep.show(it, res)
    shown = [part.split(" (tol")[0] for part in out.getvalue().strip().split("\r") if part]
    assert shown == ["iteration 0, residual 1.00e+00", "iteration 0, residual 2.00e+00",
                     "iteration 25, residual 1.00e-03", "iteration 25, residual 4.00e-03",
                     "iteration 25, residual 4.00e-03"]
