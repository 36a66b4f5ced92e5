"""Speed against accuracy: every knob that trades one for the other, measured.

On the paper's lattice (2D triangular 41x15) and on large ones (2D 401x150, 3D cubic
41x41x20; ``--quick``: 41x15, 41x40, 3D 21x21x5), harmonic springs, unit load on the top
middle particle, rough floor, it measures in one run on one machine:

* tolerance 1e-2 .. 1e-10 of L-BFGS (optax), L-BFGS through jaxopt, Jacobi-preconditioned
  L-BFGS, L-BFGS preconditioned by the factorised linear stiffness (``precondition =
  "factor"``), matrix-free conjugate gradients, the linear path (sparse direct through
  ``pure_callback``, CHOLMOD and SuperLU), and on the 3D lattice the geometric multigrid
  preconditioner (``precondition = "multigrid"``) with CG and with L-BFGS (memory 3);
* float32 against float64 (L-BFGS, CG, linear);
* linearised against full springs (full springs at load 1e-3, reported per unit load);
* the coarse-graining kernel cut-off against the full sum (floor line and bulk grid);
* references: independent numpy assembly of the stiffness + scipy ``spsolve`` (SuperLU) and
  + CHOLMOD (scikit-sparse), assembly included in the time;
* peers, where installed (skipped with a note otherwise): scipy L-BFGS-B and jax-md's FIRE on
  the library's own (jitted) energy, LAMMPS ``minimize cg`` (``bond_style harmonic``, full
  springs at load 1e-3, floor held by ``fix setforce``, load by ``fix addforce``; reactions
  from the floor atoms' bond forces).

For each configuration: compile (set-up) time, run time (median of 3 runs; a run longer
than ``--long-run`` seconds is run once, and the table says so), iterations, status, peak
memory and the error of the floor profile (reactions smeared with the w = 1 kernel, at the
floor particles) against a converged float64 direct solution (linear springs) or, for full
springs, a converged float64 solution of the full energy (modified Newton on the linear
factorisation, residual < 1e-13); full-spring rows also give their error against the linear
reference. Each group of configurations (a solver's tolerance ladder) runs in its own
subprocess, so its peak RSS is its own; a group that exceeds ``--cap`` seconds is cut and its
remaining configurations are recorded as "skipped: time cap".

It also measures the first call on the paper scene (import excluded, compile included) in
fresh subprocesses, with and without JAX's persistent compilation cache.

Run: ``python experiments/speed_accuracy.py [--quick | --smoke] [--out DIR]``; writes
``DIR/speed_accuracy.{json,md,png,pdf}`` (default ``experiments/results``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402

SIZES = {
    "2D 41x15": {"kind": "triangular", "width": 41, "layers": 15},
    "2D 41x40": {"kind": "triangular", "width": 41, "layers": 40},
    "2D 401x150": {"kind": "triangular", "width": 401, "layers": 150},
    "3D 21x21x5": {"kind": "cubic", "width": 21, "layers": 5},
    "3D 41x41x20": {"kind": "cubic", "width": 41, "layers": 20},
}
FULL = ["2D 41x15", "2D 401x150", "3D 41x41x20"]
QUICK = ["2D 41x15", "2D 41x40", "3D 21x21x5"]
SMOKE = ["2D 41x15"]
TARGET = 1e-6  # equal-accuracy target of the peer comparison (relative floor profile error)
FULL_LOAD = 1e-3  # load of the full-spring (nonlinear) configurations
DECADES = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]


def plan(size: str, mode: str) -> list[dict]:
    """Groups of configurations for one size (each group = one subprocess)."""
    small = size in ("2D 41x15", "2D 41x40", "3D 21x21x5")
    if mode == "smoke":
        return [
            {"kind": "lib", "solver": "linear (CHOLMOD)", "entries": [{"method": "linear"}]},
            {"kind": "lib", "solver": "lbfgs",
             "entries": [{"method": "lbfgs", "tol": 1e-6}]},
            {"kind": "stress", "cutoffs": [4.5], "sets": 1},
        ]
    ladder = DECADES if small else [1e-2, 1e-4, 1e-6, 1e-8]
    near = [1e-4, 1e-6, 1e-8] if small else [1e-6, 1e-8]
    slow_direct = None if small else 150  # hard limit (s) of a single SuperLU solve group
    groups = [
        {"kind": "spsolve", "timeout": slow_direct},
        {"kind": "lib", "solver": "linear (CHOLMOD)", "entries": [{"method": "linear"}]},
        {"kind": "lib", "solver": "linear (SuperLU)", "backend_direct": "superlu",
         "timeout": slow_direct, "entries": [{"method": "linear"}]},
        {"kind": "lib", "solver": "lbfgs", "refine": True,
         "entries": [{"method": "lbfgs", "tol": t} for t in ladder]},
        # optax's own L-BFGS (the same algorithm; the library's engine before 2026-12-16)
        {"kind": "lib", "solver": "optax.lbfgs", "engine": "optax.lbfgs", "refine": small,
         "entries": [{"method": "lbfgs", "tol": t}
                     for t in ([1e-4, 1e-6, 1e-8] if small else [1e-6, 1e-8])]},
        {"kind": "lib", "solver": "lbfgs/jaxopt", "refine": small,
         "entries": [{"method": "lbfgs", "backend": "jaxopt", "tol": t}
                     for t in ([1e-4, 1e-6, 1e-8] if small else [1e-6])]},
        {"kind": "lib", "solver": "lbfgs precond", "refine": True,
         "entries": [{"method": "lbfgs", "precondition": "jacobi", "tol": t}
                     for t in ([1e-4, 1e-6, 1e-8, 1e-10] if small else [1e-6, 1e-8])]},
        {"kind": "lib", "solver": "lbfgs factor",
         "entries": [{"method": "lbfgs", "precondition": "factor", "tol": t}
                     for t in [1e-6, 1e-8, 1e-10]]},
        {"kind": "lib", "solver": "cg", "refine": True,
         "entries": [{"method": "cg", "tol": t}
                     for t in ([1e-4, 1e-6, 1e-8, 1e-10] if small else
                               [1e-6, 1e-8, 1e-10, 1e-11])]},
        {"kind": "lib", "solver": "lbfgs float32",
         "entries": [{"method": "lbfgs", "dtype": "float32", "tol": t}
                     for t in ([1e-3, 1e-4, 1e-5, 1e-6] if small else [1e-3, 1e-4])]},
        {"kind": "lib", "solver": "cg float32",
         "entries": [{"method": "cg", "dtype": "float32", "tol": t}
                     for t in ([1e-4, 1e-5, 1e-6] if small else [1e-4, 1e-5])]},
        {"kind": "lib", "solver": "linear float32",
         "entries": [{"method": "linear", "dtype": "float32", "tol": 1e-5}]},
        {"kind": "lib", "solver": "lbfgs full springs", "full": True, "refine": True,
         "entries": [{"method": "lbfgs", "tol": t} for t in near]},
        {"kind": "lib", "solver": "optax.lbfgs full springs", "engine": "optax.lbfgs",
         "full": True, "entries": [{"method": "lbfgs", "tol": t} for t in near[-2:]]},
        {"kind": "lib", "solver": "lbfgs precond full springs", "full": True,
         "entries": [{"method": "lbfgs", "precondition": "jacobi", "tol": t} for t in near[-2:]]},
        {"kind": "lib", "solver": "lbfgs factor full springs", "full": True,
         "entries": [{"method": "lbfgs", "precondition": "factor", "tol": t}
                     for t in [1e-4, 1e-6, 1e-8, 1e-10]]},
        # geometric multigrid (simple cubic lattices only); L-BFGS with memory 3: with a
        # V-cycle as H_0 a longer history buys no iterations and costs 4m vector passes
        {"kind": "lib", "solver": "cg multigrid", "cubic": True, "refine": True,
         "entries": [{"method": "cg", "precondition": "multigrid", "tol": t}
                     for t in [1e-4, 1e-6, 1e-8, 1e-10]]},
        {"kind": "lib", "solver": "lbfgs multigrid", "cubic": True,
         "entries": [{"method": "lbfgs", "precondition": "multigrid", "memory": 3, "tol": t}
                     for t in [1e-6, 1e-8, 1e-10]]},
        {"kind": "lib", "solver": "lbfgs multigrid full springs", "full": True, "cubic": True,
         "refine": True,
         "entries": [{"method": "lbfgs", "precondition": "multigrid", "memory": 3, "tol": t}
                     for t in [1e-4, 1e-6, 1e-8, 1e-10]]},
        {"kind": "lbfgsb", "solver": "scipy L-BFGS-B", "refine": True, "tols": near},
        {"kind": "fire", "solver": "jax-md FIRE", "refine": True, "tols": near},
        {"kind": "fire", "solver": "jax-md FIRE full springs", "full": True, "refine": True,
         "tols": near},
        {"kind": "lammps", "solver": "LAMMPS minimize cg (full springs)", "full": True,
         "refine": True, "tols": near},
        {"kind": "stress", "cutoffs": [3.0, 4.0, 4.5, 6.0]},
    ]
    if not size.startswith("3D"):
        groups = [g for g in groups if not g.get("cubic")]
    if not small:  # keep the large sizes within the time budget (measured on the small)
        drop = {"linear float32", "lbfgs precond full springs"}
        groups = [g for g in groups if g.get("solver") not in drop]
    return groups


def scene_dict(lattice: dict, solver: dict | None = None, full: bool = False) -> dict:
    s = {"method": "lbfgs", "tol": 1e-8, "max_steps": 200000, "dtype": "float64"}
    s.update(solver or {})
    return {"lattice": dict(lattice),
            "springs": {"law": "harmonic", "linear": not full, "k": 1.0},
            "load": {"force": FULL_LOAD if full else 1.0, "gravity": 0.0},
            "boundary": {"floor": "rough", "walls": "free"}, "solver": s}


# ------------------------------------------------------------------------ shared helpers


class Profile:
    """Floor profile (w = 1, at the floor particles) and its error against the references."""

    def __init__(self, ref_path: str):
        import numpy as np

        z = np.load(ref_path)
        self.pos = z["floor_pos"]
        self.ref = {"linear": self.smear(z["R_linear"])}
        if "R_full" in z.files:
            self.ref["full"] = self.smear(z["R_full"])

    def smear(self, R):
        import numpy as np

        from jaxlattice.fields import smear_reactions

        return np.asarray(smear_reactions(self.pos, np.asarray(R, np.float64), self.pos, 1.0))

    def error(self, R, which: str = "linear") -> float:
        import numpy as np

        p = self.smear(R)
        ref = self.ref[which]
        if not np.all(np.isfinite(p)):
            return float("nan")
        return float(np.max(np.abs(p - ref)) / np.max(np.abs(ref)))


def _timed_runs(run, repeat: int, long_run: float, first: float):
    """Median of ``repeat`` runs (more for runs under ~0.2 s; one when ``first``, the time of
    a run already made, exceeds ``long_run``). Returns (median, times)."""
    import statistics

    times = [first]
    if first <= long_run:
        # short runs are repeated more (noisy shared machine): ~0.5 s of runs, at most 11
        n = max(repeat, min(11, int(0.5 / max(first, 1e-6))))
        for _ in range(n - 1):
            times.append(run())
    return statistics.median(times), times


def _floor_pos(model):
    import numpy as np

    pos = np.asarray(model.positions)[np.asarray(model.floor_index)]
    load = np.asarray(model.load_position)
    D = pos.shape[1]
    return pos[:, :D - 1] - load[:D - 1] if D == 3 else pos[:, 0] - load[0]


_SINK: list | None = None  # rows of in-process workers (--smoke); None: print them


def _emit(row: dict) -> None:
    if _SINK is not None:
        _SINK.append(json.loads(json.dumps(row)))
    else:
        print("ROW " + json.dumps(row), flush=True)


def _budget_ok(t_start: float, cap: float, last: float) -> bool:
    """Whether another configuration fits (the next one is assumed ~2x the last)."""
    return time.perf_counter() - t_start + 2.0 * last < cap


# ----------------------------------------------------------------------------- workers


def worker_reference(size, lattice, ref_path, repeat, long_run):
    """Independent assembly of K (numpy) + CHOLMOD: the linear reference (timed), and the
    full-spring reference at load FULL_LOAD by modified Newton on the same factorisation."""
    import jax
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.energy import _springs as en
    from jaxlattice.network import resolve_params

    lin = jl.load_scene(scene_dict(lattice, {"method": "linear"}))
    model, lat = jl.build_model(lin)

    try:
        import sksparse.cholmod  # noqa: F401
        name, solver = "scipy + CHOLMOD (assembly incl.)", "cholmod"
    except ImportError:  # scikit-sparse not installed: SuperLU
        name, solver = "scipy + SuperLU factor (assembly incl.)", "superlu"
    t = time.perf_counter()
    R, fac, free = _bench.scipy_reference_solve(lat, solver)
    first = time.perf_counter() - t

    def run():
        t = time.perf_counter()
        _bench.scipy_reference_solve(lat, solver)
        return time.perf_counter() - t

    med, times = _timed_runs(run, repeat, long_run, first)
    row = {"solver": name, "tol": None, "dtype": "float64",
           "compile": 0.0, "time": med, "times": times, "iterations": 1,
           "status": "converged", "error": 0.0}
    # full springs at FULL_LOAD: modified Newton x <- x - K^-1 g(x) (scaled unknowns)
    full = jl.load_scene(scene_dict(lattice, full=True))
    fm, _ = jl.build_model(full)
    th = resolve_params(full, None, fm)
    assert np.array_equal(np.asarray(fm.free_dof), free)
    grad = jax.jit(jax.grad(lambda x: en.energy(x, fm, th)))
    x = -fac(-np.asarray(en.external_force(fm, th))[free])  # the linear solution
    res_hist = []
    for _ in range(20):
        g = np.asarray(grad(x))
        res_hist.append(float(np.max(np.abs(g))))
        if res_hist[-1] < 1e-13 or (len(res_hist) > 2 and res_hist[-1] > 0.5 * res_hist[-2]):
            break
        x = x - fac(g)
    f_b, n_b, _ = en.bond_forces(x, fm, th)
    Rf = np.asarray(en.floor_reactions(x, f_b, n_b, fm, th))[:, -1] / FULL_LOAD
    np.savez(ref_path, floor_pos=_floor_pos(model), R_linear=R, R_full=Rf)
    row["full_reference_residual"] = res_hist[-1]
    row["full_reference_newton_steps"] = len(res_hist) - 1
    row["full_vs_linear"] = Profile(ref_path).error(Rf, "linear")
    row["n_dof"] = int(len(free))
    row["peak_rss_mb"] = _bench.peak_rss_mb()
    _emit(row)


def worker_spsolve(size, lattice, ref_path, repeat, long_run):
    """Independent assembly + scipy.sparse.linalg.spsolve (SuperLU, MMD on A^T + A)."""

    import jaxlattice as jl

    lat = jl.build_model(jl.load_scene(scene_dict(lattice, {"method": "linear"})))[1]

    def assemble_and_solve():
        return _bench.scipy_floor_reactions(lat)

    t = time.perf_counter()
    R = assemble_and_solve()
    first = time.perf_counter() - t

    def run():
        t = time.perf_counter()
        assemble_and_solve()
        return time.perf_counter() - t

    med, times = _timed_runs(run, repeat, long_run, first)
    _emit({"solver": "scipy spsolve (assembly incl.)", "tol": None, "dtype": "float64",
           "compile": 0.0, "time": med, "times": times, "iterations": 1,
           "status": "converged", "error": Profile(ref_path).error(R),
           "peak_rss_mb": _bench.peak_rss_mb()})


def _refine(entries_done: list[tuple[float, float]]):
    """Next tolerance of an equal-accuracy search: the half-decade between the pair
    bracketing TARGET, a decade below the tightest when none reached it, or None."""
    done = sorted(entries_done, key=lambda e: -e[0])
    if not done:
        return None
    if all(not e <= TARGET for _, e in done):
        return done[-1][0] / 10 if done[-1][0] > 1e-12 else None
    for (t1, e1), (t2, e2) in zip(done, done[1:], strict=False):
        if e1 > TARGET >= e2 and t1 / t2 > 3.5:
            return math.sqrt(t1 * t2)
    return None


def _more(group, done, k, n, queue, entry=None):
    """Append the next equal-accuracy tolerance to ``queue`` (at most 3 additions)."""
    if not group.get("refine") or k != n or group.get("_added", 0) >= 3:
        return
    t_new = _refine(done)
    if t_new is None or any(abs(t_new / t - 1) < 1e-6 for t, _ in done):
        return
    group["_added"] = group.get("_added", 0) + 1
    t_new = float(f"{t_new:.3g}")
    queue.append(t_new if entry is None else {**entry, "tol": t_new})


def worker_lib(size, lattice, ref_path, repeat, long_run, cap, group):
    """A ladder of library configurations (jl.solve) in one process."""
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.solvers import _direct as sparse

    # the group's direct backend and L-BFGS engine are [solver] keys of every entry
    extra = {}
    if group.get("backend_direct"):
        extra["direct_backend"] = group["backend_direct"]
    if group.get("engine"):
        extra["engine"] = "optax" if group["engine"] == "optax.lbfgs" else group["engine"]
    prof = Profile(ref_path)
    full = bool(group.get("full"))
    t_start = time.perf_counter()
    entries = list(group["entries"])
    done, last = [], 0.0
    k = 0
    while k < len(entries):
        e = entries[k]
        k += 1
        tol = e.get("tol", 1e-10)
        label = group["solver"]
        base = {"solver": label, "tol": tol, "dtype": e.get("dtype", "float64")}
        if not _budget_ok(t_start, cap, last):
            _emit({**base, "status": "skipped: time cap"})
            continue
        scene = jl.load_scene(scene_dict(lattice, {**e, **extra, "tol": tol}, full=full))

        sparse.clear_caches()
        t = time.perf_counter()
        eq = jl.solve(scene)
        first_call = time.perf_counter() - t
        comp, first = eq.timings["compile"], eq.timings["solve"]

        def run(scene=scene):
            sparse.clear_caches()  # factorisations are cached by value: time a cold one
            return jl.solve(scene).timings["solve"]

        med, times = _timed_runs(run, repeat, long_run, first)
        last = first_call + sum(times[1:])
        R = np.asarray(eq.floor_reaction_z, np.float64) / (FULL_LOAD if full else 1.0)
        row = {**base, "compile": comp, "first_call": first_call, "time": med,
               "times": times, "iterations": int(eq.iterations),
               "evaluations": int(eq.evaluations), "status": eq.status,
               "residual": float(eq.residual), "n_dof": eq.model.n_free,
               "error": prof.error(R, "full" if full else "linear")}
        if full:
            row["error_vs_linear"] = prof.error(R, "linear")
        host = e.get("method") == "linear" or e.get("precondition") == "factor"
        if host and e.get("dtype", "float64") == "float64" and first <= long_run:
            # the same solve with the per-lattice set-up kept (pattern and ordering: what
            # jl.solve builds while compiling; a fit step, or a sweep), the numeric
            # factorisation in every run -- the counterpart of LAMMPS's run time, which
            # excludes its read_data and fixes
            def pattern_only(scene=scene):
                sparse.clear_caches(patterns=False)
                return jl.solve(scene).timings["solve"]

            row["time_pattern_cached"] = _timed_runs(pattern_only, repeat, long_run,
                                                     pattern_only())[0]
        if e.get("method") == "linear" and e.get("dtype", "float64") == "float64":
            # and with the factorisation cached too (the same scene solved again)
            jl.solve(scene)
            row["time_factor_cached"] = _timed_runs(
                lambda scene=scene: jl.solve(scene).timings["solve"], repeat, long_run,
                jl.solve(scene).timings["solve"])[0]
        row["peak_rss_mb"] = _bench.peak_rss_mb()
        _emit(row)
        done.append((tol, row["error"]))
        _more(group, done, k, len(entries), entries, e)


def worker_lbfgsb(size, lattice, ref_path, repeat, long_run, cap, group):
    """scipy L-BFGS-B on the library's scaled energy (value_and_grad jitted)."""
    import jax
    import numpy as np
    from scipy.optimize import minimize

    import jaxlattice as jl
    from jaxlattice.energy import _springs as en
    from jaxlattice.network import resolve_params

    prof = Profile(ref_path)
    scene = jl.load_scene(scene_dict(lattice))
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    vg = jax.jit(jax.value_and_grad(lambda x: en.energy(x, model, theta)))
    x0 = np.zeros(model.n_free)
    t = time.perf_counter()
    jax.block_until_ready(vg(x0))
    comp = time.perf_counter() - t

    def fun(x):
        v, g = vg(x)
        return float(v), np.asarray(g, np.float64)

    def reactions(x):
        f, n, _ = en.bond_forces(x, model, theta)
        return np.asarray(en.floor_reactions(x, f, n, model, theta))[:, -1]

    tols = list(group["tols"])
    done, last, t_start = [], 0.0, time.perf_counter()
    k = 0
    while k < len(tols):
        tol = tols[k]
        k += 1
        base = {"solver": group["solver"], "tol": tol, "dtype": "float64"}
        if not _budget_ok(t_start, cap, last):
            _emit({**base, "status": "skipped: time cap"})
            continue
        out = {}

        def run(tol=tol, out=out):
            t = time.perf_counter()
            r = minimize(fun, x0, jac=True, method="L-BFGS-B",
                         options=dict(maxcor=10, gtol=tol, ftol=0.0, maxiter=200000,
                                      maxfun=400000))
            dt = time.perf_counter() - t
            out["r"] = r
            return dt

        first = run()
        med, times = _timed_runs(run, repeat, long_run, first)
        last = sum(times)
        r = out["r"]
        gmax = float(np.max(np.abs(r.jac)))
        row = {**base, "compile": comp, "time": med, "times": times,
               "iterations": int(r.nit), "evaluations": int(r.nfev),
               "status": "converged" if gmax <= tol else "stalled", "residual": gmax,
               "message": str(r.message), "n_dof": model.n_free,
               "error": prof.error(reactions(r.x)), "peak_rss_mb": _bench.peak_rss_mb()}
        _emit(row)
        done.append((tol, row["error"]))
        _more(group, done, k, len(tols), tols)


