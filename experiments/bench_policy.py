"""What ``auto`` should pick for repeated solves: the direct factorisation against CG with
the multigrid preconditioner, inside a jitted differentiable ``jl.equilibrium`` whose spring
constants change from call to call (as in a fit or a sweep: every call factorises anew),
on linear triangular and cubic lattices of growing size. Per size: the first call
(compile and solve), the median warm call, and their ratio; the crossover is where the
multigrid's warm call becomes the faster one.

Run: ``python experiments/bench_policy.py [--repeat 7] [--out DIR]``; writes
``DIR/bench_policy.{json,md}``. Each configuration runs in a fresh process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402

SIZES = {"triangular": [(41, 15), (101, 40), (201, 80), (401, 150)],
         "cubic": [(9, 6), (15, 10), (21, 10), (31, 15)]}

WORKER = r"""
import json, sys, time, statistics
import jax, jax.numpy as jnp, jaxlattice as jl
kind, w, L = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
method, repeat = sys.argv[4], int(sys.argv[5])
scene = jl.load_scene({"lattice": {"kind": kind, "width": w, "layers": L}})
solver = (jl.Direct() if method == "direct" else
          jl.CG(tol=1e-8, precondition=jl.Multigrid()))
key = "k_oblique" if kind == "triangular" else "k_diagonal"
f = jax.jit(lambda k: jl.equilibrium(scene, {key: k}, solver=solver).floor_reaction_z)
t0 = time.perf_counter()
jax.block_until_ready(f(1.0))
first = time.perf_counter() - t0
times = []
for i in range(repeat):
    t0 = time.perf_counter()
    jax.block_until_ready(f(1.0 + 0.05 * (i + 1)))   # new constants: a new factorisation
    times.append(time.perf_counter() - t0)
print(json.dumps({"first": first, "warm": statistics.median(times), "times": times,
                  "dofs": int(scene.n_dof)}))
"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--kinds", nargs="+", default=list(SIZES))
    p.add_argument("--out", default=_bench.RESULTS)
    a = p.parse_args(argv)
    from tqdm.auto import tqdm

    rows = []
    jobs = [(k, w, L) for k in a.kinds for w, L in SIZES[k]]
    for kind, w, L in tqdm(jobs, desc="sizes"):
        got = {}
        for method in ("direct", "multigrid"):
            res = subprocess.run([sys.executable, "-c", WORKER, kind, str(w), str(L), method,
                                  str(a.repeat)], capture_output=True, text=True, check=True)
            got[method] = json.loads(res.stdout.strip().splitlines()[-1])
        d, m = got["direct"], got["multigrid"]
        rows.append({"lattice": f"{kind} {w}x{L}" if kind == "triangular"
                     else f"{kind} {w}x{w}x{L}", "dofs": d["dofs"],
                     "direct_first": d["first"], "direct_warm": d["warm"],
                     "mg_first": m["first"], "mg_warm": m["warm"],
                     "warm_ratio": m["warm"] / d["warm"]})
    result = {"machine": _bench.machine(), "repeat": a.repeat, "rows": rows}
    md = ("Repeated solves inside a jitted jl.equilibrium with new spring constants each call "
          f"(median of {a.repeat} warm calls; first call = compile + solve; a fresh process "
          "per configuration). warm ratio = multigrid CG / direct (below 1: multigrid is "
          "faster for repeated use).\n\n"
          + _bench.md_table(rows, [("lattice", "lattice", ""), ("dofs", "unknowns", ""),
                                   ("direct_first", "direct first (s)", ".3g"),
                                   ("direct_warm", "direct warm (s)", ".3g"),
                                   ("mg_first", "multigrid CG first (s)", ".3g"),
                                   ("mg_warm", "multigrid CG warm (s)", ".3g"),
                                   ("warm_ratio", "warm ratio", ".2f")]))
    _bench.write("bench_policy", result, md, a.out)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
