"""Benchmark of 2D (and 3D) lattices at scale: the targets of issue 17, the crossovers the
``auto`` policy encodes, and peers.

Every configuration runs in its own subprocess (its peak memory its own; the largest under a
memory and time cap), one after the other on one machine, in one run:

* ``targets``: 2D triangular 401x150 linear (floor error 1e-8) and full springs F = 1e-3
  (error 1e-6); 1001x400 linear / full springs (RSS); 4001x1000 linear (4 M particles,
  end to end: model build, compile, solve); the random network 401x150 (c_max = 1.2 d)
  linear -- each with CHOLMOD (from cvxopt's wheel, ``pip install -e '.[fast]'``, and from
  scikit-sparse on the system's SuiteSparse), SuperLU (the plain ``pip install -e .``),
  multigrid CG (geometric on the triangular lattice, algebraic on the random network),
  ``auto`` in the three installs (plain: cvxopt's and scikit-sparse's imports blocked;
  ``[fast]``: scikit-sparse's blocked; scikit-sparse: cvxopt's blocked), pyamg's own
  solver (``ml.solve(b, tol, accel="cg")``) on the same stiffness, and LAMMPS ``minimize
  cg`` on the full springs;
* ``iterations``: multigrid CG iterations against size (triangular, random networks);
* ``crossovers``: first call (build + compile + solve in a fresh process) and warm solve
  (median of repeats; direct solves re-factorise each time, keeping the symbolic analysis)
  of the direct solves and multigrid CG on triangular, random and cubic lattices of
  growing size, and L-BFGS's preconditioners on full springs: the numbers
  ``jaxlattice.solvers._policy`` cites;
* ``first_call``: the paper scene (41x15) solved by ``jaxlattice.solve`` in a fresh process;
* ``compile``: the compile time of the multigrid solves (2D 401x150, 3D 41x41x20, random
  401x150).

Floor error = max |R_z - R_z(reference)| / F, the reference the CHOLMOD solve (linear) or
L-BFGS with the factorised stiffness at tol 1e-12 (full springs). Each result row records
the machine's load average when it ran.

Run: ``python experiments/bench_2d_scale.py [--quick | --smoke] [--only SECTION ...]
[--out DIR]``; writes ``DIR/bench_2d_scale.{json,md}`` (default ``experiments/results``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench  # noqa: E402

FULL_LOAD = 1e-3
TOL_LINEAR_CG = 1e-9  # CG residual tolerance that gives floor errors below 1e-8
TOL_FULL = 1e-7  # L-BFGS tolerance that gives floor errors below 1e-6 F
REPEAT = 3
REPEAT_MAX = 9
BIG_MEMORY_GB = 10.0  # the 4 M-particle runs: address-space cap of the subprocess
BIG_TIMEOUT = 900.0
SUPERLU_3D_CAP = 300.0  # seconds


def tri(w, L):
    return {"kind": "triangular", "width": w, "layers": L}


def rnd(w, L):
    return {"kind": "random", "width": w, "layers": L, "amplitude": 0.25, "cutoff": 1.2,
            "seed": 0}


def cub(n, L):
    return {"kind": "cubic", "width": n, "depth": n, "layers": L}


# -- workers (subprocesses) ----------------------------------------------------------------


def _solver(method: str, tol: float):
    import jaxlattice as jl
    from jaxlattice.solvers import AMG, CG, LBFGS, Direct, Factor, Multigrid

    return {"auto": None,
            "cholmod": Direct(backend="cholmod"),
            "superlu": Direct(backend="superlu"),
            "cg-mg": CG(tol=tol, precondition=Multigrid()),
            "cg-amg": CG(tol=tol, precondition=AMG()),
            "cg-jacobi": CG(tol=tol),
            "lbfgs": LBFGS(tol=tol),
            "lbfgs-factor-cholmod": LBFGS(tol=tol, precondition=Factor("cholmod")),
            "lbfgs-factor-superlu": LBFGS(tol=tol, precondition=Factor("superlu")),
            "lbfgs-mg": LBFGS(tol=tol, precondition=Multigrid()),
            "lbfgs-amg": LBFGS(tol=tol, precondition=AMG()),
            "lbfgs-jacobi": LBFGS(tol=tol, precondition=jl.Jacobi())}[method]


def scene_dict(cfg: dict) -> dict:
    full = cfg.get("full", False)
    out = {"lattice": cfg["lattice"], "springs": {"law": "harmonic", "linear": not full},
           "load": {"force": FULL_LOAD if full else 1.0}}
    if cfg["method"] == "auto":
        out["solver"] = {"tol": cfg["tol"], "max_steps": 200000}
    return out


#: the installs a row can run in: the packages whose import is blocked in each
INSTALLS = {"plain": ("sksparse", "cvxopt"), "fast": ("sksparse",), "sksparse": ("cvxopt",)}


def install(cfg: dict) -> str:
    """The install a row ran in: ``plain`` (``pip install -e .``), ``fast`` (``pip install
    -e '.[fast]'``: CHOLMOD from cvxopt's wheel) or ``sksparse`` (scikit-sparse on the
    system's SuiteSparse)."""
    return "plain" if cfg.get("plain") else cfg.get("install", "sksparse")


def worker_lib(cfg: dict) -> dict:
    for blocked in INSTALLS[install(cfg)]:
        sys.modules[blocked] = None  # this install does not have it
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.solvers import clear_caches

    scene = jl.load_scene(scene_dict(cfg))
    t0 = time.perf_counter()
    model = jl.build_model(scene)[0]
    build = time.perf_counter() - t0
    solver = _solver(cfg["method"], cfg["tol"])
    t0 = time.perf_counter()
    eq = jl.solve(scene, solver=solver)
    first = time.perf_counter() - t0
    # the first runs of an executable are slower (buffers, caches): repeat until ~2 s or
    # REPEAT_MAX runs have been spent, at least `repeat`; the median
    times = []
    repeat = cfg.get("repeat", REPEAT) if first < 60 else 1
    while len(times) < repeat or (sum(times) < 2.0 and len(times) < REPEAT_MAX):
        clear_caches(patterns=False)  # re-factorise (the symbolic analysis is kept)
        times.append(jl.solve(scene, solver=solver).timings["solve"])
    F = FULL_LOAD if cfg.get("full") else 1.0
    return {"build": build, "first_call": build + first, "compile": eq.timings["compile"],
            "time": statistics.median(times), "times": times, "iterations": int(eq.iterations),
            "status": eq.status, "n_dof": model.n_free, "solver_repr": repr(eq.solver),
            "reaction_z": (np.asarray(eq.floor_reaction_z, float) / F).tolist(),
            "peak_rss_mb": _bench.peak_rss_mb()}


def _rigid_modes(pos):
    import numpy as np

    N, D = pos.shape
    c = pos - pos.mean(0)
    B = np.zeros((N, D, 3))
    B[:, 0, 0] = B[:, 1, 1] = 1.0
    B[:, 0, 2], B[:, 1, 2] = -c[:, 1], c[:, 0]
    return B.reshape(N * D, 3)


def worker_pyamg(cfg: dict) -> dict:
    """pyamg's smoothed-aggregation solver (its defaults, the rigid-body modes as near
    nullspace, node blocks) with CG acceleration on the library's stiffness (2D)."""
    import jax.numpy as jnp
    import numpy as np
    import pyamg
    import scipy.sparse as sp

    import jaxlattice as jl
    from jaxlattice.energy import _springs as en
    from jaxlattice.network import bond_constants, external_force, resolve_params, stiffness_matrix

    scene = jl.load_scene(scene_dict(cfg))
    model = jl.build_model(scene)[0]
    theta = resolve_params(scene, None, model)
    pat = model.structure.pattern()
    kb = np.asarray(bond_constants(model, theta), float) / model.k_scale
    Kf = stiffness_matrix(pat, kb).tocsr()
    b = np.asarray(external_force(model, theta))[np.asarray(model.free_dof)]
    N, D = model.positions.shape
    free = np.asarray(model.free_dof)
    held = np.setdiff1d(np.arange(N * D), free)
    E = sp.csr_matrix((np.ones(len(free)), (free, np.arange(len(free)))), shape=(N * D,
                                                                                len(free)))
    K = (E @ Kf @ E.T + sp.csr_matrix((np.ones(len(held)), (held, held)),
                                      shape=(N * D, N * D))).tobsr(blocksize=(D, D))
    B = _rigid_modes(np.asarray(model.positions))
    B[held] = 0.0
    bb = E @ b

    def run():
        t0 = time.perf_counter()
        ml = pyamg.smoothed_aggregation_solver(K, B=B, strength=("symmetric", {"theta": 0.0}),
                                               max_coarse=600)
        t1 = time.perf_counter()
        res = []
        x = ml.solve(bb, tol=cfg["tol"], accel="cg", maxiter=5000, residuals=res)
        return t1 - t0, time.perf_counter() - t1, x, len(res) - 1

    runs = [run() for _ in range(cfg.get("repeat", REPEAT))]
    setup = statistics.median(r[0] for r in runs)
    solve = statistics.median(r[1] for r in runs)
    x = jnp.asarray(runs[-1][2][free])
    f, n, _ = en.bond_forces(x, model, theta)
    R = np.asarray(en.floor_reactions(x, f, n, model, theta))[:, -1]
    return {"time": setup + solve, "setup": setup, "solve": solve, "iterations": runs[-1][3],
            "status": "converged", "n_dof": model.n_free, "reaction_z": R.tolist(),
            "peak_rss_mb": _bench.peak_rss_mb()}


def worker_lammps(cfg: dict) -> dict:
    """LAMMPS ``minimize`` (``min_style cg``) on the full harmonic springs, floor held, the
    point load as an ``addforce`` fix (experiments/speed_accuracy.py's set-up)."""
    from speed_accuracy import _lammps_module, lammps_minimizer

    import jaxlattice as jl

    lat = jl.build_model(jl.load_scene(scene_dict(cfg)))[1]
    once = lammps_minimizer(_lammps_module(), lat, FULL_LOAD)
    runs = [once(cfg["tol"]) for _ in range(cfg.get("repeat", 1))]
    return {"time": statistics.median(r[1] for r in runs), "setup": runs[-1][0],
            "iterations": runs[-1][3], "status": "converged",
            "n_dof": int(lat.positions.shape[0] * lat.positions.shape[1]),
            "reaction_z": runs[-1][4].tolist(), "peak_rss_mb": _bench.peak_rss_mb()}


FIRST_CALL = """
import json, sys, time
for blocked in sys.argv[1:]:
    sys.modules[blocked] = None  # this install does not have it
t0 = time.perf_counter()
import jaxlattice as jl
t1 = time.perf_counter()
eq = jl.solve("paper-fig1")
t2 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "first_call": t2 - t1, "compile": eq.timings["compile"],
                  "solve": eq.timings["solve"], "status": eq.status,
                  "solver_repr": repr(eq.solver)}))
"""


#: fresh processes of the first-call measurement (its median is reported)
FIRST_CALL_RUNS = 7


def worker_first_call(cfg: dict) -> dict:
    """The paper scene's first solve in ``FIRST_CALL_RUNS`` fresh processes: the median of
    each timing, and every run's first call."""
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    runs = []
    for _ in range(cfg.get("repeat", FIRST_CALL_RUNS)):
        res = subprocess.run([sys.executable, "-c", FIRST_CALL, *INSTALLS[install(cfg)]],
                             capture_output=True, text=True, check=True, env=env)
        runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    out = {k: statistics.median(r[k] for r in runs)
           for k in ("import", "first_call", "compile", "solve")}
    return {**out, "runs": [round(r["first_call"], 3) for r in runs],
            "status": runs[-1]["status"], "solver_repr": runs[-1]["solver_repr"]}


def worker_compile(cfg: dict) -> dict:
    """Compile time of one multigrid-preconditioned CG solve (lowering + XLA compile) as
    :func:`jaxlattice.solve` compiles it (its entry point and XLA options)."""
    import jax

    import jaxlattice as jl
    from jaxlattice.network import resolve_params
    from jaxlattice.solvers import _equilibrium

    scene = jl.load_scene(scene_dict(cfg))
    model = jl.build_model(scene)[0]
    theta = resolve_params(scene, None, model)
    solver = _solver(cfg["method"], cfg["tol"])
    t0 = time.perf_counter()
    low = jax.jit(_equilibrium._entry(scene, solver, False)).lower(model, theta)
    t1 = time.perf_counter()
    low.compile(_equilibrium.compiler_options(solver))
    t2 = time.perf_counter()
    return {"lower": t1 - t0, "compile": t2 - t1, "total": t2 - t0, "n_dof": model.n_free,
            "hlo_mb": len(low.as_text()) / 1e6, "peak_rss_mb": _bench.peak_rss_mb()}


WORKERS = {"lib": worker_lib, "pyamg": worker_pyamg, "lammps": worker_lammps,
           "first_call": worker_first_call, "compile": worker_compile}


# -- the plan --------------------------------------------------------------------------------


def _rows_for(case, lattice, methods, tol, **kw):
    return [dict(case=case, lattice=lattice, method=m, tol=tol, worker="lib", **kw)
            for m in methods]


def _rows_for_each(method, *installs):
    """``(method, install)`` pairs for :func:`_rows_in`."""
    return [(method, i) for i in installs]


def _rows_in(case, lattice, pairs, tol, **kw):
    return [dict(case=case, lattice=lattice, method=m, tol=tol, worker="lib", install=i,
                 **kw) for m, i in pairs]


def plan(mode: str) -> dict:
    smoke = mode == "smoke"
    quick = mode in ("quick", "smoke")
    s = (lambda big, small: small if quick else big)
    t401, t1001 = s(tri(401, 150), tri(101, 40)), s(tri(1001, 400), tri(201, 75))
    r401 = s(rnd(401, 150), rnd(101, 40))
    linear = ["superlu", "cg-mg"]
    # CHOLMOD from each provider, auto in each install (the first CHOLMOD row is a linear
    # case's reference)
    both = (_rows_for_each("cholmod", "fast", "sksparse")
            + _rows_for_each("auto", "plain", "fast", "sksparse"))
    out = {"targets": [], "iterations": [], "crossovers": [], "first_call": [], "compile": []}
    T = out["targets"]
    for case, lat in (("2D 401x150 linear", t401), ("2D 1001x400 linear", t1001)):
        T += _rows_in(case, lat, both[:1], TOL_LINEAR_CG)
        T += _rows_for(case, lat, linear, TOL_LINEAR_CG)
        T += _rows_in(case, lat, both[1:], TOL_LINEAR_CG)
        T.append(dict(case=case, lattice=lat, method="pyamg", tol=1e-10, worker="pyamg"))
    for case, lat in (("2D 401x150 full springs", t401), ("2D 1001x400 full springs", t1001)):
        T += _rows_for(case, lat, ["lbfgs-factor-cholmod"], 1e-12, full=True, reference=True)
        T += _rows_in(case, lat, _rows_for_each("lbfgs-factor-cholmod", "fast", "sksparse"),
                      TOL_FULL, full=True)
        T += _rows_for(case, lat, ["lbfgs-factor-superlu", "lbfgs-mg"], TOL_FULL, full=True)
        T += _rows_in(case, lat, _rows_for_each("auto", "plain", "fast", "sksparse"),
                      TOL_FULL, full=True)
        if not smoke and case.startswith("2D 401"):  # 1001x400: beyond the time cap
            T.append(dict(case=case, lattice=lat, method="lammps", tol=TOL_FULL, full=True,
                          worker="lammps"))
    case = "2D random 401x150 linear"
    T += _rows_in(case, r401, both[:1], TOL_LINEAR_CG)
    T += _rows_for(case, r401, ["superlu", "cg-amg"], TOL_LINEAR_CG)
    T += _rows_in(case, r401, both[1:], TOL_LINEAR_CG)
    T.append(dict(case=case, lattice=r401, method="pyamg", tol=1e-10, worker="pyamg"))
    if not quick:
        case = "2D 4001x1000 linear"
        # auto (either install) is CG + multigrid at this size
        T += _rows_for(case, tri(4001, 1000), ["cholmod"], TOL_LINEAR_CG, big=True, repeat=1)
        T += _rows_for(case, tri(4001, 1000), ["auto"], TOL_LINEAR_CG, big=True, repeat=1,
                       plain=True)
        # CHOLMOD's factorisation of 8 M dofs fails (nonfinite): the reference here is
        # multigrid CG to a residual 1000x smaller
        T += _rows_for(case, tri(4001, 1000), ["cg-mg"], TOL_LINEAR_CG * 1e-3, big=True,
                       repeat=1, reference=True)
    sizes = [(41, 15), (101, 40), (201, 75), (401, 150)] if not quick else [(41, 15),
                                                                            (101, 40)]
    for w, L in sizes:
        out["iterations"] += _rows_for(f"triangular {w}x{L}", tri(w, L), ["cg-mg"],
                                       TOL_LINEAR_CG)
        out["iterations"] += _rows_for(f"random {w}x{L}", rnd(w, L), ["cg-amg"],
                                       TOL_LINEAR_CG)
    if not smoke:
        X = out["crossovers"]
        for w, L in sizes + ([(1001, 400)] if not quick else []):
            X += _rows_for(f"triangular {w}x{L}", tri(w, L), ["cholmod", "superlu"],
                           TOL_LINEAR_CG)
            X += _rows_in(f"triangular {w}x{L}", tri(w, L), both[:1], TOL_LINEAR_CG)
        for w, L in sizes:
            X += _rows_for(f"random {w}x{L}", rnd(w, L), ["cholmod", "superlu"],
                           TOL_LINEAR_CG)
            X += _rows_in(f"random {w}x{L}", rnd(w, L), both[:1], TOL_LINEAR_CG)
        cubes = [(11, 5), (21, 10), (41, 20), (61, 25)] if not quick else [(11, 5), (21, 10)]
        for n, L in cubes:
            X += _rows_for(f"cubic {n}x{n}x{L}", cub(n, L), ["cholmod", "cg-mg"],
                           TOL_LINEAR_CG)
            X += _rows_in(f"cubic {n}x{n}x{L}", cub(n, L), both[:1], TOL_LINEAR_CG)
            if n <= 41:  # beyond, SuperLU's 3D fill takes longer than the cap
                X += _rows_for(f"cubic {n}x{n}x{L}", cub(n, L), ["superlu"], TOL_LINEAR_CG,
                               timeout=SUPERLU_3D_CAP)
        for w, L in ([(41, 15), (101, 40), (201, 75)] if not quick else [(41, 15)]):
            X += _rows_for(f"triangular {w}x{L} full springs", tri(w, L),
                           ["lbfgs-factor-cholmod", "lbfgs-factor-superlu", "lbfgs-mg",
                            "lbfgs"], TOL_FULL, full=True)
    out["first_call"] = [dict(case="paper-fig1 first call", worker="first_call",
                              method="auto", install=i) for i in ("plain", "fast")]
    out["compile"] = [dict(case="compile", lattice=lat, method=m, tol=TOL_LINEAR_CG,
                           worker="compile", name=name)
                      for name, lat, m in (("2D 401x150 CG multigrid", t401, "cg-mg"),
                                           ("3D 41x41x20 CG multigrid",
                                            s(cub(41, 20), cub(21, 10)), "cg-mg"),
                                           ("random 401x150 CG AMG", r401, "cg-amg"))]
    return out


def run_row(cfg: dict) -> dict:
    """One configuration in a subprocess (a memory and time cap for the largest)."""
    big = cfg.get("big", False)

    def limit():
        if big:
            cap = int(BIG_MEMORY_GB * 2 ** 30)
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        res = subprocess.run([sys.executable, __file__, "--worker", json.dumps(cfg)],
                             capture_output=True, text=True, preexec_fn=limit,
                             timeout=cfg.get("timeout", BIG_TIMEOUT if big else 600))
    except subprocess.TimeoutExpired:
        return {**cfg, "status": "skipped: time cap", "load": load}
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        tail = (res.stderr or "").strip().splitlines()[-1:] or ["?"]
        return {**cfg, "status": f"failed: {tail[0][:160]}", "load": load, "wall": wall}
    out = json.loads(res.stdout.strip().splitlines()[-1])
    return {**cfg, **out, "load": load, "wall": wall}


# -- analysis and the report -------------------------------------------------------------------


TARGETS = {  # case: (method rows that count for the plain install, seconds, RSS GB)
    "2D 401x150 linear": (0.1, None),
    "2D 401x150 full springs": (0.2, None),
    "2D 1001x400 linear": (1.0, 2.0),
    "2D 1001x400 full springs": (2.0, 2.0),
    "2D 4001x1000 linear": (30.0, 8.0),
    "2D random 401x150 linear": (0.5, None),
}


def label(r: dict) -> str:
    m = r["method"]
    name = {"cholmod": "direct CHOLMOD", "superlu": "direct SuperLU",
            "cg-mg": "CG + multigrid", "cg-amg": "CG + AMG", "cg-jacobi": "CG + Jacobi",
            "lbfgs": "L-BFGS", "lbfgs-factor-cholmod": "L-BFGS + factor (CHOLMOD)",
            "lbfgs-factor-superlu": "L-BFGS + factor (SuperLU)", "lbfgs-mg": "L-BFGS + multigrid",
            "lbfgs-amg": "L-BFGS + AMG", "pyamg": "pyamg SA + CG", "lammps":
            "LAMMPS minimize cg", "auto": "auto"}.get(m, m)
    inst = install(r)
    if m == "auto":
        name += {"plain": " (plain install)", "fast": " ([fast]: cvxopt)",
                 "sksparse": " (scikit-sparse)"}[inst]
    elif "cholmod" in m:
        name = name.replace("CHOLMOD", "CHOLMOD, cvxopt" if inst == "fast"
                            else "CHOLMOD, scikit-sparse")
    if r.get("reference"):
        name += " [reference]"
    return name


def analyse(rows: list[dict]) -> None:
    """Floor errors against each case's converged reference (a row marked reference, else
    CHOLMOD for linear cases; the tight L-BFGS for full springs), and every row's sum rule
    ``|sum R_z / F - 1|`` (the floor carries the load: no reference needed)."""
    import numpy as np

    refs = {}
    for r in rows:
        if "reaction_z" not in r:
            continue
        r["sum_rule"] = float(abs(np.sum(r["reaction_z"]) - 1.0))
        if r.get("status") != "converged":
            continue
        key = (r["case"], bool(r.get("full")))
        if r.get("reference") or (r["method"] == "cholmod" and not r.get("full")
                                  and key not in refs):
            refs[key] = np.asarray(r["reaction_z"])
    for r in rows:
        ref = refs.get((r["case"], bool(r.get("full"))))
        if ref is not None and "reaction_z" in r and len(r["reaction_z"]) == len(ref):
            r["floor_error"] = float(np.max(np.abs(np.asarray(r["reaction_z"]) - ref)))


#: solvers a plain ``pip install`` has (neither cvxopt nor scikit-sparse); "auto" counts
#: only where it ran with their imports blocked
PLAIN_METHODS = ("superlu", "cg-mg", "cg-amg", "lbfgs-mg", "lbfgs-amg", "lbfgs",
                 "lbfgs-factor-superlu")


def _in_install(r: dict, which: str) -> bool:
    """Whether row ``r`` is a solve the install ``which`` (``plain`` or ``fast``) has: the
    plain install's solvers, and for ``fast`` also CHOLMOD from cvxopt and auto there."""
    if r["method"] == "auto" or "cholmod" in r["method"]:
        return install(r) == "plain" or (which == "fast" and install(r) == "fast")
    return r["method"] in PLAIN_METHODS


def _verdict(rows, case, limit, rss, which):
    big = case.startswith("2D 4001")
    key = "first_call" if big else "time"
    ok_rows = [r for r in rows if r.get("case") == case and key in r
               and r.get("status") == "converged" and not r.get("reference")
               and _in_install(r, which)
               and not (r.get("floor_error") or 0.0) >= 1e-6]  # NaN: no reference
    if not ok_rows:
        return None
    r = min(ok_rows, key=lambda r: r[key])
    auto = [a for a in ok_rows if a["method"] == "auto" and install(a) == which]
    t = r[key]
    ok = t <= limit and (rss is None or r["peak_rss_mb"] <= rss * 1024)
    err = r.get("floor_error")
    text = (f"{label(r)}: {t:.3g} s, RSS {r['peak_rss_mb'] / 1024:.2f} GB"
            + (f", error {err:.1e}" if err is not None else "")
            + (f" (auto: {auto[0][key]:.3g} s)" if auto and auto[0] is not r else ""))
    return text, ok, r.get("solver_repr", "")


def verdicts(rows: list[dict]) -> list[dict]:
    """Per target and install (plain; ``[fast]``, no system packages either): the fastest
    converged solver (``auto`` chooses on first-call time, so it can pick a slower
    compiled solve), with ``auto``'s own number beside it."""
    out = []
    for case, (limit, rss) in TARGETS.items():
        got = {w: _verdict(rows, case, limit, rss, w) for w in ("plain", "fast")}
        if got["plain"] is None and got["fast"] is None:
            continue
        big = case.startswith("2D 4001")
        met = {w: ("met" if v[1] else "not met") if v else "not run" for w, v in got.items()}
        out.append({"case": case, "what": "end to end (build + compile + solve)"
                    if big else "solve (compiled)",
                    "target": f"<= {limit:g} s" + (f", RSS <= {rss:g} GB" if rss else ""),
                    "measured": got["plain"][0] if got["plain"] else "",
                    "measured_fast": got["fast"][0] if got["fast"] else "",
                    "solver": (got["plain"] or got["fast"])[2],
                    "met": f"plain: {met['plain']}; [fast]: {met['fast']}"})
    return out


def _fmt(v, fmt=".3g"):
    return "" if v is None else format(v, fmt)


def markdown(data: dict) -> str:
    rows = data["rows"]
    cols = [("label", "solver", ""), ("n_dof", "dofs", ""), ("time", "solve s", ".3g"),
            ("first_call", "first call s", ".3g"), ("compile", "compile s", ".3g"),
            ("iterations", "its", ""), ("floor_error", "floor error", ".1e"),
            ("sum_rule", "sum rule", ".1e"),
            ("peak_rss_mb", "RSS MB", ".0f"), ("status", "status", ""), ("load", "load", ".1f")]
    parts = [f"Load average at the start: {data['load_start']:.2f}; timings on a shared "
             f"machine are noisy (each row records the load when it ran).\n",
             "## Verdicts\n",
             _bench.md_table(data["verdicts"], [("case", "case", ""), ("what", "what", ""),
                                                ("target", "target", ""),
                                                ("measured", "plain install", ""),
                                                ("measured_fast", "with [fast] (cvxopt)", ""),
                                                ("met", "verdict", "")]), ""]
    for section in ("targets", "iterations", "crossovers", "iterations (earlier run)",
                    "crossovers (earlier run)"):
        sec = [r for r in rows if r.get("section") == section]
        if not sec:
            continue
        parts.append(f"## {section.capitalize()}\n")
        if "earlier" in section:
            parts.append(data.get("earlier_note", "") + "\n")
        for case in dict.fromkeys(r["case"] for r in sec):
            parts.append(f"### {case}\n")
            parts.append(_bench.md_table([{**r, "label": label(r)} for r in sec
                                          if r["case"] == case], cols))
            parts.append("")
    fc = [r for r in rows if r.get("section") == "first_call"]
    if fc:
        parts.append("## Paper scene, first call in a fresh process\n")
        parts.append(f"Median of {FIRST_CALL_RUNS} fresh processes (every run's first call in "
                     "the runs column).\n")
        parts.append(_bench.md_table([{**r, "label": label(r)} for r in fc],
                                     [("label", "install", ""), ("import", "import s", ".3g"),
                                      ("first_call", "first jl.solve s", ".3g"),
                                      ("runs", "runs s", ""), ("compile", "compile s", ".3g"),
                                      ("solve", "solve s", ".3g"), ("solver_repr", "solver", ""),
                                      ("load", "load", ".1f")]))
        parts.append("")
    cp = [r for r in rows if r.get("section") == "compile"]
    if cp:
        parts.append("## Multigrid compile time\n")
        parts.append(_bench.md_table(cp, [("name", "solve", ""), ("n_dof", "dofs", ""),
                                          ("lower", "lower s", ".3g"),
                                          ("compile", "XLA compile s", ".3g"),
                                          ("hlo_mb", "HLO MB", ".3g"),
                                          ("load", "load", ".1f")]))
    return "\n".join(parts)


def _merge(data: dict, path: str | None) -> None:
    """Add the rows of an earlier run (``path``) to ``data``, once: its crossover and
    iteration rows and, of a section this run also has, the configurations this run did
    not run (both kept as that run's, marked "earlier run"; its own note says when)."""
    if not path or data.get("earlier_note"):
        return
    with open(path) as fh:
        old = json.load(fh)
    base = lambda r: r.get("section", "").replace(" (earlier run)", "")
    ran = {(r.get("case"), r.get("method"), install(r), bool(r.get("full")))
           for r in data["rows"]}
    earlier = [dict(r, section=f"{base(r)} (earlier run)") for r in old["rows"]
               if base(r) in ("crossovers", "iterations")
               and (r.get("case"), r.get("method"), install(r), bool(r.get("full"))) not in ran]
    data["rows"] += earlier
    data["earlier_note"] = old.get("earlier_note") or (
        "Measured by an earlier run of the same code (its file's date).")
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes only")
    p.add_argument("--smoke", action="store_true", help="a minimal run (tests)")
    p.add_argument("--only", nargs="*", help="sections to run (default: all)")
    p.add_argument("--case", help="only the configurations whose case contains this text")
    p.add_argument("--install", choices=sorted(INSTALLS),
                   help="only the configurations of this install")
    p.add_argument("--out", default=_bench.RESULTS)
    p.add_argument("--merge", help="a JSON file of an earlier run (same code) whose "
                   "crossover and iteration rows are reported beside this run's")
    p.add_argument("--report-only", help=argparse.SUPPRESS)
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        cfg = json.loads(a.worker)
        print(json.dumps(WORKERS[cfg["worker"]](cfg)))
        return
    if a.report_only:  # rewrite the report of a finished run (e.g. with --merge)
        with open(a.report_only) as fh:
            data = json.load(fh)
        _merge(data, a.merge)
        _bench.write("bench_2d_scale", data, markdown(data), a.out)
        return
    from tqdm import tqdm

    mode = "smoke" if a.smoke else "quick" if a.quick else "full"
    todo = plan(mode)
    sections = a.only or list(todo)
    configs = [dict(c, section=s) for s in sections for c in todo[s]
               if (not a.case or a.case in c.get("case", ""))
               and (not a.install or install(c) == a.install)]
    load_start = os.getloadavg()[0]
    rows = []
    partial = os.path.join(a.out, "bench_2d_scale.partial.jsonl")
    os.makedirs(a.out, exist_ok=True)
    for cfg in tqdm(configs, desc="bench_2d_scale"):
        rows.append(run_row(cfg))
        with open(partial, "a") as fh:  # progress survives an interrupted run
            fh.write(json.dumps({k: v for k, v in rows[-1].items() if k != "reaction_z"})
                     + "\n")
    analyse(rows)
    data = {"machine": _bench.machine(), "load_start": load_start, "mode": mode,
            "rows": rows}
    data["verdicts"] = verdicts(rows)
    for r in rows:
        r.pop("reaction_z", None)
    _merge(data, a.merge)
    jp, mp = _bench.write("bench_2d_scale", data, markdown(data), a.out)
    os.remove(partial)
    print(jp, mp, sep="\n")


if __name__ == "__main__":
    main()
