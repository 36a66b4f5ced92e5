"""Benchmark of jaxlattice.continuum: speed of the profiles and the speed/accuracy knobs.

Run:  python experiments/bench_continuum.py [--repeats N] [--out experiments/results]

Writes ``bench_continuum.json`` and ``bench_continuum.md`` into the output folder. Every
timing is the median (and the minimum) of N repeated calls of a jitted function after its
compilation (compile time reported separately); arrays are float64 on the CPU. The machine
(CPU model, cores, load average before and after) is recorded, because this machine is
shared: the load average says how much the numbers may be inflated.

Targets (reported, not asserted): a 200-point closed-form profile < 10 ms; the
layered / orthotropic path < 100 ms for 10 layers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxlattice  # noqa: F401  (float64)
import jaxlattice.continuum as jc

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench  # noqa: E402


def machine() -> dict:
    return {**_bench.machine(), "backend": jax.default_backend(),
            "x64": bool(jax.config.read("jax_enable_x64"))}


def load() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return []


def bench(fn, *args, repeats=30) -> dict:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t)
    return {"compile_s": compile_s, "median_ms": 1e3 * float(np.median(ts)),
            "min_ms": 1e3 * float(np.min(ts)), "repeats": repeats}


def speed(repeats: int) -> list[dict]:
    x = jnp.linspace(-3.0, 3.0, 200)
    r = jnp.linspace(0.0, 3.0, 200)
    rows = []

    def add(name, target_ms, fn, *args, reps=repeats):
        res = bench(fn, *args, repeats=reps)
        res.update(case=name, target_ms=target_ms)
        rows.append(res)
        print(f"{name:58s} {res['median_ms']:9.3f} ms (min {res['min_ms']:.3f}, "
              f"compile {res['compile_s']:.2f} s)", flush=True)

    iso = lambda nu: jc.isotropic(nu=nu)  # noqa: E731
    # Inside jit, h is traced, so the automatic quadrature rule cannot be sized from
    # max|x|/h and the default QuadRule() (100 panels x 16 nodes, good to |x| <= 16 h) is
    # used; "auto rule" rows pass the rule floor_profile picks for concrete values
    # (jc.suggest_quad: 32 panels for |x| <= 3 h), as a user timing a loop would.
    auto = jc.suggest_quad(x, 1.0, iso(0.25))
    add("2D rough, closed form, 200 points", 10,
        jax.jit(lambda h, nu: jc.floor_profile(x, h, iso(nu), "rough")), 1.0, 0.25)
    add(f"2D rough, closed form, 200 points, auto rule {tuple(auto)}", 10,
        jax.jit(lambda h, nu: jc.floor_profile(x, h, iso(nu), "rough", quad=auto)), 1.0, 0.25)
    add("2D frictionless, closed form, 200 points", 10,
        jax.jit(lambda h: jc.floor_profile(x, h, iso(0.25), "frictionless")), 1.0)
    add("2D half plane (Flamant), 200 points", 10,
        jax.jit(lambda h: jc.floor_profile(x, h, iso(0.25), "half-space")), 1.0)
    add("2D rough, closed form, side walls L = 20 h (series)", 10,
        jax.jit(lambda h: jc.floor_profile(x, h, iso(0.25), "rough", width=20.0)), 1.0)
    add("2D rough, closed form, smoothed w = 0.5 h", 10,
        jax.jit(lambda h, w: jc.floor_profile(x, h, iso(0.25), "rough", w=w)), 1.0, 0.5)
    add("3D rough, closed form (Hankel, J0), 200 points", 10,
        jax.jit(lambda h, nu: jc.floor_profile(r, h, iso(nu), "rough", dim=3)), 1.0, 0.25)
    add(f"3D rough, closed form (Hankel, J0), 200 points, auto rule {tuple(auto)}", 10,
        jax.jit(lambda h, nu: jc.floor_profile(r, h, iso(nu), "rough", dim=3, quad=auto)),
        1.0, 0.25)
    add("3D rough, square floor L = 8 h (96^2 series), 200 points", None,
        jax.jit(lambda h: jc.floor_profile(x, h, iso(0.25), "rough", dim=3, width=8.0)), 1.0)
    add("2D orthotropic K2/K1 = 3, rough (propagator), 200 points", 100,
        jax.jit(lambda k: jc.anisotropic_floor_profile(x, 1.0, k, "rough")), 3.0)
    add("2D orthotropic K2/K1 = 3, frictionless (propagator)", 100,
        jax.jit(lambda k: jc.anisotropic_floor_profile(x, 1.0, k, "frictionless")), 3.0)
    m = iso(0.25)
    for n in (10, 50):
        hs = jnp.full(n, 1.0 / n)

        def layered(f, hs=hs):
            return jc.layered_floor_profile(x, (hs, jc.Moduli(m.C11 * f, m.C33 * f, m.C13 * f,
                                                              m.C55 * f)), "rough")

        f0 = jnp.linspace(1.0, 3.0, n)
        add(f"2D layered, {n} layers, rough, 200 points", 100 if n == 10 else None,
            jax.jit(layered), f0)
        add(f"2D layered, {n} layers: grad of P(0) w.r.t. {n} factors", None,
            jax.jit(jax.grad(lambda f, layered=layered: layered(f)[100])), f0, reps=10)

    hs = jnp.full(10, 0.1)
    add("2D layered, 10 layers, Winkler floor k = 1", 100,
        jax.jit(lambda k: jc.layered_floor_profile(x, (hs, jc.Moduli(
            m.C11 * jnp.ones(10), m.C33 * jnp.ones(10), m.C13 * jnp.ones(10),
            m.C55 * jnp.ones(10))), "compliant", floor_stiffness=k)), 1.0)
    add("3D layered, 10 layers, rough (Hankel), 200 points", 100,
        jax.jit(lambda f: jc.layered_floor_profile(r, (hs, jc.Moduli(
            m.C11 * f, m.C33 * f, m.C13 * f, m.C55 * f)), "rough", dim=3)),
        jnp.linspace(1.0, 3.0, 10))
    return rows


def accuracy() -> list[dict]:
    """Error against a much finer rule, per quadrature rule (the speed / accuracy knob)."""
    x = jnp.linspace(-3.0, 3.0, 200)
    fine = jc.QuadRule(60.0, 1600, 24, 24)
    cases = [
        ("2D rough isotropic", lambda q: jc.floor_profile(x, 1.0, jc.isotropic(nu=0.25),
                                                         "rough", quad=q)),
        ("2D rough K2/K1 = 3", lambda q: jc.anisotropic_floor_profile(x, 1.0, 3.0, "rough",
                                                                     quad=q)),
        ("2D rough K2/K1 = 100", lambda q: jc.anisotropic_floor_profile(x, 1.0, 100.0, "rough",
                                                                       quad=q)),
    ]
    out = []
    for name, f in cases:
        ref = np.asarray(f(fine))
        for rule in (jc.QuadRule(50.0, 25, 16), jc.QuadRule(50.0, 50, 16),
                     jc.QuadRule(50.0, 100, 16), jc.QuadRule(50.0, 200, 16, 16),
                     jc.QuadRule(50.0, 800, 16, 16)):
            p = np.asarray(f(rule))
            err = float(np.max(np.abs(p - ref)) / np.max(np.abs(ref)))
            fn = jax.jit(lambda q_, f=f, rule=rule: f(rule))
            t = bench(fn, 0.0, repeats=10)
            out.append({"case": name, "rule": list(rule), "nodes": int(
                rule.order * (rule.n_panels + rule.n_graded)), "max_err_over_peak": err,
                "median_ms": t["median_ms"]})
            print(f"{name:24s} {str(tuple(rule)):28s} err {err:9.2e}  {t['median_ms']:8.3f} ms",
                  flush=True)
    return out


def markdown(info: dict, rows: list[dict], acc: list[dict], load0, load1) -> str:
    lines = [
        "# jaxlattice.continuum benchmark",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores, {info['platform']}; "
        f"jax {info['jax']} ({info['backend']}, x64={info['x64']}), python {info['python']}.",
        f"Load average (1, 5, 15 min) before: {load0}, after: {load1} (shared machine: "
        "timings are inflated when the load exceeds the core count).",
        "",
        "Median (and min) of repeated calls of a jitted function after compilation.",
        "",
        "| case | median ms | min ms | target ms | compile s |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        tgt = "" if r["target_ms"] is None else f"< {r['target_ms']}"
        lines.append(f"| {r['case']} | {r['median_ms']:.3f} | {r['min_ms']:.3f} | {tgt} | "
                     f"{r['compile_s']:.2f} |")
    lines += [
        "",
        "## Quadrature rule: speed vs accuracy (200 points, error vs a 24-node x 1624-panel "
        "rule, relative to the peak)",
        "",
        "| case | rule (t_max, panels, order, graded) | nodes | max error / peak | median ms |",
        "|---|---|---|---|---|",
    ]
    for a in acc:
        lines.append(f"| {a['case']} | {tuple(a['rule'])} | {a['nodes']} | "
                     f"{a['max_err_over_peak']:.1e} | {a['median_ms']:.3f} |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    info = machine()
    load0 = load()
    print(json.dumps(info), "load", load0, flush=True)
    rows = speed(args.repeats)
    acc = accuracy()
    load1 = load()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"machine": info, "load_before": load0, "load_after": load1, "speed": rows,
              "accuracy": acc}
    (out / "bench_continuum.json").write_text(json.dumps(result, indent=2))
    (out / "bench_continuum.md").write_text(markdown(info, rows, acc, load0, load1))
    print("wrote", out / "bench_continuum.json", "and", out / "bench_continuum.md")


if __name__ == "__main__":
    main()