def worker_fire(size, lattice, ref_path, repeat, long_run, cap, group):
    """jax-md FIRE (default parameters) on the library's scaled energy, jitted while_loop
    until the largest force on a free dof is below tol (the library's stopping rule)."""
    try:
        from jax_md import minimize, space
    except ImportError as err:
        _emit({"solver": group["solver"], "status": f"skipped: jax-md not installed ({err})"})
        return
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.energy import _springs as en
    from jaxlattice.network import resolve_params

    prof = Profile(ref_path)
    full = bool(group.get("full"))
    scene = jl.load_scene(scene_dict(lattice, full=full))
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    _, shift = space.free()
    init, apply = minimize.fire_descent(lambda x, **kw: en.energy(x, model, theta), shift)
    max_steps = 2_000_000

    @jax.jit
    def fire(tol):
        s = init(jnp.zeros(model.n_free))

        def cond(c):
            s, i = c
            return (jnp.max(jnp.abs(s.force)) > tol) & (i < max_steps)

        return jax.lax.while_loop(cond, lambda c: (apply(c[0]), c[1] + 1), (s, 0))

    def reactions(x):
        f, n, _ = en.bond_forces(x, model, theta)
        return np.asarray(en.floor_reactions(x, f, n, model, theta))[:, -1]

    tols = list(group["tols"])
    done, last, t_start = [], 0.0, time.perf_counter()
    comp_done = False
    k = 0
    while k < len(tols):
        tol = tols[k]
        k += 1
        base = {"solver": group["solver"], "tol": tol, "dtype": "float64"}
        if not _budget_ok(t_start, cap, last):
            _emit({**base, "status": "skipped: time cap"})
            continue
        comp = 0.0
        if not comp_done:  # tol is traced: one compilation for the ladder
            t = time.perf_counter()
            fire.lower(tol).compile()
            comp = time.perf_counter() - t
            fire(tol)  # populate jit's cache
            comp_done = True
        out = {}

        def run(tol=tol, out=out):
            t = time.perf_counter()
            out["r"] = jax.block_until_ready(fire(tol))
            return time.perf_counter() - t

        first = run()
        med, times = _timed_runs(run, repeat, long_run, first)
        last = sum(times)
        s, it = out["r"]
        res = float(jnp.max(jnp.abs(s.force)))
        R = reactions(s.position) / (FULL_LOAD if full else 1.0)
        row = {**base, "compile": comp, "time": med, "times": times, "iterations": int(it),
               "evaluations": int(it), "status": "converged" if res <= tol else "max_steps",
               "residual": res, "n_dof": model.n_free,
               "error": prof.error(R, "full" if full else "linear"),
               "peak_rss_mb": _bench.peak_rss_mb()}
        if full:
            row["error_vs_linear"] = prof.error(R, "linear")
        _emit(row)
        done.append((tol, row["error"]))
        _more(group, done, k, len(tols), tols)


