"""Several processes, for real: two local processes with JAX's distributed runtime over the
loopback (experiments/two_processes.py, launched as docs/scale.md shows) solve one lattice
and a sweep over the devices of both; each holds the whole answer, equal to one process's
to 1e-10."""

import os
import socket
import subprocess
import sys

import jax.numpy as jnp
import numpy as np

import jaxlattice as jl

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "experiments", "two_processes.py")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_give_one_processs_answers(tmp_path):
    port = _free_port()
    env = {**os.environ, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}
    cmd = lambda r: [sys.executable, SCRIPT, "--rank", str(r), "--processes", "2", "--port",
                     str(port), "--out", str(tmp_path)]
    procs = [subprocess.Popen(cmd(r), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for r in (0, 1)]
    try:
        outs = [p.communicate(timeout=240)[0] for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, out in zip(procs, outs, strict=True):
        assert p.returncode == 0, out[-3000:]
    scene = {"lattice": {"width": 41, "layers": 16},
             "solver": {"method": "cg", "precondition": "multigrid", "tol": 1e-12}}
    one = np.asarray(jl.solve(scene).floor_reaction_z)
    ks = jnp.linspace(0.5, 2.0, 4)
    sweep = np.asarray(jl.sweep({**scene, "solver": {"method": "cg", "tol": 1e-12}},
                                {"k_oblique": ks}).floor_reaction_z)
    for r in (0, 1):
        got = np.load(tmp_path / f"rank{r}.npz")
        assert int(got["devices"]) == 2 and str(got["status"]) == "converged"
        assert list(got["sweep_status"]) == ["converged"] * 4
        np.testing.assert_allclose(got["solve"], one, rtol=0, atol=1e-10)
        np.testing.assert_allclose(got["sweep"], sweep, rtol=0, atol=1e-10)
