"""Fit benchmark: the issue-26 fit matrix, engines side by side.

{anisotropy, layers with 2 and 3 groups} x {continuum, lattice} forward x {point values,
smoothed, binned (3D: annuli)} x {2D, 3D cubic} x {start near, 10x low, 10x high}, less
the 3D continuum anisotropy cases: that model exists (the transversely isotropic slab of
the hcp lattice, ``continuum.hcp_moduli``), but the matrix's 3D data are cubic lattices,
and ``make_case`` makes its continuum anisotropy data in 2D only; each case fitted by
every engine asked for
(default all four: trf, lm and the optax engines lbfgs, adam), with the data of
``tests/fitting/matrix_data.py`` (independent sparse-lattice or continuum solves, 1 % noise,
seed fixed per case). Recorded per fit: status, steps, wall and CPU time, recovered shape
parameters and their pulls (value - truth)/sigma, chi2/dof, whether it is ``good``; per
engine the medians (steps, wall time of the first fit of a case, which compiles, and of the
warm fits, CPU time) and the status counts; per engine against trf the medians of the
per-fit ratios (steps, warm wall, CPU) and how many fits end at trf's optimum; the machine,
the CPUs the process may use, its nice level, ``os.getloadavg()`` before and after (the
machine may be shared) and the CPU time.

Run: ``nice -n 10 python experiments/bench_fitting.py [--size small|realistic|both]
[--starts near,low,high] [--engines trf,lm,lbfgs,adam]``; writes
``experiments/results/bench_fitting.{json,md}`` (small sizes, with five misspecified cases:
pure noise, a box-shaped curve, lattice data with the continuum forward, the DEM frictional
packing, four layer groups on ``synthetic_layered``; none may be a plain converged,
``good``) and ``bench_fitting_realistic.{json,md}`` (the lattice-forward half at realistic
sizes -- the continuum cases do not depend on the lattice size -- from the starts of
``--realistic-starts``, default 10x low). ``both`` (the default) runs the two in one
process. Never part of the test suite.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "fitting"))
import _bench  # noqa: E402
from test_fit_matrix import make_case, shape, start_params  # noqa: E402

from jaxlattice.fitting import fit  # noqa: E402
from jaxlattice.solvers import clear_caches  # noqa: E402

MODELS = ("anisotropy", "layers2", "layers3")
FORWARDS = ("continuum", "lattice")
KINDS = ("point", "smoothed", "binned")
DIMS = (2, 3)


def cases(starts):
    for i, (model, fwd, kind, dim) in enumerate(itertools.product(MODELS, FORWARDS, KINDS,
                                                                  DIMS)):
        if dim == 3 and model == "anisotropy" and fwd == "continuum":
            continue
        for start in starts:
            yield i, (model, fwd, kind, dim, start)


def misspecified():
    """(name, curves, model): data the models cannot describe, or that determine little."""
    from jaxlattice.fitting import data, load_curves, make_model

    rng = np.random.default_rng(0)
    x = np.linspace(-4.0, 4.0, 9)
    noise = [data.make_curve(x, rng.normal(0.0, 0.01, x.size), h=3**0.5, error=0.01)]
    tiny = {"lattice": {"width": 9, "layers": 2}, "solver": {"method": "linear"}}
    xb = np.linspace(-10.0, 10.0, 41)
    box = [data.make_curve(xb, np.where(np.abs(xb) < 4, 0.125, 0.0)
                           + rng.normal(0, 1e-3, xb.size), h=4.0, error=1e-3, w=1.0)]
    wide = load_curves("synthetic_wide")
    dem = [c.every(3) for c in load_curves("dem/frictional")]
    layered = load_curves("synthetic_layered")
    return [("pure noise, lattice forward", noise,
             make_model("anisotropy", "lattice", scene=tiny, nuisance=("amplitude",))),
            ("box-shaped curve, continuum", box, make_model("anisotropy", "continuum")),
            ("lattice data (K2/K1 2.2), continuum forward", wide,
             make_model("anisotropy", "continuum")),
            ("DEM frictional, continuum anisotropy", dem,
             make_model("anisotropy", "continuum", nuisance=("amplitude",))),
            ("synthetic_layered, 4 groups, continuum", layered,
             make_model("layers", "continuum", n_groups=4))]


def _fit_row(case, eng, curves, m, params0, truth=None):
    """One fit, timed (wall and process CPU), as a row of the tables."""
    t, c = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            r = fit(curves, m, params0, optimizer=eng)
        except Exception as err:  # recorded, not hidden
            return {"case": case, "engine": eng, "status": f"error: {type(err).__name__}",
                    "wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c,
                    "steps": 0, "max_pull": float("nan"), "chi2_dof": float("nan"),
                    "params": "", "values": [], "truth": "", "good": False,
                    "regularisation": "", "p_eff": float("nan"), "notes": 0}
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    if truth is None:
        key = "k_ratio" if m.kind == "anisotropy" else "layer_factors"
        v = np.atleast_1d(np.asarray(r.params[key]))
        pull = float("nan")
    else:
        v, s = shape(r)
        pull = float(np.max(np.abs((v - truth) / s))) if np.all(s > 0) else float("inf")
    return {"case": case, "engine": eng, "status": r.status, "steps": r.steps,
            "wall_s": wall, "cpu_s": cpu, "chi2_dof": r.chi2_dof, "max_pull": pull,
            "params": ", ".join(f"{a:.3g}" for a in v), "values": [float(a) for a in v],
            "truth": "" if truth is None else ", ".join(f"{a:.3g}" for a in truth),
            "regularisation": dict(r.regularisation)["rule"],
            "p_eff": r.effective_parameters, "good": r.good, "notes": len(r.quality)}


def _resumed(size, engines):
    """The fits of an earlier (partial) run of the same size and engines, and its CPU and
    wall time: ``(rows, cpu_s, wall_s)``; nothing when there is none."""
    import json

    path = os.path.join(_bench.RESULTS, ("bench_fitting" if size == "small" else
                                         "bench_fitting_realistic") + ".json")
    try:
        with open(path) as fh:
            old = json.load(fh)
    except (OSError, ValueError):
        return [], 0.0, 0.0
    if old.get("size") != size or old.get("engines") != list(engines):
        return [], 0.0, 0.0
    return old["fits"], float(old["cpu_s"]), float(old["wall_s"])


def run(size, starts, engines, only="", misspecified_too=True, forwards=FORWARDS,
        resume=False):
    load0, cpu0, wall0 = os.getloadavg(), time.process_time(), time.perf_counter()
    rows, cpu_before, wall_before = _resumed(size, engines) if resume else ([], 0.0, 0.0)
    rows = [r for r in rows if (r["case"].startswith("misspec")
            or r["case"].rsplit("-", 1)[-1] in starts)  # the starts asked for
            and not r["status"].startswith("error:")]  # a crashed fit runs again
    done = {(r["case"], r["engine"]) for r in rows}
    cpu0, wall0 = cpu0 - cpu_before, wall0 - wall_before  # the totals include the earlier run
    for name, curves, m in (misspecified() if misspecified_too and not only else ()):
        for eng in engines:
            if (f"misspecified: {name}", eng) in done:
                continue
            rows.append(_fit_row(f"misspecified: {name}", eng, curves, m, None))
            rows[-1]["first"] = True
            print(rows[-1], flush=True)
    seen = {(i, r["engine"]) for i, case in cases(starts) for r in rows
            if r["case"] == "-".join(map(str, case))}
    for i, case in cases(starts):
        model, fwd, kind, dim, start = case
        if fwd not in forwards or only not in "-".join(map(str, case)):
            continue
        if all(("-".join(map(str, case)), eng) in done for eng in engines):
            continue
        curves, m, truth = make_case(model, fwd, kind, dim, seed=1000 + 10 * i, size=size)
        for eng in engines:
            row = _fit_row("-".join(map(str, case)), eng, curves, m,
                           start_params(m, truth, start), truth)
            row["first"] = (i, eng) not in seen  # the first fit of a case compiles
            seen.add((i, eng))
            rows.append(row)
            print(row, flush=True)
        write(rows, starts, engines, load0, cpu0, wall0, size=size)  # partial results
        # each case compiles its own programs: drop them, or a run of hundreds of fits
        # reaches the kernel's limit of memory mappings per process and XLA aborts
        # (jaxlattice.solvers.clear_caches)
        clear_caches(compiled=True)
    write(rows, starts, engines, load0, cpu0, wall0, final=True, size=size)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", default="near,low,high")
    ap.add_argument("--engines", default="trf,lm,lbfgs,adam")
    ap.add_argument("--size", choices=["small", "realistic", "both"], default="both",
                    help="lattice sizes: small = the test suite's (21 wide, 7 and 10 rows; cubic "
                    "9 x 9, 5 and 7 layers), realistic = 41 wide, 14 and 20 rows; cubic 15 x "
                    "15, 8 and 12 layers (the lattice-forward half); both: small, then "
                    "realistic, in one process")
    ap.add_argument("--realistic-starts", default="low",
                    help="the starts of the realistic-size matrix")
    ap.add_argument("--only", default="", help="run only cases whose name contains this")
    ap.add_argument("--resume", action="store_true",
                    help="keep the fits of an earlier (partial) run of the same size and "
                    "engines in experiments/results and run the others; its CPU and wall "
                    "time are added to the totals")
    args = ap.parse_args()
    engines = args.engines.split(",")
    if args.size in ("small", "both"):
        run("small", args.starts.split(","), engines, args.only, resume=args.resume)
    if args.size in ("realistic", "both"):
        run("realistic", args.realistic_starts.split(","), engines, args.only,
            misspecified_too=False, forwards=("lattice",), resume=args.resume)


def _median(values):
    values = [v for v in values if v == v]
    return statistics.median(values) if values else float("nan")


def summarise(rows, engines):
    """Per engine: counts and medians; against trf: medians of the per-fit ratios."""
    matrix = [r for r in rows if not r["case"].startswith("misspec")]
    by = {(r["case"], r["engine"]): r for r in matrix}
    summary = []
    for eng in engines:
        e = [r for r in matrix if r["engine"] == eng]
        ok = [r for r in e if r["status"] == "converged"]
        counts = {s: sum(r["status"] == s for r in e) for s in sorted({r["status"] for r in e})}
        mis = [r for r in rows if r["engine"] == eng and r["case"].startswith("misspec")]
        row = {"engine": eng, "fits": len(e), "converged": len(ok),
               "within_2_sigma": sum(r["max_pull"] < 2 for r in ok),
               "good": sum(bool(r["good"]) for r in e),
               "median_steps": _median([r["steps"] for r in e]),
               "median_first_wall_s": _median([r["wall_s"] for r in e if r.get("first")]),
               "median_warm_wall_s": _median([r["wall_s"] for r in e if not r.get("first")]),
               "median_cpu_s": _median([r["cpu_s"] for r in e]),
               "total_cpu_s": sum(r["cpu_s"] for r in e),
               "misspecified_good": sum(bool(r["good"]) for r in mis),
               "statuses": str(counts)}
        if eng != "trf" and "trf" in engines:
            pairs = [(r, by[(r["case"], "trf")]) for r in e if (r["case"], "trf") in by]
            row["steps_vs_trf"] = _median([r["steps"] / max(t["steps"], 1) for r, t in pairs])
            row["warm_wall_vs_trf"] = _median([r["wall_s"] / t["wall_s"] for r, t in pairs
                                               if not r.get("first") and t["wall_s"] > 0])
            row["cpu_vs_trf"] = _median([r["cpu_s"] / t["cpu_s"] for r, t in pairs
                                         if t["cpu_s"] > 0])
            row["same_optimum_as_trf"] = sum(
                len(r["values"]) == len(t["values"]) > 0 and np.allclose(
                    r["values"], t["values"], rtol=1e-3) for r, t in pairs)
        summary.append(row)
    return summary


def write(rows, starts, engines, load0, cpu0, wall0, final=False, size="small"):
    summary = summarise(rows, engines)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    payload = {"machine": _bench.machine(), "cpus_allowed": affinity, "nice": os.nice(0),
               "size": size, "load_before": load0, "load_after": os.getloadavg(),
               "cpu_s": cpu, "wall_s": wall, "peak_rss_mb": _bench.peak_rss_mb(),
               "starts": starts, "engines": engines, "summary": summary, "fits": rows}
    t1 = _bench.md_table(summary, [
        ("engine", "engine", ""), ("fits", "fits", "d"), ("converged", "converged", "d"),
        ("within_2_sigma", "converged within 2 sigma", "d"), ("good", "good", "d"),
        ("median_steps", "median steps", ".0f"),
        ("median_first_wall_s", "median wall, first fit of a case (s)", ".2f"),
        ("median_warm_wall_s", "median wall, warm (s)", ".2f"),
        ("median_cpu_s", "median CPU (s)", ".2f"), ("total_cpu_s", "CPU, all fits (s)", ".0f"),
        ("statuses", "statuses", "")])
    t_ratio = _bench.md_table([s for s in summary if "steps_vs_trf" in s], [
        ("engine", "engine", ""), ("steps_vs_trf", "steps / trf's (median)", ".2f"),
        ("warm_wall_vs_trf", "warm wall / trf's (median)", ".2f"),
        ("cpu_vs_trf", "CPU / trf's (median)", ".2f"),
        ("same_optimum_as_trf", "fits at trf's optimum (1e-3)", "d")])
    t2 = _bench.md_table(rows, [
        ("case", "case", ""), ("engine", "engine", ""), ("status", "status", ""),
        ("steps", "steps", "d"), ("wall_s", "wall (s)", ".2f"), ("cpu_s", "CPU (s)", ".2f"),
        ("params", "fitted", ""), ("truth", "truth", ""), ("max_pull", "max pull", ".2f"),
        ("chi2_dof", "chi2/dof", ".2f"), ("good", "good (no note)", "")])
    done = "" if final else f" PARTIAL: {len(rows)} fits so far."
    sizes = ("lattices 21 wide, 7 and 10 rows; cubic 9 x 9, 5 and 7 layers" if size == "small"
             else "lattices 41 wide, 14 and 20 rows; cubic 15 x 15, 8 and 12 layers; the "
             "lattice-forward half")
    table = (f"Fit matrix{done} ({size} sizes: {sizes}), starts {', '.join(starts)}, "
             f"engines {', '.join(engines)}. "
             f"CPU {cpu:.0f} s, wall {wall:.0f} s; CPUs allowed {affinity}, nice "
             f"{os.nice(0)}; load average {load0[0]:.1f} before, "
             f"{os.getloadavg()[0]:.1f} after (shared machine; the first fit of a case "
             f"includes the compilation, and the engine that runs first in a case compiles "
             f"the pieces all share: the scan and the verdict's Jacobian -- compare warm "
             f"times).\n\n{t1}\n\nAgainst trf (the same case and start):\n\n{t_ratio}\n\n"
             f"{t2}\n")
    name = "bench_fitting" if size == "small" else "bench_fitting_realistic"
    jp, mp = _bench.write(name, payload, table)
    if final:
        print(table)
        print("wrote", jp, mp)


if __name__ == "__main__":
    main()
