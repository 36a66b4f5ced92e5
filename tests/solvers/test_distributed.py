"""Several processes, for real: two local processes with JAX's distributed runtime over the
loopback (experiments/two_processes.py, launched as docs/scale.md shows) solve one lattice
and a sweep over the devices of both; each holds the whole answer, equal to one process's
to 1e-10."""

import os
import re
import socket
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "experiments", "two_processes.py")


def _free_port() -> int:
    """A free port on the loopback; skips the test (with the reason) where this machine
    cannot bind the loopback at all, the one thing that makes the test impossible here."""
    try:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]
    except OSError as e:  # pragma: no cover - a sandbox without a loopback
        pytest.skip(f"cannot bind the loopback (127.0.0.1) for jax.distributed: {e}")


def _run_two(out_dir) -> list:
    """The two launch lines of docs/scale.md (a free port), one CPU device per process
    (JAX's default: a device count forced by the caller's XLA_FLAGS is dropped, the rest of
    its flags kept); ``[(returncode, output)]`` of both processes."""
    port = _free_port()
    flags = re.sub(r"--xla_force_host_platform_device_count=\S+", "",
                   os.environ.get("XLA_FLAGS", ""))
    env = {**os.environ, "XLA_FLAGS": " ".join(flags.split())}
    cmd = lambda r: [sys.executable, SCRIPT, "--rank", str(r), "--processes", "2", "--port",
                     str(port), "--out", str(out_dir)]
    procs = [subprocess.Popen(cmd(r), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for r in (0, 1)]
    try:
        outs = [p.communicate(timeout=240)[0] for p in procs]
    finally:
        for p in procs:
            p.kill()
    return [(p.returncode, out) for p, out in zip(procs, outs, strict=True)]


def test_two_processes_give_one_processs_answers(tmp_path):
    runs = _run_two(tmp_path)
    if any(rc != 0 and "address already in use" in out.lower() for rc, out in runs):
        runs = _run_two(tmp_path)  # the free port was taken in between: once more
    for rc, out in runs:
        assert rc == 0, out[-3000:]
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
