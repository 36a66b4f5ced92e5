"""Scale: time and peak memory against particle count, and batched sweeps.

Harmonic springs, linear response, unit load on the top middle particle, rough floor:

* 2D triangular lattices up to 1001x400 and 3D simple cubic lattices up to 101x101x40
  (~0.4 M particles, ~1.2 M unknowns), for the linear path (sparse direct, CHOLMOD),
  matrix-free conjugate gradients (tol 1e-8; Jacobi, and in 3D also multigrid-
  preconditioned) and L-BFGS (optax, tol 1e-6);
  each (size, method) in its own subprocess, so that its peak RSS is its own. A run is cut
  at ``--cap`` seconds (or ``--mem-cap`` MB of resident memory) and recorded as
  "skipped: time cap" ("skipped: memory cap"); a method cut at one size is not tried at
  the larger ones. Log-log slopes: least-squares fit of log(time) against log(N) (N =
  particles) over the sizes that finished, per method and dimension. Peak memory at the
  largest size is compared with the 4 GB target.
* a batched sweep: ``jl.sweep`` over 32 values of K2/K1 on a small lattice (one vmapped
  call) against the serial loop of ``jl.solve`` (compiled once), for ``cg`` and ``lbfgs``
  (and ``linear``, whose host callback runs sequentially under vmap), with the largest
  difference between the two.

Run: ``python experiments/scale.py [--quick | --smoke] [--out DIR]``; writes
``DIR/scale.{json,md,png,pdf}`` (default ``experiments/results``).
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

SIZES_2D = [(101, 40), (201, 80), (401, 150), (701, 280), (1001, 400)]
SIZES_3D = [(21, 8), (41, 16), (61, 24), (81, 32), (101, 40)]
QUICK_2D = [(41, 15), (101, 40), (201, 80)]
QUICK_3D = [(11, 5), (21, 8), (31, 12)]
SMOKE_2D = [(21, 8)]
SMOKE_3D = [(5, 3)]
METHODS = [("linear", 1e-10), ("cg", 1e-8), ("lbfgs", 1e-6)]
MEM_TARGET_MB = 4096.0


def lattice_of(dim: int, size: tuple) -> dict:
    if dim == 2:
        return {"kind": "triangular", "width": size[0], "layers": size[1]}
    return {"kind": "cubic", "width": size[0], "depth": size[0], "layers": size[1]}


def label_of(dim: int, size: tuple) -> str:
    return f"{dim}D " + ("x".join(map(str, (size[0], size[1]))) if dim == 2 else
                         f"{size[0]}x{size[0]}x{size[1]}")


def scene_of(lattice: dict, method: str, tol: float) -> dict:
    solver = {"method": method, "tol": tol, "max_steps": 10_000_000}
    if method == "cg multigrid":  # (3D only) CG preconditioned by the multigrid V-cycle
        solver.update(method="cg", precondition="multigrid")
    return {"lattice": lattice, "springs": {"law": "harmonic", "linear": True, "k": 1.0},
            "load": {"force": 1.0}, "boundary": {"floor": "rough"}, "solver": solver}


def methods_for(dim: int, mode: str) -> list:
    """The (method, tol) pairs run at one dimension."""
    if mode == "smoke":
        return METHODS[:2]
    return METHODS + ([("cg multigrid", 1e-8)] if dim == 3 else [])


# ----------------------------------------------------------------------------- workers


def worker_solve(lattice, method, tol, ref_path, repeat, quick_run):
    """One (size, method): build, compile, solve (median of ``repeat`` when a solve takes
    less than ``quick_run`` s, else once); reaction error against the linear solution."""
    import numpy as np

    import jaxlattice as jl
    from jaxlattice.solvers import _direct as sparse

    t = time.perf_counter()
    scene = jl.load_scene(scene_of(lattice, method, tol))
    model, _ = jl.build_model(scene)
    t_build = time.perf_counter() - t
    eq = jl.solve(scene)
    times = [eq.timings["solve"]]
    if times[0] < quick_run:
        for _ in range(repeat - 1):
            sparse.clear_caches()  # time a cold pattern + factorisation, not a cached one
            times.append(jl.solve(scene).timings["solve"])
    R = np.asarray(eq.floor_reaction_z, np.float64)
    err = None
    if method == "linear":
        np.save(ref_path, R)
    elif os.path.exists(ref_path):
        Rref = np.load(ref_path)
        err = float(np.max(np.abs(R - Rref)) / np.max(np.abs(Rref)))
    times.sort()
    return ({"n_particles": int(model.n_particles), "n_dof": int(model.n_free),
                      "n_bonds": int(model.bond_i.shape[0]), "build": t_build,
                      "compile": eq.timings["compile"], "time": times[len(times) // 2],
                      "times": times, "iterations": int(eq.iterations),
                      "status": eq.status, "residual": float(eq.residual),
                      "rel_error_vs_linear": err, "peak_rss_mb": _bench.peak_rss_mb()})


def worker_sweep(lattice, method, tol, n):
    """jl.sweep over n values of K2/K1 against the serial loop (compiled once)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxlattice as jl

    scene = jl.load_scene(scene_of(lattice, method, tol))
    ratios = np.geomspace(0.1, 10.0, n)
    key = "k_oblique" if lattice["kind"] != "cubic" else "k_diagonal"
    out = {"method": method, "tol": tol, "n": n, "lattice": lattice}
    # serial: jl.solve compiles once (same shapes), then n solves
    t = time.perf_counter()
    first = jl.solve(scene, {key: ratios[0]})
    out["serial_compile"] = first.timings["compile"]
    serial = [first.floor_reaction_z]
    t1 = time.perf_counter()
    for r in ratios[1:]:
        serial.append(jl.solve(scene, {key: r}).floor_reaction_z)
    out["serial_first"] = t1 - t
    out["serial_rest"] = time.perf_counter() - t1
    out["serial_per_solve"] = out["serial_rest"] / (n - 1)
    out["serial_total"] = time.perf_counter() - t
    serial = np.asarray(jnp.stack(serial))
    # batched: one vmapped call; the first call compiles
    params = {key: jnp.asarray(ratios)}
    fn = jax.jit(lambda p: jl.sweep(scene, p).floor_reaction_z)
    t = time.perf_counter()
    compiled = fn.lower(params).compile()
    out["sweep_compile"] = time.perf_counter() - t
    times = []
    for _ in range(3):
        t = time.perf_counter()
        batched = jax.block_until_ready(compiled(params))
        times.append(time.perf_counter() - t)
    times.sort()
    out["sweep_run"] = times[1]
    out["sweep_times"] = times
    eqs = jl.sweep(scene, params)
    out["statuses"] = sorted(set(np.asarray(eqs.status).tolist()))
    out["sweep_per_solve"] = out["sweep_run"] / n
    out["speedup_run"] = out["serial_per_solve"] * n / out["sweep_run"]
    out["max_abs_diff"] = float(np.max(np.abs(np.asarray(batched) - serial)))
    out["max_rel_diff"] = out["max_abs_diff"] / float(np.max(np.abs(serial)))
    out["peak_rss_mb"] = _bench.peak_rss_mb()
    return out


