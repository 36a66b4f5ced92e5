"""Per-call cost on a small lattice, side by side with LAMMPS ``minimize cg`` in one run.

The paper's lattice (2D triangular 41 x 15) with full (nonlinear) harmonic springs at load
F = 1e-3, rough floor: the time of one warm ``jl.solve(scene)`` as a user calls it (the
compile excluded: it is paid once per process and scene; everything else included: the
parameters' checks, the executable, the host solves, the result's checks), for

* ``auto`` (what :func:`jaxlattice.solver_for` picks: L-BFGS with the factorised linear
  stiffness as H0 since issue 29; plain L-BFGS before),
* L-BFGS without H0 (``precondition = "none"``: what ``auto`` gave before),

at a ladder of tolerances, against LAMMPS ``minimize cg`` (``bond_style harmonic``, the same
lattice and load: ``speed_accuracy.lammps_minimizer``; its time is the ``minimize`` command
alone, a fresh instance per run with its set-up excluded, in a process of its own: a JAX
thread pool beside it slows it several times) at a ladder of force tolerances.
Each configuration's error is the floor profile's (reactions smeared with w = 1 d, at the
floor particles) against an independent full-spring reference (numpy assembly, CHOLMOD or
SuperLU, modified Newton to a residual < 1e-13: ``speed_accuracy.worker_reference``). The
library and LAMMPS runs alternate within each round, so both see the same load. The
comparison is at equal floor error: each solver's time to reach ``--target`` (log-log
interpolation between its ladder's bracketing points), and the ratio LAMMPS / library.
The library's rows also record ``compile`` (the first call's, s) and the solver chosen.

Run: ``python experiments/bench_per_call.py [--rounds 5] [--target 1e-6]``; writes
``experiments/results/bench_per_call.{json,md}``. CPU: ~1 min.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402
import speed_accuracy as sa  # noqa: E402

LATTICE = {"kind": "triangular", "width": 41, "layers": 15}
LIB = {"auto": None, "lbfgs (no H0)": "none"}
LIB_TOLS = [1e-4, 1e-6, 1e-8]
LAMMPS_TOLS = [1e-5, 1e-6, 1e-7, 3e-8, 1e-8]


def _reference(tmp: str) -> str:
    path = os.path.join(tmp, "ref.npz")
    sa._SINK = []
    sa.worker_reference("2D 41x15", LATTICE, path, 1, 1.0)
    sa._SINK = None
    return path


def _lib_runner(precondition, tol: float):
    """``run() -> (seconds, reactions per unit load)`` of a warm ``jl.solve`` and the solver."""
    import numpy as np

    import jaxlattice as jl

    solver = ({"tol": tol, "method": "auto"} if precondition is None else
              {"tol": tol, "method": "lbfgs", "precondition": precondition})
    scene = jl.load_scene(sa.scene_dict(LATTICE, solver, full=True))
    eq = jl.solve(scene)  # compiles
    assert eq.status == "converged", eq.message

    def run():
        t = time.perf_counter()
        e = jl.solve(scene)
        R = np.asarray(e.floor_reaction_z)
        return time.perf_counter() - t, R / sa.FULL_LOAD, e

    return run, eq


def lammps_round(ref_path: str, tols, calls: int) -> list[dict]:
    """One round of LAMMPS runs (``calls`` fresh instances per tolerance), in a process of
    its own (``--lammps-worker``): no JAX thread pool beside it."""
    import numpy as np

    import jaxlattice as jl

    prof = sa.Profile(ref_path)
    lat = jl.build_model(jl.load_scene(sa.scene_dict(LATTICE, full=True)))[1]
    once = sa.lammps_minimizer(sa._lammps_module(), lat, sa.FULL_LOAD, "41x15")
    out = []
    for tol in tols:
        times = []
        for _ in range(calls):
            _setup, t, fmax, it, R = once(tol)
            times.append(t)
        out.append({"tol": tol, "times": times, "iterations": it,
                    "status": "converged" if fmax <= tol else "stalled",
                    "error": prof.error(np.asarray(R), "full")})
    return out


def lib_round(ref_path: str, calls: int) -> list[dict]:
    """One round of library runs in a process of its own: every configuration compiled,
    then ``calls`` warm calls of each."""
    import numpy as np

    prof = sa.Profile(ref_path)
    out = []
    for name, pre in LIB.items():
        for tol in LIB_TOLS:
            run, eq = _lib_runner(pre, tol)
            times = []
            for _ in range(calls):
                t, R, e = run()
                times.append(t)
            out.append({"solver": name, "peer": False, "tol": tol, "times": times,
                        "compile": eq.timing[0][1], "chosen": repr(eq.solver),
                        "iterations": int(e.iterations), "status": e.status,
                        "error": prof.error(np.asarray(R), "full")})
    return out


def _subprocess(flag: str, ref_path: str, calls: int) -> list[dict]:
    import json
    import subprocess

    cmd = [sys.executable, os.path.abspath(__file__), flag, ref_path, "--calls", str(calls)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=900)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(rounds: int, calls: int, ref_path: str) -> list[dict]:
    """``rounds`` rounds, each the library's configurations in a fresh process and then
    LAMMPS's in another (``calls`` calls of each configuration a round). Warm calls of
    one process vary by up to 2x from process to process on this shared machine (its
    medians are kept per process: ``process_medians``)."""
    rows: dict = {}
    for _ in range(rounds):
        got = _subprocess("--lib-worker", ref_path, calls)
        got += [{"solver": "LAMMPS minimize cg", "peer": True, **r}
                for r in _subprocess("--lammps-worker", ref_path, calls)]
        for r in got:
            row = rows.setdefault((r["solver"], r["tol"]), {**r, "times": [],
                                                            "process_medians": []})
            row["times"] += r["times"]
            row["process_medians"].append(statistics.median(r["times"]))
    out = list(rows.values())
    for row in out:
        row["time"] = statistics.median(row["times"])
    return out


def analyse(rows: list[dict], target: float) -> list[dict]:
    out = []
    for name in [*LIB, "LAMMPS minimize cg"]:
        mine = [r for r in rows if r["solver"] == name]
        first_ok, t = sa.interpolated_time(mine, target)
        out.append({"solver": name, "time_at_target": t, "first_ok": first_ok})
    peer = out[-1]["time_at_target"]
    for r in out:
        r["lammps_over_this"] = (peer / r["time_at_target"] if peer and r["time_at_target"]
                                 else None)
    return out


def table(rows, summary, target) -> str:
    cols = [("solver", "solver", ""), ("tol", "tol", ".0e"), ("ms", "median time (ms)", ".3f"),
            ("spread", "process medians (ms)", ""), ("iterations", "iter.", ""),
            ("status", "status", ""), ("error", "floor error", ".1e")]
    body = _bench.md_table([{**r, "ms": 1e3 * r["time"], "spread": ", ".join(
        f"{1e3 * t:.2f}" for t in r["process_medians"])} for r in rows], cols)
    sc = [("solver", "solver", ""), ("ms", f"time to floor error {target:.0e} (ms)", ".3f"),
          ("lammps_over_this", "LAMMPS / this", ".2f")]
    summ = _bench.md_table([{**r, "ms": None if r["time_at_target"] is None
                             else 1e3 * r["time_at_target"]} for r in summary], sc)
    return body + "\n\n## At equal floor error\n\n" + summ


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--target", type=float, default=sa.TARGET)
    ap.add_argument("--calls", type=int, default=7, help="calls per configuration a round")
    ap.add_argument("--out", default=_bench.RESULTS)
    ap.add_argument("--lammps-worker", metavar="REF", help=argparse.SUPPRESS)
    ap.add_argument("--lib-worker", metavar="REF", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    if a.lammps_worker:
        import json

        print(json.dumps(lammps_round(a.lammps_worker, LAMMPS_TOLS, a.calls)))
        return
    if a.lib_worker:
        import json

        print(json.dumps(lib_round(a.lib_worker, a.calls)))
        return
    import resource

    load0 = os.getloadavg()
    cpu = lambda: (time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
                   + resource.getrusage(resource.RUSAGE_CHILDREN).ru_stime)
    cpu0 = cpu()
    with tempfile.TemporaryDirectory() as tmp:
        rows = measure(a.rounds, a.calls, _reference(tmp))
    summary = analyse(rows, a.target)
    payload = {"machine": _bench.machine(), "load_start": load0, "load_end": os.getloadavg(),
               "cpu_s": cpu() - cpu0, "lattice": LATTICE,
               "load_F": sa.FULL_LOAD, "target": a.target, "rows": rows, "summary": summary}
    head = (f"Load average (1 min) at the start {load0[0]:.2f}, at the end "
            f"{payload['load_end'][0]:.2f}. CPU of this run (its processes) "
            f"{payload['cpu_s']:.0f} s."
            f" 2D triangular 41x15, full springs, F = {sa.FULL_LOAD}; median of "
            f"{a.calls * a.rounds} warm calls in {a.rounds} fresh processes (library: a whole "
            f"`jl.solve`, compile excluded; LAMMPS: the `minimize` command), library and "
            f"LAMMPS processes alternating by rounds; 'process medians' = the median of each "
            f"process (the spread between processes of this shared machine).\n\n")
    _bench.write("bench_per_call", payload, head + table(rows, summary, a.target), a.out)


if __name__ == "__main__":
    main()
