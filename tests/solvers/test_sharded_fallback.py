"""auto's choice for a nonlinear network with full springs (L-BFGS with the host's
factorised stiffness as H0) cannot be split over devices: jl.solve and jl.sweep with
devices= fall back to the pure-JAX L-BFGS and give the single-device answer (subprocess with
2 forced host devices)."""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import json, os
    import jax.numpy as jnp, numpy as np
    import jaxlattice as jl
    sc = jl.load_scene({"lattice": {"kind": "random", "width": 9, "layers": 5, "seed": 2},
                        "springs": {"linear": False}, "load": {"force": 1e-3}})
    auto = type(jl.solver_for(sc).precondition).__name__
    one = jl.solve(sc)
    two = jl.solve(sc, devices="all")
    sw = jl.sweep(sc, {"k_bond": jnp.ones((2,) + one.bond_force.shape)}, devices="all")
    print(json.dumps({"auto": auto, "status": [one.status, two.status] + list(sw.status),
                      "pre": repr(two.solver.precondition),
                      "d_solve": float(np.max(np.abs(one.floor_reaction_z
                                                     - two.floor_reaction_z))),
                      "d_sweep": float(np.max(np.abs(sw.floor_reaction_z
                                                     - one.floor_reaction_z)))}))
""")


def test_auto_factor_falls_back_to_pure_jax_lbfgs_over_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2")
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["auto"] == "Factor"  # the branch under test
    assert r["pre"] == "None"
    assert r["status"] == ["converged"] * 4
    assert r["d_solve"] < 1e-9 and r["d_sweep"] < 1e-9
