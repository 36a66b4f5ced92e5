"""Benchmark of the fitting stack: gradient cost, finite differences, fit times.

Measured (median wall times, float64, CPU):

1. One forward evaluation of the floor-profile loss (solve + smear + weighted squares) on
   the paper-size lattice (41 x 15, linear scene) against one gradient of that loss with
   respect to all spring parameters (K1, K2 and the 15 layer factors: 17 numbers) by
   implicit differentiation. Target: gradient <= 3x forward. Also against central finite
   differences over the 17 parameters (34 forward evaluations), with the agreement of the
   two gradients. Both for the exact sparse "linear" solver and for the iterative L-BFGS
   solver (adjoint by conjugate gradients).
2. Time to fit K2/K1 on the paper-size lattice (data: the lattice at K2/K1 = 2 with 1 %
   noise, 81 points; start 1; amplitude and shift free): first fit (with compilation) and
   a second one on new noise (compiled code reused), steps and time per step.
3. Time per fit step with the continuum forward (anisotropy, 3 thicknesses x 61 points;
   layers, 4 groups), after compilation, and the compilation time.

Run: ``python experiments/bench_fitting.py [--quick]``; writes
``experiments/results/bench_fitting.{json,md}``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench  # noqa: E402

import jaxlattice as jl  # noqa: E402
import jaxlattice.continuum as jc  # noqa: E402
from jaxlattice.fields import smear_reactions  # noqa: E402
from jaxlattice.fitting import data, fit, models  # noqa: E402


def lattice_data(scene, k_ratio, n, seed, noise=0.01):
    eq = jl.solve(scene, {"k_oblique": k_ratio})
    half = scene.lattice.width // 2 - 1
    x = np.linspace(-half, half, n)
    p = np.asarray(jl.floor_profile(eq, x, w=1.0))
    sd = noise * p.max()
    rng = np.random.default_rng(seed)
    return data.make_curve(x, p + rng.normal(0, sd, n), h=eq.height, error=sd, w=1.0), eq


def gradient_benchmark(method: str, repeat: int):
    scene = jl.replace(jl.load_scene("paper-fig1"), solver={"method": method, "tol": 1e-10})
    curve, eq = lattice_data(jl.replace(scene, solver={"method": "linear"}), 2.0, 81, seed=0)
    floor_x = np.asarray(eq.floor_x)
    x, y, e = (jnp.asarray(a) for a in (curve.x, curve.stress, curve.error))
    L = scene.lattice.layers

    def make_loss(sc):
        def loss(p):
            R = jl.floor_reaction_z(sc, {"k_horizontal": p[0], "k_oblique": p[1],
                                         "layer_factors": p[2:]})
            return jnp.sum(((smear_reactions(floor_x, R, x, 1.0) - y) / e) ** 2)
        return loss

    loss = make_loss(scene)

    p0 = jnp.concatenate([jnp.array([1.0, 1.5]), jnp.ones(L)])
    f = jax.jit(loss)
    g = jax.jit(jax.grad(loss))
    jax.block_until_ready(f(p0))
    jax.block_until_ready(g(p0))
    t_f, _ = _bench.median_time(lambda: jax.block_until_ready(f(p0)), repeat)
    t_g, _ = _bench.median_time(lambda: jax.block_until_ready(g(p0)), repeat)
    eps = 1e-5

    def fd():
        out = np.empty(p0.size)
        for i in range(p0.size):
            d = jnp.zeros_like(p0).at[i].set(eps)
            out[i] = (float(f(p0 + d)) - float(f(p0 - d))) / (2 * eps)
        return out

    t_fd, _ = _bench.median_time(fd, max(1, repeat // 5))
    gv, fv = np.asarray(g(p0)), fd()
    agree = float(np.max(np.abs(gv - fv)) / np.max(np.abs(gv)))
    # reference: the gradient with the exact sparse-direct solve (same linear scene)
    exact = np.asarray(jax.grad(make_loss(jl.replace(scene, solver={"method": "linear"})))(p0))
    return {"case": f"41x15 gradient, solver {method}", "n_params": int(p0.size),
            "forward_s": t_f, "gradient_s": t_g, "grad_over_forward": t_g / t_f,
            "fd_s": t_fd, "fd_over_gradient": t_fd / t_g, "fd_evaluations": 2 * int(p0.size),
            "fd_ideal_over_gradient": 2 * int(p0.size) * t_f / t_g,
            "grad_vs_fd_rel": agree,
            "grad_vs_exact_rel": float(np.max(np.abs(gv - exact)) / np.max(np.abs(exact)))}


def lattice_fit_benchmark():
    scene = jl.replace(jl.load_scene("paper-fig1"), solver={"method": "linear"})
    model = models.make_model("anisotropy", "lattice", scene=scene,
                              nuisance=("amplitude", "shift"))
    rows = []
    for run, seed in (("first (compiles)", 1), ("second (warm)", 2)):
        curve, _ = lattice_data(scene, 2.0, 81, seed=seed)
        t = time.perf_counter()
        r = fit([curve], model, progress=False)
        wall = time.perf_counter() - t
        tm = dict(r.timing)
        per_step = (tm["fit"] - tm["compile"]) / max(r.steps - 1, 1)
        rows.append({"case": f"fit K2/K1 on 41x15 lattice, {run}", "wall_s": wall,
                     "compile_s": tm["compile"], "steps": r.steps, "per_step_s": per_step,
                     "covariance_s": tm["covariance"], "status": r.status,
                     "k_ratio": float(r.params["k_ratio"]),
                     "k_ratio_sigma": float(r.uncertainty["k_ratio"])})
    return rows


def continuum_fit_benchmark():
    # data: anisotropic profiles (K2/K1 = 2) with 1 % noise; for the layers model they only
    # serve as something to fit (timing)
    rng = np.random.default_rng(3)
    hs = (6.93, 10.39, 13.86)
    rows = []
    for kind, kw in (("anisotropy", {}), ("layers", {"n_groups": 4, "smoothness": 1.0})):
        model = models.make_model(kind, "continuum", nuisance=("amplitude", "shift",
                                                               "thickness_offset"), **kw)
        for run in ("first (compiles)", "second (warm)"):
            curves = []
            for h in hs:
                x = np.linspace(-2.5 * h, 2.5 * h, 61)
                p = np.asarray(jc.anisotropic_floor_profile(x, h, 2.0, w=1.0))
                sd = 0.01 * p.max()
                curves.append(data.make_curve(x, p + rng.normal(0, sd, x.size), h=h,
                                              error=sd, w=1.0))
            t = time.perf_counter()
            r = fit(curves, model, progress=False)
            wall = time.perf_counter() - t
            tm = dict(r.timing)
            per_step = (tm["fit"] - tm["compile"]) / max(r.steps - 1, 1)
            rows.append({"case": f"continuum {kind} fit (3 h x 61 pts), {run}", "wall_s": wall,
                         "compile_s": tm["compile"], "steps": r.steps, "per_step_s": per_step,
                         "covariance_s": tm["covariance"], "status": r.status})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    repeat = 5 if args.quick else 21
    grad_rows = [gradient_benchmark("linear", repeat),
                 gradient_benchmark("lbfgs", max(3, repeat // 4))]
    fit_rows = lattice_fit_benchmark() + continuum_fit_benchmark()
    payload = {"machine": _bench.machine(), "peak_rss_mb": _bench.peak_rss_mb(),
               "repeat": repeat, "gradient": grad_rows, "fits": fit_rows,
               "notes": "median wall times; the machine may be shared (load average "
                        f"{os.getloadavg()[0]:.1f} at the end of the run)"}
    t1 = _bench.md_table(grad_rows, [
        ("case", "case", ""), ("n_params", "params", "d"), ("forward_s", "forward (s)", ".4f"),
        ("gradient_s", "gradient (s)", ".4f"), ("grad_over_forward", "grad/forward", ".2f"),
        ("fd_s", "central FD (s)", ".3f"), ("fd_over_gradient", "FD/grad", ".1f"),
        ("fd_ideal_over_gradient", "34 forward/grad", ".1f"),
        ("grad_vs_fd_rel", "max |grad-FD|/max|grad|", ".1e"),
        ("grad_vs_exact_rel", "vs exact (direct) grad", ".1e")])
    t2 = _bench.md_table(fit_rows, [
        ("case", "case", ""), ("wall_s", "wall (s)", ".2f"), ("compile_s", "compile (s)", ".2f"),
        ("steps", "steps", "d"), ("per_step_s", "per step (s)", ".4f"),
        ("covariance_s", "covariance (s)", ".2f"), ("status", "status", ""),
        ("k_ratio", "K2/K1 (true 2)", ".4f"), ("k_ratio_sigma", "sigma", ".4f")])
    table = (f"Gradient of the floor-profile loss (paper-size lattice, 17 spring parameters), "
             f"median of {repeat} runs. Central FD = 34 forward evaluations in a Python loop "
             f"(measured, with its per-call overhead); '34 forward/grad' is the ideal FD cost "
             f"34 x forward over the gradient. The FD disagreement for lbfgs is the FD error "
             f"(solver tolerance 1e-10 / step 1e-5); the implicit gradient agrees with the "
             f"exact direct-solve gradient to the last column:\n\n{t1}\n\n"
             f"Fits (L-BFGS; per step = (fit time - first "
             f"step) / (steps - 1); the layers rows fit a 4-group isotropic-base stack with "
             f"smoothness 1 to the same K2/K1 = 2 data, for timing):\n\n{t2}\n\n"
             f"Peak RSS {payload['peak_rss_mb']:.0f} MB; "
             f"load average {os.getloadavg()[0]:.1f} (shared machine).")
    jp, mp = _bench.write("bench_fitting", payload, table)
    print(table)
    print("wrote", jp, mp)


if __name__ == "__main__":
    main()
