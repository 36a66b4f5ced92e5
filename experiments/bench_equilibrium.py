"""Benchmark of the equilibrium paths against a scipy sparse direct solve.

For 2D 41x15, 41x40, 401x150 and 3D 21x21x5, 41x41x20 (harmonic, linear response, rough
floor, unit load) it times, in one run and on one machine:

* scipy: independent vectorised assembly of K + ``scipy.sparse.linalg.spsolve`` (the
  reference, also used for the errors; where spsolve takes longer than ``SPSOLVE_LIMIT``
  -- SuperLU's fill on the 3D 41x41x20 lattice -- it is cut and the same assembly +
  CHOLMOD is the reference);
* jaxlattice ``linear`` (sparse direct through ``pure_callback``), ``cg`` (matrix-free
  Jacobi-preconditioned CG), ``lbfgs`` (optax) at tol 1e-6 and 1e-8;

reporting compile time, solve time (median of 3; a configuration whose first run takes
longer than ``LONG_RUN`` is timed once, and the table says so), iterations, peak memory (each
configuration in its own subprocess) and the relative error of the floor reactions. It also
measures one energy-and-gradient evaluation per degree of freedom with the stencil (shifted
slices) and with gather/scatter over the bond list.

Run: ``python experiments/bench_equilibrium.py [--quick | --smoke] [--out DIR]``; writes
``DIR/bench_equilibrium.{json,md}`` (default ``experiments/results``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench  # noqa: E402

SIZES = [("2D 41x15", {"kind": "triangular", "width": 41, "layers": 15}),
         ("2D 41x40", {"kind": "triangular", "width": 41, "layers": 40}),
         ("2D 401x150", {"kind": "triangular", "width": 401, "layers": 150}),
         ("3D 21x21x5", {"kind": "cubic", "width": 21, "layers": 5}),
         ("3D 41x41x20", {"kind": "cubic", "width": 41, "layers": 20})]
QUICK = SIZES[:2] + SIZES[3:4]


def scene_of(lattice: dict, method: str, tol: float) -> dict:
    return {"lattice": lattice, "springs": {"law": "harmonic", "linear": True},
            "load": {"force": 1.0}, "solver": {"method": method, "tol": tol,
                                               "max_steps": 200000}}


LONG_RUN = 20.0  # a configuration whose first run takes longer is timed once
SPSOLVE_LIMIT = 200.0  # seconds; beyond it spsolve is cut and CHOLMOD is the reference


def scipy_reference(lattice: dict, repeat: int, solver: str = "spsolve") -> dict:
    """Independent assembly (numpy, vectorised) and spsolve (or CHOLMOD); returns times and
    reactions."""
    import time

    import jaxlattice as jl

    lat = jl.build_model(jl.load_scene(scene_of(lattice, "linear", 1e-8)))[1]

    def assemble_and_solve():
        return _bench.scipy_floor_reactions(lat, solver)

    t0 = time.perf_counter()
    R = assemble_and_solve()
    if time.perf_counter() - t0 > LONG_RUN:
        repeat = 1
    t, ts = _bench.median_time(assemble_and_solve, repeat)
    return {"time": t, "times": ts, "reaction_z": R.tolist()}


def run_one(label: str, lattice: dict, method: str, tol: float, repeat: int,
            backend: str = "optax") -> dict:
    """One configuration (run in a subprocess so that its peak memory is its own)."""
    import jaxlattice as jl
    from jaxlattice.solvers import _direct as sparse

    scene = jl.load_scene(scene_of(lattice, method, tol))
    eq = jl.solve(scene, backend=backend)
    comp = eq.timings["compile"]
    if eq.timings["solve"] > LONG_RUN:
        repeat = 1

    def again():
        sparse.clear_caches()  # time pattern, ordering and factorisation, not cached ones
        return jl.solve(scene, backend=backend)

    t, ts = _bench.median_time(again, repeat)
    return {"size": label, "method": method, "backend": backend, "tol": tol,
            "compile": comp, "time": t, "times": ts, "iterations": int(eq.iterations),
            "evaluations": int(eq.evaluations), "status": eq.status,
            "residual": float(eq.residual), "n_dof": eq.model.n_free,
            "reaction_z": [float(v) for v in eq.floor_reaction_z],
            "peak_rss_mb": _bench.peak_rss_mb()}


def eval_cost(lattice: dict, repeat: int = 20) -> dict:
    """Seconds per energy-and-gradient evaluation per dof: stencil vs gather/scatter."""
    import jax
    import jax.numpy as jnp

    import jaxlattice as jl
    from jaxlattice.energy import _springs as en
    from jaxlattice.network import gather_form, resolve_params

    scene = jl.load_scene(scene_of(lattice, "lbfgs", 1e-8))
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    x = jnp.asarray(jax.random.normal(jax.random.PRNGKey(0), (model.n_free,)))
    out = {}
    for name, m in (("stencil", model), ("gather", gather_form(model))):
        f = jax.jit(jax.value_and_grad(en.energy))
        jax.block_until_ready(f(x, m, theta))
        t, _ = _bench.median_time(lambda f=f, m=m: jax.block_until_ready(f(x, m, theta)),
                                  repeat)
        out[name] = t
        out[f"{name}_per_dof_ns"] = t / model.n_free * 1e9
    out["n_dof"] = model.n_free
    return out


def _subprocess(args: list[str], timeout: float | None = None) -> dict:
    res = subprocess.run([sys.executable, __file__, "--worker", json.dumps(args)],
                         capture_output=True, text=True, check=True, timeout=timeout)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes only")
    p.add_argument("--smoke", action="store_true",
                   help="41x15 only, one run per configuration (tests)")
    p.add_argument("--out", default=_bench.RESULTS, help="output folder")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        kind, *rest = json.loads(a.worker)
        if kind == "scipy":
            print(json.dumps({**scipy_reference(*rest), "peak_rss_mb": _bench.peak_rss_mb()}))
        elif kind == "eval":
            print(json.dumps(eval_cost(*rest)))
        else:
            print(json.dumps(run_one(*rest)))
        return
    import numpy as np
    from tqdm import tqdm

    sizes = SIZES[:1] if a.smoke else (QUICK if a.quick else SIZES)
    configs = [("linear", 1e-10, "optax"), ("cg", 1e-10, "optax"), ("lbfgs", 1e-6, "optax"),
               ("lbfgs", 1e-8, "optax"), ("lbfgs", 1e-9, "optax")]
    if a.smoke:
        configs = [configs[0], configs[2]]
    rows, evals = [], []
    bar = tqdm(total=len(sizes) * (len(configs) + 2), desc="bench_equilibrium")
    for label, lattice in sizes:
        repeat = 1 if a.smoke else 3
        try:
            ref = _subprocess(["scipy", lattice, repeat], timeout=SPSOLVE_LIMIT)
            rows.append({"size": label, "method": "scipy spsolve (assembly incl.)",
                         "tol": None, "compile": 0.0, "time": ref["time"],
                         "runs": len(ref["times"]), "iterations": 1, "rel_error": 0.0,
                         "peak_rss_mb": ref["peak_rss_mb"], "ratio": 1.0})
        except subprocess.TimeoutExpired:
            # SuperLU's fill on a large 3D lattice: cut, and the independent assembly +
            # CHOLMOD becomes the reference of the errors and ratios
            ref = _subprocess(["scipy", lattice, repeat, "cholmod"])
            rows.append({"size": label, "method": "scipy spsolve (assembly incl.)",
                         "status": f"cut at {SPSOLVE_LIMIT:.0f} s", "tol": None})
            rows.append({"size": label, "method": "scipy + CHOLMOD (assembly incl.)",
                         "tol": None, "compile": 0.0, "time": ref["time"],
                         "runs": len(ref["times"]), "iterations": 1, "rel_error": 0.0,
                         "peak_rss_mb": ref["peak_rss_mb"], "ratio": 1.0})
        bar.update()
        Rref = np.asarray(ref["reaction_z"])
        for method, tol, backend in configs:
            r = _subprocess(["run", label, lattice, method, tol, repeat, backend])
            err = float(np.max(np.abs(np.asarray(r["reaction_z"]) - Rref)) / np.max(np.abs(Rref)))
            r.update(rel_error=err, ratio=r["time"] / ref["time"], runs=len(r["times"]))
            r.pop("reaction_z")
            rows.append(r)
            bar.update()
        e = _subprocess(["eval", lattice])
        e["size"] = label
        evals.append(e)
        bar.update()
    bar.close()
    table = _bench.md_table(rows, [
        ("size", "size", ""), ("method", "method", ""), ("tol", "tol", ".0e"),
        ("compile", "compile (s)", ".2f"), ("time", "solve median (s)", ".4f"),
        ("runs", "runs", "d"), ("ratio", "time / reference", ".2f"),
        ("status", "status", ""), ("iterations", "iterations", "d"),
        ("rel_error", "rel. error R_z", ".1e"), ("peak_rss_mb", "peak RSS (MB)", ".0f")])
    table += "\n\nOne energy-and-gradient evaluation (jit, median of 20):\n\n" + _bench.md_table(
        evals, [("size", "size", ""), ("n_dof", "dofs", "d"),
                ("stencil_per_dof_ns", "stencil (ns/dof)", ".1f"),
                ("gather_per_dof_ns", "gather/scatter (ns/dof)", ".1f")])
    for e in evals:
        e["speedup_stencil"] = e["gather"] / e["stencil"]
    payload = {"machine": _bench.machine(), "rows": rows, "eval_cost": evals}
    jp, mp = _bench.write("bench_equilibrium", payload, table, a.out)
    print(table)
    print(f"wrote {jp} and {mp}")


if __name__ == "__main__":
    main()
