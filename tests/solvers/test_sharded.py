"""One lattice split over several devices (``jl.solve(scene, devices=...)``): the same
answer as one device, on 4 CPU host devices forced in a fresh subprocess (the device count
is fixed when JAX starts)."""

import json
import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, os
os.environ["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=4 "
                           + os.environ.get("XLA_FLAGS", ""))
import jax, numpy as np, jaxlattice as jl
assert len(jax.devices()) == 4
out = {}
cases = {
    "2d cg": ({"lattice": {"width": 41, "layers": 16}}, {"method": "cg", "tol": 1e-12}),
    "2d lbfgs full": ({"lattice": {"width": 32, "layers": 8}, "springs": {"linear": False},
                      "load": {"force": 1e-3}}, {"method": "lbfgs", "tol": 1e-10}),
    "3d cg multigrid": ({"lattice": {"kind": "cubic", "width": 16, "layers": 8}},
                        {"method": "cg", "precondition": "multigrid", "tol": 1e-12}),
    "2d cg multigrid": ({"lattice": {"width": 41, "layers": 16}},
                        {"method": "cg", "precondition": "multigrid", "tol": 1e-12}),
    "2d lbfgs multigrid full": ({"lattice": {"width": 32, "layers": 8},
                                 "springs": {"linear": False}, "load": {"force": 1e-3}},
                                {"method": "lbfgs", "precondition": "multigrid", "tol": 1e-10}),
}
for name, (scene, solver) in cases.items():
    one = jl.solve(scene, **solver)
    res = {}
    # two devices on the plain paths; the multigrid ones (a compile each, ~10 s) on four
    for n in ((2, 4) if "multigrid" not in name else (4,)):
        many = jl.solve(scene, devices=jax.devices()[:n], **solver)
        res[n] = [many.status, float(np.max(np.abs(np.asarray(many.floor_reaction_z)
                                                   - np.asarray(one.floor_reaction_z))))]
    out[name] = {"status": one.status, "many": res}
# auto on a linear scene: the host's direct solve is replaced by CG; the answer is the same
ref = jl.solve({"lattice": {"width": 21, "layers": 8}})
auto = jl.solve({"lattice": {"width": 21, "layers": 8}}, devices="all", tol=1e-12)
out["auto"] = [type(auto.solver).__name__, type(auto.solver.precondition).__name__,
               auto.status,
               float(np.max(np.abs(np.asarray(auto.floor_reaction_z)
                                   - np.asarray(ref.floor_reaction_z))))]
try:
    jl.solve({"lattice": {"width": 21, "layers": 8}}, devices="all", method="linear")
    out["refused"] = ""
except ValueError as err:
    out["refused"] = str(err)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def sharded():
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_sharded_solves_equal_one_device_and_auto_becomes_pure_jax(sharded):
    """One test (one subprocess): parametrised tests of a module-scoped fixture would start
    the subprocess once per pytest-xdist worker."""
    for case in ("2d cg", "2d lbfgs full", "3d cg multigrid", "2d cg multigrid",
                 "2d lbfgs multigrid full"):
        r = sharded[case]
        assert r["status"] == "converged", case
        assert set(r["many"]) == ({"4"} if "multigrid" in case else {"2", "4"}), case
        for n in r["many"]:
            status, diff = r["many"][n]
            assert status == "converged", (case, n)
            assert diff < 1e-10, (case, n, diff)
    # auto on a linear scene: CG (multigrid-preconditioned on the triangular lattice)
    # instead of the host's direct solve, and the host solve asked for explicitly is refused
    name, pre, status, diff = sharded["auto"]
    assert name == "CG" and pre == "Multigrid" and status == "converged" and diff < 1e-10
    assert "cannot be split over devices" in sharded["refused"]
