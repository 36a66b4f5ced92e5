"""Fit benchmark: the issue-26 fit matrix, engines side by side.

{anisotropy, layers with 2 and 3 groups} x {continuum, lattice} forward x {point values,
smoothed, binned (3D: annuli)} x {2D, 3D cubic} x {start near, 10x low, 10x high}, less
the 3D continuum anisotropy cases: that model exists (the transversely isotropic slab of
the hcp lattice, ``continuum.hcp_moduli``), but the matrix's 3D data are cubic lattices,
and ``make_case`` makes its continuum anisotropy data in 2D only; each case fitted by
every engine asked for
(default trf and lm), with the data of ``tests/fitting/matrix_data.py`` (independent
sparse-lattice or continuum solves, 1 % noise, seed fixed per case). Recorded per fit:
status, steps, wall time, recovered shape parameters and their pulls (value - truth)/sigma,
chi2/dof; per engine the medians and the status counts; the machine and
``os.getloadavg()`` before and after (the machine may be shared), and the CPU time.

Run: ``python experiments/bench_fitting.py [--starts low,high] [--engines trf,lm]``;
writes ``experiments/results/bench_fitting.{json,md}``. Also five misspecified cases (pure
noise, a box-shaped curve, lattice data with the continuum forward, the DEM frictional
packing, four layer groups on ``synthetic_layered``): none may be a plain converged
(``good``). Never part of the test suite.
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", default="near,low,high")
    ap.add_argument("--engines", default="trf,lm")
    ap.add_argument("--size", choices=["small", "realistic"], default="small",
                    help="lattice sizes: small = the test suite's (21 wide, 7 and 10 rows; cubic "
                    "9 x 9, 5 and 7 layers), realistic = 41 wide, 14 and 20 rows; cubic 15 x "
                    "15, 8 and 12 layers")
    ap.add_argument("--only", default="", help="run only cases whose name contains this")
    ap.add_argument("--misspecified-only", action="store_true",
                    help="only the misspecified cases (appended to the existing results)")
    args = ap.parse_args()
    starts, engines = args.starts.split(","), args.engines.split(",")
    load0, cpu0, wall0 = os.getloadavg(), time.process_time(), time.perf_counter()
    rows = []
    for name, curves, m in (misspecified() if args.size == "small" and not args.only else ()):
        for eng in engines:
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = fit(curves, m, optimizer=eng)
            key = "k_ratio" if m.kind == "anisotropy" else "layer_factors"
            v = np.atleast_1d(np.asarray(r.params[key]))
            rows.append({"case": f"misspecified: {name}", "engine": eng, "status": r.status,
                         "steps": r.steps, "wall_s": time.perf_counter() - t,
                         "chi2_dof": r.chi2_dof, "max_pull": float("nan"),
                         "params": ", ".join(f"{a:.3g}" for a in v), "truth": "",
                         "regularisation": dict(r.regularisation)["rule"],
                         "p_eff": r.effective_parameters, "good": r.good,
                         "notes": len(r.quality)})
            print(rows[-1], flush=True)
    if args.misspecified_only:
        import json

        with open(os.path.join(_bench.RESULTS, "bench_fitting.json")) as fh:
            old = json.load(fh)
        rows = [r for r in old["fits"] if not r["case"].startswith("misspecified")] + rows
        starts = old["starts"]
        write(rows, starts, engines, load0, cpu0, wall0, final=True)
        return
    for i, case in cases(starts):
        model, fwd, kind, dim, start = case
        if args.only not in "-".join(map(str, case)):
            continue
        curves, m, truth = make_case(model, fwd, kind, dim, seed=1000 + 10 * i, size=args.size)
        for eng in engines:
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    r = fit(curves, m, start_params(m, truth, start), optimizer=eng)
                except Exception as err:  # recorded, not hidden
                    rows.append({"case": "-".join(map(str, case)), "engine": eng,
                                 "status": f"error: {type(err).__name__}", "wall_s": 0.0,
                                 "steps": 0, "max_pull": float("nan"), "chi2_dof":
                                     float("nan"), "params": "", "good": False})
                    continue
            wall = time.perf_counter() - t
            v, s = shape(r)
            pull = float(np.max(np.abs((v - truth) / s))) if np.all(s > 0) else float("inf")
            rows.append({"case": "-".join(map(str, case)), "engine": eng, "status": r.status,
                         "steps": r.steps, "wall_s": wall, "chi2_dof": r.chi2_dof,
                         "max_pull": pull, "params": ", ".join(f"{a:.3g}" for a in v),
                         "truth": ", ".join(f"{a:.3g}" for a in truth),
                         "regularisation": dict(r.regularisation)["rule"],
                         "p_eff": r.effective_parameters, "good": r.good})
            print(rows[-1], flush=True)
        write(rows, starts, engines, load0, cpu0, wall0, size=args.size)  # partial results
    write(rows, starts, engines, load0, cpu0, wall0, final=True, size=args.size)


def write(rows, starts, engines, load0, cpu0, wall0, final=False, size="small"):
    summary = []
    for eng in engines:
        e = [r for r in rows if r["engine"] == eng and not r["case"].startswith("misspec")]
        ok = [r for r in e if r["status"] == "converged"]
        counts = {s: sum(r["status"] == s for r in e) for s in sorted({r["status"] for r in e})}
        summary.append({"engine": eng, "fits": len(e), "converged": len(ok),
                        "within_2_sigma": sum(r["max_pull"] < 2 for r in ok),
                        "median_steps": statistics.median([r["steps"] for r in e]) if e else 0,
                        "median_wall_s": statistics.median([r["wall_s"] for r in e]) if e
                        else 0.0, "statuses": str(counts)})
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    payload = {"machine": _bench.machine(), "size": size, "load_before": load0,
               "load_after": os.getloadavg(), "cpu_s": cpu, "wall_s": wall,
               "peak_rss_mb": _bench.peak_rss_mb(), "starts": starts, "engines": engines,
               "summary": summary, "fits": rows}
    t1 = _bench.md_table(summary, [
        ("engine", "engine", ""), ("fits", "fits", "d"), ("converged", "converged", "d"),
        ("within_2_sigma", "converged within 2 sigma", "d"),
        ("median_steps", "median steps", ".0f"), ("median_wall_s", "median wall (s)", ".2f"),
        ("statuses", "statuses", "")])
    t2 = _bench.md_table(rows, [
        ("case", "case", ""), ("engine", "engine", ""), ("status", "status", ""),
        ("steps", "steps", "d"), ("wall_s", "wall (s)", ".2f"), ("params", "fitted", ""),
        ("truth", "truth", ""), ("max_pull", "max pull", ".2f"),
        ("chi2_dof", "chi2/dof", ".2f"), ("good", "good (no note)", "")])
    done = "" if final else f" PARTIAL: {len(rows)} fits so far."
    sizes = ("lattices 21 wide, 7 and 10 rows; cubic 9 x 9, 5 and 7 layers" if size == "small"
             else "lattices 41 wide, 14 and 20 rows; cubic 15 x 15, 8 and 12 layers")
    table = (f"Fit matrix{done} ({size} sizes: {sizes}), starts {', '.join(starts)}, "
             f"engines {', '.join(engines)}. "
             f"CPU {cpu:.0f} s, wall {wall:.0f} s; load average {load0[0]:.1f} before, "
             f"{os.getloadavg()[0]:.1f} after (shared machine; wall times include "
             f"compilation).\n\n{t1}\n\n{t2}\n")
    name = "bench_fitting" if size == "small" else "bench_fitting_realistic"
    jp, mp = _bench.write(name, payload, table)
    if final:
        print(table)
        print("wrote", jp, mp)


if __name__ == "__main__":
    main()