# ------------------------------------------------------------------------------ driver


def _rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (MB), from /proc."""
    total = 0.0
    try:
        pids = [pid] + [int(c) for c in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except OSError:
        return 0.0
    for p in pids:
        try:
            for line in open(f"/proc/{p}/status"):
                if line.startswith("VmRSS:"):
                    total += float(line.split()[1]) / 1024.0
        except OSError:
            pass
    return total


WORKERS = {"solve": worker_solve, "sweep": worker_sweep}


def run_capped(args: list, cap: float, mem_cap: float, inprocess: bool = False
               ) -> tuple[dict | None, str | None, float]:
    """Run a worker in a subprocess (in this process when ``inprocess``: no caps, peak RSS
    of this process so far); returns (result, note, peak RSS seen by the parent in MB)."""
    if inprocess:
        kind, *rest = args
        res = WORKERS[kind](*rest)
        return res, None, res.get("peak_rss_mb", 0.0)
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(args)]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        t, peak, note = time.perf_counter(), 0.0, None
        while proc.poll() is None:
            time.sleep(0.2)
            peak = max(peak, _rss_mb(proc.pid))
            if time.perf_counter() - t > cap:
                note = "skipped: time cap"
            elif peak > mem_cap:
                note = "skipped: memory cap"
            if note:
                proc.kill()
                proc.wait()
                return None, f"{note} ({time.perf_counter() - t:.0f} s, {peak:.0f} MB)", peak
        out.seek(0)
        err.seek(0)
        text = out.read()
        if proc.returncode:
            tail = err.read().strip().splitlines()
            return None, f"failed (exit {proc.returncode}): {tail[-1][:300] if tail else ''}", peak
        return json.loads(text.strip().splitlines()[-1]), None, peak


def slope(points: list[tuple[float, float]]) -> float | None:
    """Least-squares slope of log y against log x."""
    pts = [(math.log(x), math.log(y)) for x, y in points if x > 0 and y and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx > 0 else None


def make_plot(rows, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    colours = {"linear": "C0", "cg": "C1", "lbfgs": "C2", "cg multigrid": "C3"}
    for dim, ls in ((2, "-"), (3, "--")):
        for method, _ in methods_for(dim, "full"):
            pts = sorted((r["n_particles"], r["time"], r["peak_rss_mb"]) for r in rows
                         if r["dim"] == dim and r["method"] == method and r.get("time"))
            if not pts:
                continue
            n, t, m = zip(*pts, strict=True)
            lab = f"{method} {dim}D"
            axes[0].plot(n, t, ls, marker="o", color=colours[method], label=lab)
            axes[1].plot(n, m, ls, marker="o", color=colours[method], label=lab)
    axes[1].axhline(MEM_TARGET_MB, color="r", lw=0.8, ls=":", label="4 GB target")
    for ax, yl in zip(axes, ("solve time (s, compile excluded)", "peak RSS (MB)"), strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("particles N")
        ax.set_ylabel(yl)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("Time against size (solid 2D triangular, dashed 3D cubic)")
    axes[1].set_title("Peak memory of the subprocess")
    fig.tight_layout()
    paths = []
    for ext in ("png", "pdf"):
        p = os.path.join(out_dir, f"scale.{ext}")
        fig.savefig(p, dpi=110)
        paths.append(p)
    plt.close(fig)
    return paths


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes only")
    p.add_argument("--smoke", action="store_true",
                   help="smallest configuration only, in one process (tests)")
    p.add_argument("--out", default=_bench.RESULTS, help="output folder")
    p.add_argument("--cap", type=float, default=120.0, help="time cap per run (s)")
    p.add_argument("--mem-cap", type=float, default=8000.0, help="RSS cap per run (MB)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--quick-run", type=float, default=5.0,
                   help="solves shorter than this (s) are repeated --repeat times")
    p.add_argument("--only", nargs="*", help="run only these methods (e.g. 'cg multigrid')")
    p.add_argument("--dims", nargs="*", type=int, default=[2, 3], help="dimensions to run")
    p.add_argument("--merge", help="results JSON whose rows (other sizes/methods) and sweeps "
                                   "to keep; the rows run now replace theirs")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        import warnings

        warnings.simplefilter("ignore")
        kind, *rest = json.loads(a.worker)
        print(json.dumps(WORKERS[kind](*rest)))
        return
    mode = "smoke" if a.smoke else ("quick" if a.quick else "full")
    s2, s3 = {"smoke": (SMOKE_2D, SMOKE_3D), "quick": (QUICK_2D, QUICK_3D),
              "full": (SIZES_2D, SIZES_3D)}[mode]
    inproc = mode == "smoke"  # one process: fast, but peak RSS is cumulative
    if inproc:
        import warnings

        warnings.simplefilter("ignore")
    os.makedirs(a.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="scale_")
    t0 = time.perf_counter()
    rows = []
    for dim, sizes in ((2, s2), (3, s3)):
        if dim not in a.dims:
            continue
        cut = {}
        for size in sizes:
            lattice = lattice_of(dim, size)
            label = label_of(dim, size)
            ref = os.path.join(tmp, f"R_{label.replace(' ', '_')}.npy")
            for method, tol in methods_for(dim, mode):
                if a.only and method not in a.only:
                    continue
                row = {"size": label, "dim": dim, "method": method, "tol": tol}
                print(f"[{time.perf_counter() - t0:7.1f} s] {label} {method}", flush=True)
                if method in cut:
                    row["status"] = f"skipped: {cut[method]} at a smaller size"
                    rows.append(row)
                    continue
                cg_row = next((r for r in rows if r["size"] == label and r["method"] == "cg"),
                              None)
                if (method == "lbfgs" and cg_row and cg_row.get("time")
                        and cg_row["time"] > a.cap / 2.5):
                    # L-BFGS takes 2-3x the CG time at every smaller size: not started
                    row["status"] = (f"skipped: time cap (not run: cg took {cg_row['time']:.0f}"
                                     " s here, L-BFGS takes 2-3x cg)")
                    rows.append(row)
                    cut[method] = "time cap"
                    continue
                if cg_row and cg_row.get("status", "").startswith("skipped") and \
                        method == "lbfgs":
                    row["status"] = "skipped: time cap (cg did not finish here)"
                    rows.append(row)
                    cut[method] = "time cap"
                    continue
                res, note, peak = run_capped(["solve", lattice, method, tol, ref, a.repeat,
                                              a.quick_run], a.cap, a.mem_cap, inproc)
                if res is None:
                    row["status"] = note
                    row["peak_rss_seen_mb"] = peak
                    cut[method] = note.split(" (")[0].replace("skipped: ", "")
                else:
                    row.update(res)
                rows.append(row)
    old = None
    if a.merge:
        with open(a.merge) as fh:
            old = json.load(fh)
        done = {(r["size"], r["method"]) for r in rows}
        rows = [r for r in old["rows"] if (r["size"], r["method"]) not in done] + rows
    # slopes and memory target
    slopes = []
    for dim in (2, 3):
        for method, _ in methods_for(dim, mode):
            pts = [(r["n_particles"], r["time"]) for r in rows
                   if r["dim"] == dim and r["method"] == method and r.get("time")]
            mem = [(r["n_particles"], r["peak_rss_mb"]) for r in rows
                   if r["dim"] == dim and r["method"] == method and r.get("time")]
            slopes.append({"dim": dim, "method": method, "sizes_fitted": len(pts),
                           "time_slope": slope(pts), "memory_slope": slope(mem),
                           "largest_finished": max(pts)[0] if pts else None})
    largest = {}
    for dim, sizes in ((2, s2), (3, s3)):
        lab = label_of(dim, sizes[-1])
        largest[lab] = {r["method"]: {"peak_rss_mb": r.get("peak_rss_mb"),
                                      "status": r.get("status"),
                                      "under_4GB": (r["peak_rss_mb"] < MEM_TARGET_MB
                                                    if r.get("peak_rss_mb") else None)}
                        for r in rows if r["size"] == lab}
    # batched sweep
    sweeps = list(old["sweeps"]) if old else []
    sweep_lat = lattice_of(2, (21, 8) if mode == "smoke" else (41, 15))
    n_sweep = 4 if mode == "smoke" else 32
    for method, tol in (("cg", 1e-10), ("lbfgs", 1e-8), ("linear", 1e-10))[
            :0 if old else (1 if mode == "smoke" else 3)]:
        print(f"[{time.perf_counter() - t0:7.1f} s] sweep {method}", flush=True)
        res, note, _ = run_capped(["sweep", sweep_lat, method, tol, n_sweep], 4 * a.cap,
                                  a.mem_cap, inproc)
        sweeps.append(res if res else {"method": method, "status": note})
    payload = {"machine": _bench.machine(), "mode": mode, "cap_s": a.cap,
               "mem_cap_mb": a.mem_cap, "rows": rows, "slopes": slopes,
               "largest": largest, "memory_target_mb": MEM_TARGET_MB, "sweeps": sweeps,
               "load_average": os.getloadavg(), "wall_s": time.perf_counter() - t0}
    table = _bench.md_table(rows, [
        ("size", "size", ""), ("n_particles", "particles", "d"), ("n_dof", "unknowns", "d"),
        ("method", "method", ""), ("tol", "tol", ".0e"), ("build", "build (s)", ".2f"),
        ("compile", "compile (s)", ".2f"), ("time", "solve (s)", ".4g"),
        ("iterations", "iter.", "d"), ("status", "status", ""),
        ("rel_error_vs_linear", "R_z error vs linear", ".1e"),
        ("peak_rss_mb", "peak RSS (MB)", ".0f")])
    table += ("\n\nSolve time excludes compilation and model build; median of 3 when a solve "
              f"takes < {a.quick_run:g} s, else one run. Cap per run: {a.cap:g} s, "
              f"{a.mem_cap:g} MB.\n\nLog-log slopes (least squares, time ~ N^slope, N = "
              "particles, over the sizes that finished):\n\n")
    table += _bench.md_table(slopes, [
        ("dim", "dim", "d"), ("method", "method", ""), ("sizes_fitted", "sizes", "d"),
        ("time_slope", "time slope", ".2f"), ("memory_slope", "memory slope", ".2f"),
        ("largest_finished", "largest N finished", "d")])
    table += "\n\nPeak memory at the largest sizes against the 4 GB target:\n\n"
    table += _bench.md_table([{"size": s, "method": m, **v} for s, d in largest.items()
                              for m, v in d.items()],
                             [("size", "size", ""), ("method", "method", ""),
                              ("peak_rss_mb", "peak RSS (MB)", ".0f"),
                              ("under_4GB", "< 4 GB", ""), ("status", "status", "")])
    table += (f"\n\nBatched sweep: {n_sweep} values of K2/K1 in [0.1, 10] on "
              f"{sweep_lat['width']}x{sweep_lat['layers']}, `jl.sweep` (one jitted vmapped "
              "call, median of 3 runs) against a serial loop of `jl.solve` (compiled once):\n\n")
    table += _bench.md_table(sweeps, [
        ("method", "method", ""), ("tol", "tol", ".0e"), ("serial_compile", "serial compile (s)",
                                                          ".2f"),
        ("serial_per_solve", "serial per solve (s)", ".4f"),
        ("sweep_compile", "sweep compile (s)", ".2f"), ("sweep_run", "sweep run (s)", ".4f"),
        ("sweep_per_solve", "sweep per solve (s)", ".4f"), ("speedup_run", "speed-up", ".2f"),
        ("max_rel_diff", "max rel. diff", ".1e"), ("status", "status", "")])
    jp = os.path.join(a.out, "scale.json")
    mp = os.path.join(a.out, "scale.md")
    with _bench.atomic_open(jp) as fh:
        json.dump(payload, fh, indent=1, default=str)
    m = payload["machine"]
    la = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    with _bench.atomic_open(mp) as fh:
        fh.write(f"# scale\n\nMachine: {m['cpu']}, {m['cores']} cores, {m['device']}, jax "
                 f"{m['jax']}. Date: {time.strftime('%Y-%m-%d')}. Mode: {mode}. Load average "
                 f"at the end: {la} (shared machine: timings are noisy). Total wall time "
                 f"{payload['wall_s']:.0f} s.\n\n{table}\n")
    plots = make_plot(rows, a.out)
    print(table)
    print("wrote", jp, mp, *plots)


if __name__ == "__main__":
    main()
