"""One jaxlattice solve and one sweep over the devices of several processes (JAX's
distributed runtime), the way a CPU cluster or several GPU hosts run it. Every process runs
this same script; each writes the answers it holds to ``OUT/rank<r>.npz``.

Launch (two processes on this machine, over the loopback; on two hosts use the first
host's address and start one process on each)::

    python experiments/two_processes.py --rank 0 --processes 2 --port 29517 --out DIR &
    python experiments/two_processes.py --rank 1 --processes 2 --port 29517 --out DIR

``tests/solvers/test_distributed.py`` runs exactly these lines and compares the answers of
both processes with one process's.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rank", type=int, required=True)
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--host", default="127.0.0.1", help="the coordinator (process 0's host)")
    p.add_argument("--port", type=int, default=29517)
    p.add_argument("--out", required=True)
    p.add_argument("--width", type=int, default=41)
    p.add_argument("--layers", type=int, default=16)
    p.add_argument("--repeat", type=int, default=0,
                   help="timed solves after the first (compiling) one; their median is saved")
    p.add_argument("--tol", type=float, default=1e-12)
    a = p.parse_args()

    import jax

    # CPU processes exchange their collectives through gloo (GPUs use NCCL by themselves)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=f"{a.host}:{a.port}",
                               num_processes=a.processes, process_id=a.rank)
    import jax.numpy as jnp
    import numpy as np

    import jaxlattice as jl

    scene = {"lattice": {"width": a.width, "layers": a.layers},
             "solver": {"method": "cg", "precondition": "multigrid", "tol": a.tol}}
    t0 = time.perf_counter()
    eq = jl.solve(scene, devices=jax.devices())
    t1 = time.perf_counter()
    times = [jl.solve(scene, devices=jax.devices()).timings["solve"] for _ in range(a.repeat)]
    ks = jnp.linspace(0.5, 2.0, 2 * a.processes)
    eqs = jl.sweep({**scene, "solver": {"method": "cg", "tol": 1e-12}}, {"k_oblique": ks},
                   devices=jax.devices())
    t2 = time.perf_counter()
    os.makedirs(a.out, exist_ok=True)
    np.savez(os.path.join(a.out, f"rank{a.rank}.npz"),
             solve=np.asarray(eq.floor_reaction_z), status=str(eq.status),
             sweep=np.asarray(eqs.floor_reaction_z), sweep_status=np.asarray(eqs.status, str),
             devices=len(jax.devices()), solve_s=t1 - t0, sweep_s=t2 - t1,
             compile_s=eq.timings["compile"], iterations=int(eq.iterations),
             median_s=float(np.median(times)) if times else float("nan"))
    jax.distributed.shutdown()


if __name__ == "__main__":
    main()