def _lammps_module():
    """The lammps Python module; its wheel links libmpi.so.12 (pip package ``mpich``)."""
    import ctypes

    for d in (os.path.join(sys.prefix, "lib"), "/usr/lib/x86_64-linux-gnu"):
        p = os.path.join(d, "libmpi.so.12")
        if os.path.exists(p):
            ctypes.CDLL(p, ctypes.RTLD_GLOBAL)
            break
    from lammps import lammps

    return lammps


def lammps_minimizer(lammps, lat, F: float, title: str = ""):
    """LAMMPS set-up of the lattice ``lat``'s full harmonic springs (bond types by length
    class, the floor held, the point load ``F`` as an ``addforce`` fix, ``min_style cg``):
    returns ``once(tol) -> (setup s, minimize s, fmax / F, iterations, R_z / F)``, each call
    a fresh LAMMPS instance minimising to ``fnorm <= tol * F``."""
    import numpy as np

    pos = np.asarray(lat.positions)
    N, D = pos.shape
    bonds = np.asarray(lat.bonds)
    length = np.linalg.norm(pos[bonds[:, 0]] - pos[bonds[:, 1]], axis=1)
    # bond types by length class; rest length = the exact mean length of the class (a
    # rounded r0 prestresses the springs: 1e-9 of sqrt(2) was a 5e-4 error on 41x41x20)
    _, btype = np.unique(np.round(length, 9), return_inverse=True)
    r0s = np.array([length[btype == t].mean() for t in range(btype.max() + 1)])
    assert np.max(np.abs(length - r0s[btype])) < 1e-12
    floor = np.flatnonzero(np.asarray(lat.row) == 0)
    load = int(lat.load_index)
    tmp = tempfile.mkdtemp(prefix="lmp_")
    data = os.path.join(tmp, "lattice.data")
    lo, hi = pos.min(0) - 5.0, pos.max(0) + 5.0
    with open(data, "w") as fh:
        fh.write(f"jaxlattice {title}\n\n{N} atoms\n{len(bonds)} bonds\n1 atom types\n"
                 f"{len(r0s)} bond types\n\n{lo[0]} {hi[0]} xlo xhi\n{lo[1]} {hi[1]} ylo yhi\n")
        fh.write(f"{lo[2]} {hi[2]} zlo zhi\n" if D == 3 else "-0.5 0.5 zlo zhi\n")
        fh.write("\nMasses\n\n1 1.0\n\nAtoms # bond\n\n")
        p3 = np.zeros((N, 3))
        p3[:, :D] = pos
        np.savetxt(fh, np.column_stack([np.arange(1, N + 1), np.ones(N), np.ones(N), p3]),
                   fmt="%d %d %d %.17g %.17g %.17g")
        fh.write("\nBonds\n\n")
        np.savetxt(fh, np.column_stack([np.arange(1, len(bonds) + 1), btype + 1, bonds + 1]),
                   fmt="%d")
    vert = ("0.0 %r 0.0" if D == 2 else "0.0 0.0 %r") % (-F)
    setup = (["units lj", f"dimension {D}", "boundary f f f" if D == 3 else "boundary f f p",
              "atom_style bond", "atom_modify map array sort 0 0", f"read_data {data}",
              "pair_style zero 1.0", "pair_coeff * *", "bond_style harmonic"]
             + [f"bond_coeff {t + 1} 0.5 {r0:.17g}" for t, r0 in enumerate(r0s)]  # K = k/2
             + ["special_bonds lj/coul 1 1 1", "neighbor 0.3 bin", "comm_modify cutoff 3.0",
                "group floor id " + " ".join(str(i + 1) for i in floor),
                f"group top id {load + 1}", "fix hold floor setforce 0.0 0.0 0.0",
                f"fix load top addforce {vert}", "fix_modify load energy yes",
                "thermo_style custom step pe fnorm fmax", "min_style cg"]
             + (["fix e2d all enforce2d"] if D == 2 else []))

    def once(tol):
        lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        t = time.perf_counter()
        for c in setup:
            lmp.command(c)
        t_setup = time.perf_counter() - t
        t = time.perf_counter()
        # ftol: 2-norm of the global force vector (absolute) <= tol * F  (bounds max-norm)
        lmp.command(f"minimize 0.0 {tol * F:.6g} 10000000 100000000")
        t_min = time.perf_counter() - t
        fmax = float(lmp.get_thermo("fmax")) / F
        it = int(lmp.extract_global("ntimestep"))
        lmp.command("unfix hold")
        lmp.command("unfix load")
        lmp.command("run 0")
        f = np.array(lmp.numpy.extract_atom("f")[:N])
        ids = np.array(lmp.numpy.extract_atom("id")[:N])
        lmp.close()
        ff = np.zeros((N, 3))
        ff[ids - 1] = f
        R = -ff[floor, D - 1] / F
        return t_setup, t_min, fmax, it, R

    return once


