"""Two versions of the library side by side in one run: the same scenes solved by each, in
alternating fresh subprocesses, compared for their numbers (floor reactions) and their
solve times (median of interleaved runs).

Used to check that a restructuring changes no result and costs no speed: run it with the
path of a checkout of the earlier commit (``git worktree add /tmp/old <commit>``)::

    python experiments/compare_commits.py --old /tmp/old [--repeat 9] [--out DIR]

Each configuration runs in ``--rounds`` subprocesses per version (each compiles once, then
times ``--repeat`` solves, the factorisation caches cleared before each so that a direct
solve is timed cold); the versions alternate process by process (old, new, old, new, ...),
so drift of a shared machine's load hits both. Writes ``DIR/compare_commits.{json,md}``
(default ``experiments/results``): per configuration the median and the minimum solve time
of each version over all rounds, their ratios (new / old; the minimum is the least
disturbed by other load), the largest difference of the floor reactions, the machine and
its load average.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402

NEW = os.path.dirname(HERE)

# (name, scene); scenes use only keys both versions accept
CONFIGS = [
    ("paper 41x15 linear (auto)", {"lattice": {"width": 41, "layers": 15}}),
    ("paper 41x15 lbfgs 1e-8", {"lattice": {"width": 41, "layers": 15},
                                "solver": {"method": "lbfgs", "tol": 1e-8}}),
    ("paper 41x15 cg 1e-8", {"lattice": {"width": 41, "layers": 15},
                             "solver": {"method": "cg", "tol": 1e-8}}),
    ("paper 41x15 full springs lbfgs factor", {
        "lattice": {"width": 41, "layers": 15}, "springs": {"linear": False},
        "load": {"force": 1e-3}, "solver": {"method": "lbfgs", "precondition": "factor",
                                            "tol": 1e-8}}),
    ("paper 41x15 full springs lbfgs", {
        "lattice": {"width": 41, "layers": 15}, "springs": {"linear": False},
        "load": {"force": 1e-3}, "solver": {"method": "lbfgs", "tol": 1e-8}}),
    ("one-sided 41x15 lbfgs", {"lattice": {"width": 41, "layers": 15},
                               "springs": {"law": "one-sided", "linear": True},
                               "solver": {"method": "lbfgs", "tol": 1e-8}}),
    ("2D 201x60 linear", {"lattice": {"width": 201, "layers": 60},
                          "solver": {"method": "linear"}}),
    ("3D 21x21x10 cg multigrid", {"lattice": {"kind": "cubic", "width": 21, "layers": 10},
                                  "solver": {"method": "cg", "precondition": "multigrid",
                                             "tol": 1e-8}}),
    ("3D 21x21x10 linear", {"lattice": {"kind": "cubic", "width": 21, "layers": 10},
                            "solver": {"method": "linear"}}),
]

WORKER = r"""
import json, sys, time, statistics, warnings
warnings.simplefilter("ignore")
import numpy as np
import jaxlattice as jl
try:
    from jaxlattice.solvers import clear_caches
except ImportError:
    from jaxlattice.sparse import clear_caches
scene, repeat = json.loads(sys.argv[1]), int(sys.argv[2])
eq = jl.solve(scene)
times = []
for _ in range(repeat):
    clear_caches(patterns=False)
    times.append(jl.solve(scene).timings["solve"])
print(json.dumps({"status": eq.status, "iterations": int(eq.iterations),
                  "R": np.asarray(eq.floor_reaction_z, float).tolist(),
                  "compile": eq.timings["compile"], "median": statistics.median(times),
                  "times": times}))
"""


def run(tree: str, scene: dict, repeat: int) -> dict:
    env = {**os.environ, "PYTHONPATH": tree, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", WORKER, json.dumps(scene), str(repeat)],
                         env=env, capture_output=True, text=True, check=True, cwd=tree)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--old", required=True, help="checkout of the earlier commit")
    p.add_argument("--repeat", type=int, default=9, help="timed solves per process")
    p.add_argument("--rounds", type=int, default=3,
                   help="processes per version and configuration, alternating")
    p.add_argument("--out", default=_bench.RESULTS)
    p.add_argument("--only", nargs="*", help="substrings of configuration names to run")
    args = p.parse_args(argv)
    import numpy as np
    from tqdm.auto import tqdm

    rows = []
    configs = [c for c in CONFIGS if not args.only or any(s in c[0] for s in args.only)]
    for name, scene in tqdm(configs, desc="configurations"):
        runs = {"old": [], "new": []}
        for _ in range(args.rounds):
            runs["old"].append(run(os.path.abspath(args.old), scene, args.repeat))
            runs["new"].append(run(NEW, scene, args.repeat))
        times = {v: [t for r in rs for t in r["times"]] for v, rs in runs.items()}
        old, new = runs["old"][0], runs["new"][0]
        med = {v: float(np.median(ts)) for v, ts in times.items()}
        low = {v: float(np.min(ts)) for v, ts in times.items()}
        rows.append({"config": name, "old": med["old"], "new": med["new"],
                     "ratio": med["new"] / med["old"], "old_min": low["old"],
                     "new_min": low["new"], "ratio_min": low["new"] / low["old"],
                     "compile_old": old["compile"], "compile_new": new["compile"],
                     "status": [old["status"], new["status"]],
                     "iterations": [old["iterations"], new["iterations"]],
                     "max_dR": max(float(np.max(np.abs(np.subtract(o["R"], n["R"]))))
                                   for o in runs["old"] for n in runs["new"])})
    commit = lambda tree: subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"],
                                         capture_output=True, text=True).stdout.strip()
    # both versions run in this interpreter: its CHOLMOD packages decide their direct solves
    cholmod = [m for m in ("cvxopt", "sksparse") if importlib.util.find_spec(m)]
    result = {"machine": _bench.machine(), "old": commit(args.old), "new": commit(NEW),
              "repeat": args.repeat, "rounds": args.rounds, "load": os.getloadavg(),
              "cholmod_packages": cholmod, "rows": rows}
    for r in rows:
        r["old_ms"], r["new_ms"] = 1e3 * r["old"], 1e3 * r["new"]
        r["old_min_ms"], r["new_min_ms"] = 1e3 * r["old_min"], 1e3 * r["new_min"]
        r["compile"] = f"{r['compile_old']:.2f} / {r['compile_new']:.2f}"
        r["iters"] = "/".join(map(str, r["iterations"]))
    load = ", ".join(f"{x:.1f}" for x in result["load"])
    md = (f"Commits {result['old']} (old) and {result['new']} (new) side by side: "
          f"{args.rounds} fresh processes per version and configuration, alternating old / "
          f"new, {args.repeat} timed solves each; median and minimum over all "
          f"{args.rounds * args.repeat}. Load average at the end: {load}. CHOLMOD "
          f"packages installed: {', '.join(cholmod) or 'none (SuperLU in both versions)'}."
          "\n\n"
          + _bench.md_table(rows, [
              ("config", "configuration", ""), ("old_ms", "old (ms)", ".3g"),
              ("new_ms", "new (ms)", ".3g"), ("ratio", "new / old", ".2f"),
              ("old_min_ms", "old min (ms)", ".3g"), ("new_min_ms", "new min (ms)", ".3g"),
              ("ratio_min", "min new / old", ".2f"),
              ("compile", "compile old / new (s)", ""), ("iters", "iterations", ""),
              ("max_dR", "max abs dR_z", ".1e")]))
    _bench.write("compare_commits", result, md, args.out)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