def worker_lammps(size, lattice, ref_path, repeat, long_run, cap, group):
    """LAMMPS ``minimize`` (min_style cg) on full harmonic springs at load FULL_LOAD."""
    try:
        lammps = _lammps_module()
        lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"]).close()
    except (ImportError, OSError) as err:
        _emit({"solver": group["solver"], "status": f"skipped: lammps unavailable ({err})"})
        return
    import numpy as np

    import jaxlattice as jl

    prof = Profile(ref_path)
    scene = jl.load_scene(scene_dict(lattice, full=True))
    lat = jl.build_model(scene)[1]
    D = np.asarray(lat.positions).shape[1]
    once = lammps_minimizer(lammps, lat, FULL_LOAD, str(size))

    tols = list(group["tols"])
    done, last, t_start = [], 0.0, time.perf_counter()
    k = 0
    while k < len(tols):
        tol = tols[k]
        k += 1
        base = {"solver": group["solver"], "tol": tol, "dtype": "float64"}
        if not _budget_ok(t_start, cap, last):
            _emit({**base, "status": "skipped: time cap"})
            continue
        t_setup, first, fmax, it, R = once(tol)
        med, times = _timed_runs(lambda tol=tol: once(tol)[1], repeat, long_run, first)
        last = sum(times) + repeat * t_setup
        row = {**base, "compile": t_setup, "time": med, "times": times, "iterations": it,
               "status": "converged" if fmax <= tol else "stalled", "residual": fmax,
               "n_dof": int(np.sum(np.asarray(lat.row) != 0) * D),
               "error": prof.error(R, "full"), "error_vs_linear": prof.error(R, "linear"),
               "peak_rss_mb": _bench.peak_rss_mb()}
        _emit(row)
        done.append((tol, row["error"]))
        _more(group, done, k, len(tols), tols)


def worker_stress(size, lattice, ref_path, repeat, long_run, cap, group):
    """Coarse-grained stress with the kernel cut-off against the full sum: a line just
    above the floor (sigma_zz) and a bulk grid around the load."""
    import jax
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.fields import _coarse_grain as cg
    eq = jl.solve(jl.load_scene(scene_dict(lattice, {"method": "linear"})))
    r_i, r_j, f = (np.asarray(a) for a in eq.bond_geometry())
    pos = np.asarray(eq.positions)
    load = np.asarray(eq.load_position)
    D = pos.shape[1]
    dz = (math.sqrt(3) / 2 if D == 2 else 1.0) / 2  # half a row above the floor
    half = min(20, int(pos[:, 0].max() // 2))
    if D == 2:
        xs = np.arange(-half, half + 0.5, 0.5) + load[0]
        floor_pts = np.stack([xs, np.full_like(xs, dz)], -1)
        g = cg.grid_points(load[0] - half, load[0] + half, 0.0, load[1], 2 * half + 1, 11)
    else:
        floor_pts = np.asarray(cg.plane_points(load[0] - 10, load[0] + 10, load[1] - 10,
                                               load[1] + 10, dz, 21, 21)).reshape(-1, 3)
        g = cg.grid_points_3d(load[0] - 6, load[0] + 6, load[1] - 6, load[1] + 6, 0.0,
                              load[2], 13, 13, 6)
    bulk_pts = np.asarray(g).reshape(-1, D)

    def timed(fn):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        first = time.perf_counter() - t
        med, times = _timed_runs(lambda: _t(fn), repeat, long_run, first)
        return out, first, med, times

    def _t(fn):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        return time.perf_counter() - t

    sets = (("floor line", floor_pts), ("bulk grid", bulk_pts))
    for where, pts in sets[:group.get("sets", 2)]:
        full, first_full, t_full, times_full = timed(
            lambda pts=pts: cg.stress_from_bonds(pts, r_i, r_j, f, 1.0, None))
        full = np.asarray(full)
        _emit({"solver": f"stress full sum ({where})", "cutoff": None, "points": len(pts),
               "n_bonds": len(f), "compile": first_full - t_full, "time": t_full,
               "times": times_full, "error": 0.0, "status": "ok",
               "peak_rss_mb": _bench.peak_rss_mb()})
        for c in group["cutoffs"]:
            t = time.perf_counter()
            cells = cg.bond_cells(r_i, r_j, w=1.0, cutoff=c)
            t_cells = time.perf_counter() - t
            out, first, med, times = timed(
                lambda pts=pts, c=c, cells=cells: cg.stress_from_bonds(
                    pts, r_i, r_j, f, 1.0, c, cells=cells))
            out = np.asarray(out)
            zz = (Ellipsis, D - 1, D - 1)
            _emit({"solver": f"stress cut-off ({where})", "cutoff": c, "points": len(pts),
                   "n_bonds": len(f), "compile": first - med, "cells_build": t_cells,
                   "time": med, "times": times, "speedup": t_full / med,
                   "error": float(np.max(np.abs(out - full)) / np.max(np.abs(full))),
                   "error_zz": float(np.max(np.abs(out[zz] - full[zz]))
                                     / np.max(np.abs(full[zz]))),
                   "status": "ok", "peak_rss_mb": _bench.peak_rss_mb()})


FIRST_CALL = r"""
import json, os, sys, time
t0 = time.perf_counter()
import jax
cache = sys.argv[1]
if cache != "none":
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
import jaxlattice as jl
t1 = time.perf_counter()
over = {} if sys.argv[2] == "default" else {"method": sys.argv[2]}
eq = jl.solve("paper-fig1", **over)
t2 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "first_call": t2 - t1, "compile": eq.timings["compile"],
                  "solve": eq.timings["solve"], "status": eq.status,
                  "method": over.get("method", "auto (scene default: linear)")}))
"""


def first_call_rows(methods=("default", "linear", "cg"),
                    caches=("none", "cold", "warm")) -> list[dict]:
    """First jl.solve on the paper scene in fresh interpreters: no cache, a cold persistent
    cache (first process to use it), a warm one (a second process)."""
    rows = []
    for method in methods:
        cache = tempfile.mkdtemp(prefix="jaxcache_")
        for label, arg in (("no cache", "none"), ("persistent cache, cold", cache),
                           ("persistent cache, warm", cache))[:len(caches)]:
            res = subprocess.run([sys.executable, "-c", FIRST_CALL, arg, method],
                                 capture_output=True, text=True, check=True)
            r = json.loads(res.stdout.strip().splitlines()[-1])
            r["cache"] = label
            rows.append(r)
    return rows


WORKERS = {"reference": worker_reference, "spsolve": worker_spsolve, "lib": worker_lib,
           "lbfgsb": worker_lbfgsb, "fire": worker_fire, "lammps": worker_lammps,
           "stress": worker_stress}


def run_group(size, group, ref_path, a) -> list[dict]:
    """One group in a subprocess; a group cut by the hard time limit keeps its rows."""
    args = [size, SIZES[size], ref_path, a.repeat, a.long_run]
    if group["kind"] not in ("reference", "spsolve"):
        args += [a.cap, group]
    t = time.perf_counter()
    if a.inprocess:
        global _SINK
        _SINK = []
        WORKERS[group["kind"]](*json.loads(json.dumps(args)))
        rows, _SINK = _SINK, None
        for r in rows:
            r["size"] = size
        return rows
    cmd = [sys.executable, os.path.abspath(__file__), "--worker",
           json.dumps([group["kind"], *args])]
    try:
        limit = group.get("timeout") or 1.5 * a.cap + 60
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=limit)
        out, err, note = res.stdout, res.stderr, None
        if res.returncode:
            note = f"failed (exit {res.returncode}): " + err.strip().splitlines()[-1][:300]
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        note = f"skipped: time cap ({limit:.0f} s)"
    rows = [json.loads(line[4:]) for line in out.splitlines() if line.startswith("ROW ")]
    if note:
        label = group.get("solver", group["kind"])
        rows.append({"solver": label, "status": note})
    for r in rows:
        r["size"] = size
        r.setdefault("group_wall", time.perf_counter() - t)
    return rows


# ------------------------------------------------------------------------------ report


def interpolated_time(rows, target=TARGET):
    """Time to reach ``target`` error on a solver's curve: (first measured time with error
    <= target, log-log interpolation between the bracketing points)."""
    pts = sorted((r["time"], r["error"]) for r in rows
                 if r.get("time") is not None and r.get("error") is not None
                 and math.isfinite(r["error"]))
    if not pts:
        return None, None
    ok = [t for t, e in pts if e <= target]
    if not ok:
        return None, None
    t_ok = min(ok)
    best = None
    for (t1, e1), (t2, e2) in zip(pts, pts[1:], strict=False):
        if e1 > target >= e2 and e2 > 0 and t2 > t1:
            s = (math.log(target) - math.log(e1)) / (math.log(e2) - math.log(e1))
            best = math.exp(math.log(t1) + s * (math.log(t2) - math.log(t1)))
            break
    return t_ok, best if best is not None else t_ok


def analyse(rows, sizes, first_calls) -> dict:
    """Targets and recommendations from the numbers."""
    out = {"targets": {}, "equal_accuracy": [], "recommendations": {}}
    by = lambda size, solver: [r for r in rows if r.get("size") == size
                               and r.get("solver") == solver and "time" in r]
    lin_target = []
    for size in sizes:
        refs = {name: by(size, name) for name in ("scipy spsolve (assembly incl.)",
                                                  "scipy + CHOLMOD (assembly incl.)")}
        t_sp = refs["scipy spsolve (assembly incl.)"]
        t_ch = refs["scipy + CHOLMOD (assembly incl.)"]
        t_sp = t_sp[0]["time"] if t_sp else None
        t_ch = t_ch[0]["time"] if t_ch else None
        sp_bound = None  # spsolve cut by its time limit: a lower bound of its time
        for r in rows:
            if (r.get("size") == size and r.get("solver") == "spsolve"
                    and "time cap (" in str(r.get("status"))):
                sp_bound = float(str(r["status"]).split("(")[1].split(" s")[0])
        # the default path of a linear scene: method = "auto" -> the sparse direct solve
        # (CHOLMOD when installed); plain L-BFGS at the default tol 1e-8 for comparison
        default = by(size, "linear (CHOLMOD)")
        plain = [r for r in by(size, "lbfgs") if r["tol"] == 1e-8]
        lib = [r for r in rows if r.get("size") == size and "time" in r
               and r.get("dtype") == "float64" and r.get("error") is not None
               and r["error"] <= 1e-8 and "full" not in r["solver"]
               and not r["solver"].startswith(("scipy", "jax-md", "LAMMPS", "stress"))]
        best = [min(lib, key=lambda r: r["time"])] if lib else []
        entry = {"size": size, "scipy_spsolve": t_sp, "scipy_spsolve_lower_bound": sp_bound,
                 "scipy_cholmod": t_ch}
        for name, rs in (("default (auto = linear)", default),
                         ("lbfgs tol 1e-8 (no precond.)", plain),
                         ("fastest library path to 1e-8", best)):
            if rs:
                r = rs[0]
                if t_sp:
                    meets = r["error"] <= 1e-8 and r["time"] <= 2 * t_sp
                else:  # spsolve took longer than its limit
                    meets = bool(sp_bound) and r["error"] <= 1e-8 and r["time"] <= 2 * sp_bound
                entry[name] = {"solver": r["solver"], "tol": r.get("tol"), "time": r["time"],
                               "error": r["error"],
                               "ratio_spsolve": r["time"] / t_sp if t_sp else None,
                               "ratio_cholmod": r["time"] / t_ch if t_ch else None,
                               "meets": bool(meets)}
        lin_target.append(entry)
        # equal accuracy TARGET
        eqa = {"size": size}
        for solver in ("lbfgs", "optax.lbfgs", "lbfgs precond", "lbfgs factor", "lbfgs/jaxopt",
                       "cg", "cg multigrid", "lbfgs multigrid", "scipy L-BFGS-B",
                       "jax-md FIRE", "lbfgs full springs", "optax.lbfgs full springs",
                       "lbfgs factor full springs", "lbfgs multigrid full springs",
                       "jax-md FIRE full springs", "LAMMPS minimize cg (full springs)"):
            t_ok, t_int = interpolated_time(by(size, solver))
            eqa[solver] = {"first_measured": t_ok, "interpolated": t_int}
        for solver in ("lbfgs factor", "lbfgs factor full springs"):
            # the same rows timed with the per-lattice set-up (pattern, ordering) kept
            kept = [{**r, "time": r["time_pattern_cached"]} for r in by(size, solver)
                    if r.get("time_pattern_cached") is not None]
            t_ok, t_int = interpolated_time(kept)
            eqa[solver + " (set-up kept)"] = {"first_measured": t_ok, "interpolated": t_int}
        ref = {"plain": (eqa["lbfgs"]["interpolated"],
                         eqa["lbfgs full springs"]["interpolated"]),
               "factor": (eqa["lbfgs factor"]["interpolated"],
                          eqa["lbfgs factor full springs"]["interpolated"]),
               "multigrid": (eqa["lbfgs multigrid"]["interpolated"],
                             eqa["lbfgs multigrid full springs"]["interpolated"]),
               "kept": (eqa["lbfgs factor (set-up kept)"]["interpolated"],
                        eqa["lbfgs factor full springs (set-up kept)"]["interpolated"])}
        for solver, full in (("jax-md FIRE", 0), ("scipy L-BFGS-B", 0),
                             ("jax-md FIRE full springs", 1),
                             ("LAMMPS minimize cg (full springs)", 1)):
            t = eqa[solver]["interpolated"]
            for key, name in (("plain", "speedup_of_lbfgs"), ("factor", "speedup_of_factor"),
                              ("multigrid", "speedup_of_multigrid"),
                              ("kept", "speedup_of_factor_kept")):
                r = ref[key][full]
                eqa[solver][name] = t / r if (t and r) else None
        out["equal_accuracy"].append(eqa)
    out["targets"]["linear_default_within_2x_scipy"] = lin_target
    out["targets"]["first_call"] = first_calls
    # recommendations: fastest library configuration per kind of scene and accuracy
    rec = {}
    for size in sizes:
        lib = [r for r in rows if r.get("size") == size and "time" in r
               and r.get("error") is not None and not r["solver"].startswith(("scipy", "jax-md",
                                                                              "LAMMPS", "stress"))]
        def fastest(pred, lib=lib):
            c = [r for r in lib if pred(r)]
            return min(c, key=lambda r: r["time"]) if c else None
        pick = {}
        for acc in (1e-4, 1e-6, 1e-8):
            r = fastest(lambda r, acc=acc: r["dtype"] == "float64" and "full" not in r["solver"]
                        and r["error"] <= acc)
            pick[f"linear, error <= {acc:g}"] = r and (r["solver"], r["tol"], r["time"],
                                                        r["error"])
            r = fastest(lambda r, acc=acc: "full" in r["solver"] and r["error"] <= acc)
            pick[f"full springs, error <= {acc:g}"] = r and (r["solver"], r["tol"], r["time"],
                                                              r["error"])
        r = fastest(lambda r: r["dtype"] == "float32" and "linear" not in r["solver"]
                    and r["error"] <= 1e-3)
        pick["float32 pure JAX, error <= 1e-3"] = r and (r["solver"], r["tol"], r["time"],
                                                         r["error"])
        rec[size] = pick
    out["recommendations"] = rec
    return out


def make_plot(rows, sizes, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sizes), figsize=(max(11.0, 6.0 * len(sizes)), 7.0),
                             squeeze=False)
    solvers = []
    for r in rows:
        if ("time" in r and r.get("error") is not None and not r["solver"].startswith("stress")
                and r["solver"] not in solvers):
            solvers.append(r["solver"])
    cmap = plt.get_cmap("tab20")
    markers = "os^vD<>phX*P8dH+x"
    style = {s: (cmap(i % 20), markers[i % len(markers)]) for i, s in enumerate(solvers)}
    for ax, size in zip(axes[0], sizes, strict=True):
        for s in solvers:
            # in order of tolerance (the knob), loosest first
            pts = sorted((-(r.get("tol") or 0.0), r["time"], max(r["error"], 1e-16))
                         for r in rows
                         if r.get("size") == size and r.get("solver") == s and "time" in r
                         and r.get("error") is not None and math.isfinite(r["error"]))
            if not pts:
                continue
            c, m = style[s]
            ls = "--" if ("full" in s or "LAMMPS" in s) else "-"
            ax.plot([p[1] for p in pts], [p[2] for p in pts], ls, color=c, marker=m, label=s,
                    ms=5)
        ax.axhline(TARGET, color="0.6", lw=0.8, ls=":")
        ax.axhline(1e-8, color="0.6", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("run time (s, median; compile excluded)")
        ax.set_ylabel("relative floor-profile error (w = 1)")
        ax.set_title(size)
        ax.grid(True, which="major", alpha=0.3)
    h, lab = [], []
    for ax in axes[0]:
        for hh, ll in zip(*ax.get_legend_handles_labels(), strict=True):
            if ll not in lab:
                h.append(hh)
                lab.append(ll)
    ncol = 4
    fig.legend(h, lab, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle("Floor-profile error against run time, one curve per solver (points: "
                 "tolerances).\nDashed: full springs at load 1e-3 vs the full-spring reference. "
                 "Errors below 1e-16 drawn at 1e-16.", fontsize=9)
    fig.tight_layout(rect=(0, 0.03 * math.ceil(len(lab) / ncol) + 0.01, 1, 0.93))
    paths = []
    for ext in ("png", "pdf"):
        p = os.path.join(out_dir, f"speed_accuracy.{ext}")
        fig.savefig(p, dpi=110)
        paths.append(p)
    plt.close(fig)
    return paths


def _fmt_t(t):
    return "" if t is None else (f"{t:.3g}")


def markdown(rows, sizes, analysis, first_calls, notes) -> str:
    cols = [("solver", "solver", ""), ("tol", "tol", ".0e"), ("compile", "compile (s)", ".2f"),
            ("time", "run median (s)", ".4g"),
            ("time_pattern_cached", "set-up kept (s)", ".4g"), ("runs", "runs", "d"),
            ("iterations", "iter.", "d"), ("status", "status", ""),
            ("error", "floor-profile error", ".1e"), ("error_vs_linear", "vs linear ref", ".1e"),
            ("peak_rss_mb", "peak RSS (MB)", ".0f")]
    parts = ["Floor-profile error: max |p - p_ref| / max |p_ref|, p = floor reactions smeared "
             "with the w = 1 kernel at the floor particles; p_ref from an independent "
             "assembly + CHOLMOD solve (float64). Full-spring rows (load 1e-3, per unit load) "
             "are compared with the converged full-spring solution, and with the linear "
             "reference in 'vs linear ref'. Run time excludes compilation (JAX) or set-up "
             "(LAMMPS: read_data, fixes); the library's host solves (linear, L-BFGS factor) "
             "run cold: sparsity pattern, ordering and factorisation in every run, and in "
             "'set-up kept' with the pattern and ordering kept (built once per lattice, "
             "while compiling). 'runs' = number of timed runs (1 when one run took "
             "longer than the long-run threshold). Peak RSS: the subprocess that ran the "
             "solver's ladder.", ""]
    parts += [f"- {n}" for n in notes] + [""]
    for size in sizes:
        sr = [dict(r, runs=len(r.get("times", [])) or None) for r in rows
              if r.get("size") == size and not r.get("solver", "").startswith("stress")]
        parts.append(f"## {size}\n")
        parts.append(_bench.md_table(sr, cols))
        st = [r for r in rows if r.get("size") == size and r.get("solver", "").startswith(
            "stress")]
        if st:
            parts.append(f"\nCoarse-grained stress (w = 1), {size}: cut-off engine vs full "
                         "sum (error relative to the peak |sigma| of the full sum):\n")
            parts.append(_bench.md_table(st, [
                ("solver", "evaluation", ""), ("points", "points", "d"),
                ("cutoff", "cut-off / w", ".1f"), ("time", "time (s)", ".4g"),
                ("speedup", "speed-up", ".1f"), ("cells_build", "cells build (s)", ".3f"),
                ("error", "error (all comp.)", ".1e"), ("error_zz", "error sigma_zz", ".1e")]))
        parts.append("")
    parts.append(f"## Equal accuracy: time to a floor-profile error of {TARGET:g}\n")
    parts.append("Interpolated log-log between the two measured points that bracket the "
                 "target on each solver's curve (in brackets: the fastest measured point "
                 "that meets it). 'peer / L-BFGS' = the peer's time / L-BFGS (the library's "
                 "default engine, no preconditioner) time at the same accuracy on the same "
                 "energy (linear energy, or full springs); 'peer / L-BFGS factor' = the "
                 "same against L-BFGS preconditioned by the factorised linear stiffness "
                 "(`precondition = "
                 "\"factor\"`, factorisation included in every timed run); 'peer / L-BFGS "
                 "multigrid' = against L-BFGS with the multigrid V-cycle as H_0 (3D only, "
                 "`precondition = \"multigrid\"`, memory 3, hierarchy built in every timed "
                 "run); 'peer / L-BFGS factor, set-up kept' = against the same L-BFGS "
                 "factor rows timed with the per-lattice set-up kept (sparsity pattern and "
                 "fill-reducing ordering, which `jl.solve` builds while compiling; the numeric "
                 "factorisation stays in every run), the counterpart of the peers' run "
                 "times, which exclude compilation (jax-md) and read_data, bonds and fixes "
                 "(LAMMPS); the target asks for >= 3.\n")
    eq_rows = []
    for e in analysis["equal_accuracy"]:
        for solver, v in e.items():
            if solver == "size" or v["interpolated"] is None and v["first_measured"] is None:
                continue
            eq_rows.append({"size": e["size"], "solver": solver,
                            "t": f"{_fmt_t(v['interpolated'])} [{_fmt_t(v['first_measured'])}]",
                            "x": v.get("speedup_of_lbfgs"), "xf": v.get("speedup_of_factor"),
                            "xm": v.get("speedup_of_multigrid"),
                            "xk": v.get("speedup_of_factor_kept")})
    parts.append(_bench.md_table(eq_rows, [("size", "size", ""), ("solver", "solver", ""),
                                           ("t", "time to 1e-6 (s)", ""),
                                           ("x", "peer / L-BFGS", ".2f"),
                                           ("xf", "peer / L-BFGS factor", ".2f"),
                                           ("xm", "peer / L-BFGS multigrid", ".2f"),
                                           ("xk", "peer / L-BFGS factor, set-up kept",
                                            ".2f")]))
    parts.append("\n## Target: linear scenes, 1e-8 floor accuracy within 2x the scipy sparse "
                 "direct solve (assembly included)\n")
    trow = []
    for e in analysis["targets"]["linear_default_within_2x_scipy"]:
        for name in ("default (auto = linear)", "lbfgs tol 1e-8 (no precond.)",
                     "fastest library path to 1e-8"):
            if name in e:
                v = e[name]
                sp = e["scipy_spsolve"]
                if sp is None and e.get("scipy_spsolve_lower_bound"):
                    sp = f"> {e['scipy_spsolve_lower_bound']:.0f} (cut)"
                else:
                    sp = _fmt_t(sp)
                path = name if name != "fastest library path to 1e-8" else (
                    f"fastest: {v['solver']} tol {v['tol']:.0e}")
                trow.append({"size": e["size"], "path": path, "time": v["time"],
                             "error": v["error"], "sp": sp,
                             "r": v["ratio_spsolve"], "ch": e["scipy_cholmod"],
                             "rc": v["ratio_cholmod"], "ok": "met" if v["meets"] else "NOT met"})
    parts.append(_bench.md_table(trow, [
        ("size", "size", ""), ("path", "path", ""), ("time", "time (s)", ".4g"),
        ("error", "error", ".1e"), ("sp", "scipy spsolve (s)", ""),
        ("r", "/ spsolve", ".2f"), ("ch", "scipy+CHOLMOD (s)", ".4g"),
        ("rc", "/ CHOLMOD", ".2f"), ("ok", "target", "")]))
    parts.append("\n## Target: first call on the paper scene (41x15), compile included, < 2 s\n")
    parts.append("Fresh interpreter per row; 'first call' = the first `jl.solve('paper-fig1')` "
                 "(build, compile, solve), import of jax + jaxlattice excluded (given apart).\n")
    parts.append(_bench.md_table(first_calls, [
        ("method", "method", ""), ("cache", "compilation cache", ""),
        ("import", "import (s)", ".2f"), ("first_call", "first call (s)", ".2f"),
        ("compile", "of which compile (s)", ".2f"), ("solve", "solve (s)", ".4f")]))
    parts.append("\n## Fastest library configuration per kind of scene (from the rows above)\n")
    rrows = []
    for size, pick in analysis["recommendations"].items():
        for kind, v in pick.items():
            if v:
                rrows.append({"size": size, "kind": kind, "solver": v[0], "tol": v[1],
                              "time": v[2], "error": v[3]})
    parts.append(_bench.md_table(rrows, [
        ("size", "size", ""), ("kind", "scene / accuracy", ""), ("solver", "fastest", ""),
        ("tol", "tol", ".0e"), ("time", "time (s)", ".4g"), ("error", "error", ".1e")]))
    return "\n".join(parts)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="41x15, 41x40, 3D 21x21x5 only")
    p.add_argument("--smoke", action="store_true",
                   help="smallest configuration only, in one process (tests)")
    p.add_argument("--out", default=_bench.RESULTS, help="output folder")
    p.add_argument("--repeat", type=int, default=3, help="timed runs per configuration")
    p.add_argument("--long-run", type=float, default=20.0,
                   help="a run longer than this (s) is timed once")
    p.add_argument("--cap", type=float, default=240.0, help="time cap per group (s)")
    p.add_argument("--sizes", nargs="*", help="subset of sizes (names as in SIZES)")
    p.add_argument("--only", nargs="*", help="run only these groups (solver names)")
    p.add_argument("--merge", help="results JSON to merge the new rows into (replacing the "
                   "rows of the same size and solver; first-call rows kept)")
    p.add_argument("--ref-dir", help="folder with reference .npz files from an earlier run")
    p.add_argument("--render", help="only rewrite the outputs from this results JSON")
    p.add_argument("--first-call", action="store_true",
                   help="with --merge: measure the first-call rows again")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.render:
        with open(a.render) as fh:
            old = json.load(fh)
        write_outputs(old, old["rows"], old["sizes"], old["first_call"], old["notes"], a.out)
        return
    if a.worker:
        kind, *rest = json.loads(a.worker)
        import warnings

        warnings.simplefilter("ignore")
        WORKERS[kind](*rest)
        return
    mode = "smoke" if a.smoke else ("quick" if a.quick else "full")
    a.inprocess = mode == "smoke"  # one process: fast, but peak RSS is cumulative
    if a.inprocess:
        import warnings

        warnings.simplefilter("ignore")
    sizes = a.sizes or {"smoke": SMOKE, "quick": QUICK, "full": FULL}[mode]
    os.makedirs(a.out, exist_ok=True)
    tmp = a.ref_dir or tempfile.mkdtemp(prefix="speed_accuracy_")
    t0 = time.perf_counter()
    rows, notes = [], []
    for size in sizes:
        ref_path = os.path.join(tmp, f"ref_{size.replace(' ', '_')}.npz")
        groups = plan(size, mode)
        if a.only:
            groups = [g for g in groups if g.get("solver", g["kind"]) in a.only]
        if not os.path.exists(ref_path):
            groups = [{"kind": "reference"}] + groups
        for g in groups:
            print(f"[{time.perf_counter() - t0:7.1f} s] {size}: "
                  f"{g.get('solver', g['kind'])}", flush=True)
            new = run_group(size, g, ref_path, a)
            rows += new
            for r in new:
                if str(r.get("status", "")).startswith(("skipped", "failed")):
                    notes.append(f"{size}, {r['solver']} (tol {r.get('tol')}): {r['status']}")
            if g["kind"] == "reference" and not os.path.exists(ref_path):
                raise RuntimeError(f"reference failed for {size}: {new}")
    payload = {"machine": _bench.machine(), "mode": mode, "sizes": sizes,
               "target_error": TARGET, "full_load": FULL_LOAD,
               "load_average": os.getloadavg(), "wall_s": time.perf_counter() - t0}
    if a.merge:
        with open(a.merge) as fh:
            old = json.load(fh)
        redo = {(r["size"], r["solver"]) for r in rows}
        redo |= {(r["size"], "spsolve" if r["solver"].startswith("scipy spsolve") else
                  r["solver"]) for r in rows}
        kept = [r for r in old["rows"] if (r.get("size"), r.get("solver")) not in redo]
        rows = kept + rows
        notes = [n for n in old["notes"]
                 if not any(n.startswith(f"{sz}, {sv} ") for sz, sv in redo)] + notes
        first_calls = (first_call_rows(("default", "lbfgs", "linear", "cg")) if a.first_call
                       else old["first_call"])
        payload.update(mode=old["mode"], sizes=old["sizes"],
                       wall_s=old["wall_s"] + payload["wall_s"],
                       merged=old.get("merged", []) + [
                           {"date": time.strftime("%Y-%m-%d %H:%M"), "sizes": sizes,
                            "only": a.only, "wall_s": time.perf_counter() - t0}])
        sizes = old["sizes"]
    elif mode == "smoke":
        first_calls = first_call_rows(("default",), caches=("none",))
    else:
        first_calls = first_call_rows(("default", "lbfgs", "linear", "cg"))
    write_outputs(payload, rows, sizes, first_calls, notes, a.out)


def write_outputs(payload, rows, sizes, first_calls, notes, out_dir) -> None:
    """Analysis, JSON, markdown and plots."""
    analysis = analyse(rows, sizes, first_calls)
    payload = {**payload, "rows": rows, "first_call": first_calls, "analysis": analysis,
               "notes": notes}
    table = markdown(rows, sizes, analysis, first_calls, notes)
    jp = os.path.join(out_dir, "speed_accuracy.json")
    mp = os.path.join(out_dir, "speed_accuracy.md")
    with _bench.atomic_open(jp) as fh:
        json.dump(payload, fh, indent=1, default=str)
    m = payload["machine"]
    la = ", ".join(f"{x:.1f}" for x in payload["load_average"])
    merged = "".join(f" Rerun and merged on {x['date']}: {', '.join(x['only'] or ['all'])} "
                     f"on {', '.join(x['sizes'])}." for x in payload.get("merged", []))
    with _bench.atomic_open(mp) as fh:
        fh.write(f"# speed_accuracy\n\nMachine: {m['cpu']}, {m['cores']} cores, {m['device']}, "
                 f"jax {m['jax']}. Date: {time.strftime('%Y-%m-%d')}. Mode: {payload['mode']}. "
                 f"Load average at the end: {la} (shared machine: timings are noisy). Total "
                 f"wall time {payload['wall_s']:.0f} s.{merged}\n\n{table}\n")
    plots = make_plot(rows, sizes, out_dir)
    print(table)
    print("wrote", jp, mp, *plots)


if __name__ == "__main__":
    main()
