"""Command line: ``jaxlattice run | scenes | fit | reproduce``."""

from __future__ import annotations

import argparse
import json
import os
import sys

from .._files import atomic_open, output_dir
from ._report import machine

__all__ = ["main", "result_dict"]


def _enable_compile_cache() -> None:
    """The CLI uses JAX's persistent compilation cache (``JAXLATTICE_CACHE_DIR``, 'none' to
    switch off)."""
    from .._cache import enable_compile_cache

    where = os.environ.get("JAXLATTICE_CACHE_DIR")
    if (where or "").lower() != "none":
        enable_compile_cache(where)


def result_dict(eq) -> dict:
    """The ``result.json`` contents (``docs/conventions.md``, and more) for an equilibrium."""
    import numpy as np

    from ..scene import scene_to_dict

    floor = {"x": np.asarray(eq.floor_x).tolist(),
             "reaction_z": np.asarray(eq.floor_reaction_z).tolist(),
             "reaction": np.asarray(eq.floor_reaction).tolist()}
    if eq.model.dim == 3:
        floor["y"] = np.asarray(eq.floor_y).tolist()
    bonds = eq.bonds
    return {
        "status": eq.status,
        "message": eq.message,
        "iterations": int(eq.iterations),
        "evaluations": int(eq.evaluations),
        "residual": float(eq.residual),
        "energy": float(eq.energy),
        "n_particles": int(eq.model.n_particles),
        "n_bonds": int(len(bonds)),
        "n_free_dof": int(eq.model.n_free),
        "height": eq.height,
        "load_position": np.asarray(eq.load_position).tolist(),
        "sum_reaction_z": float(np.sum(eq.floor_reaction_z)),
        "floor": floor,
        "particles": {"position": np.asarray(eq.positions).tolist(),
                      "displacement": np.asarray(eq.displacement).tolist()},
        "bonds": {"i": bonds[:, 0].tolist(), "j": bonds[:, 1].tolist(),
                  "force": np.asarray(eq.bond_force).tolist(),
                  "open": np.asarray(eq.bond_open).astype(bool).tolist()},
        "timing": eq.timings,
        "scene": scene_to_dict(eq.scene),
        "machine": machine(),
    }


def _summary(eq) -> str:
    import numpy as np

    R = np.asarray(eq.floor_reaction_z)
    x = np.asarray(eq.floor_x)
    top = np.argsort(-R)[:5]
    if eq.model.dim == 3:
        y = np.asarray(eq.floor_y)
        where = [f"({x[i]:+.1f}, {y[i]:+.1f}): {R[i]:.5f}" for i in top]
        head = "top floor reactions ((x, y) - load: R_z): "
    else:
        where = [f"{x[i]:+.1f}: {R[i]:.5f}" for i in top]
        head = "top floor reactions (x - x_load: R_z): "
    lines = [
        f"scene       {eq.scene.name or '(unnamed)'}: {eq.scene.lattice.kind} "
        f"{'x'.join(map(str, _shape(eq.scene)))}, {eq.scene.springs.law}"
        f"{' (linearised)' if eq.scene.springs.linear else ''}, floor "
        f"{eq.scene.boundary.floor}, walls {eq.scene.boundary.walls}",
        f"size        {eq.model.n_particles} particles, {len(eq.bonds)} bonds, "
        f"{eq.model.n_free} free dofs",
        f"solver      {_method(eq.scene)} ({eq.scene.solver.backend}), "
        f"status {eq.status}: {eq.message}",
        f"residual    {float(eq.residual):.3e} (tol {eq.scene.solver.tol:g})",
        f"time        compile {eq.timings['compile']:.3f} s, solve {eq.timings['solve']:.4f} s",
        f"sum R_z     {R.sum():.12g} (load {eq.scene.load.force:g}, gravity "
        f"{eq.scene.load.gravity:g} per free particle)",
        head + ", ".join(where),
    ]
    if eq.scene.springs.law == "one-sided":
        lines.append(f"open bonds  {int(np.sum(eq.bond_open))} of {len(eq.bonds)}")
    return "\n".join(lines)


def _method(scene) -> str:
    from ..solvers import solver_for

    m = solver_for(scene).method
    pre = scene.solver.precondition
    m = m + (f", precondition {pre}" if m == "lbfgs" and pre != "none" else "")
    return f"{m} (auto)" if scene.solver.method == "auto" else m


def _shape(scene):
    s = scene.lattice
    return (s.width, s.depth or s.width, s.layers) if s.kind == "cubic" else (s.width, s.layers)


def cmd_run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import solve
    from ..plot import force_chains, save_figure
    from ..scene import DEFAULT_SCENE

    _enable_compile_cache()
    overrides = {}
    if args.method:
        overrides["method"] = args.method
    if args.tol is not None:
        overrides["tol"] = args.tol  # validated by the scene: tol = 0 is refused, not ignored
    from .export import check_formats, export

    try:  # before the solve, so that a mistake fails fast
        formats = check_formats(args.format) if args.format else ()
    except ImportError as err:
        print(f"jaxlattice: error: {err}", file=sys.stderr)
        return 1
    output_dir(args.out)
    eq = solve(args.scene or DEFAULT_SCENE, **overrides)
    with atomic_open(os.path.join(args.out, "result.json")) as fh:
        json.dump(result_dict(eq), fh, indent=1)
    print(_summary(eq))
    files = [os.path.join(args.out, "result.json")]
    if formats:
        files += export(eq, args.out, formats,
                        stress_grid=tuple(args.stress_grid) if args.stress_grid else None)
    if not args.no_figures:
        fig, ax = plt.subplots(figsize=(7.5, 3.8), constrained_layout=True)
        force_chains(eq, ax, title=f"force chains: {eq.scene.name or 'scene'}")
        files += save_figure(fig, os.path.join(args.out, "force_chains"))
        plt.close(fig)
        files += _extra_figures(eq, args.out)
    print("wrote       " + ", ".join(files))
    return 0 if eq.status == "converged" else 2


def _extra_figures(eq, out: str) -> list[str]:
    """Stress-map and floor-profile figures."""
    from .figures import scene_figures

    return scene_figures(eq, out)


def cmd_scenes(args) -> int:
    from ..scene import list_scenes

    for name, desc in list_scenes().items():
        print(f"{name:24s} {desc}")
    return 0


def cmd_fit(args) -> int:
    from .fit_cli import run_fit

    return run_fit(args)


def cmd_reproduce(args) -> int:
    from .paper import reproduce

    return reproduce(only=args.only, out=args.out, quick=args.quick)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxlattice", description="Differentiable lattice "
                                "mechanics: force chains, floor stress, continuum references.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="solve a scene and write result.json and figures",
                       description="Solve SCENE (a TOML file or a built-in name; default: the "
                       "paper's first system) and write DIR/result.json and figures.")
    r.add_argument("scene", nargs="?", help="scene file or built-in scene name")
    r.add_argument("--out", default="out", help="output folder (default: ./out)")
    r.add_argument("--method", choices=["auto", "lbfgs", "linear", "cg"],
                   help="override [solver] method")
    r.add_argument("--tol", type=float, help="override [solver] tol")
    r.add_argument("--no-figures", action="store_true", help="write result.json only")
    r.add_argument("--format", nargs="+", default=[], metavar="FMT",
                   help="also export the equilibrium: vtu (ParaView: particles, bonds, stress "
                   "grid; needs meshio), csv (bonds, floor reactions), npz (all arrays); "
                   "see docs/export.md")
    r.add_argument("--stress-grid", nargs="+", type=int, metavar="N",
                   help="stress grid points per axis for vtu (nx nz or nx ny nz)")
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("scenes", help="list the built-in scenes")
    s.set_defaults(func=cmd_scenes)
    f = sub.add_parser("fit", help="fit anisotropy or layered moduli to a measured curve",
                       description="Fit a model to DATA.csv (the format: docs/fitting.md) "
                       "and write DIR/fit.json and a figure of data, fit and residuals.")
    f.add_argument("data", help="measured curve (CSV)")
    f.add_argument("--scene", help="scene file or built-in name for the lattice forward model")
    f.add_argument("--model", choices=["anisotropy", "layers"], default="anisotropy")
    f.add_argument("--forward", choices=["lattice", "continuum"], default="continuum")
    f.add_argument("--out", default="out", help="output folder")
    f.add_argument("--optimizer", choices=["lbfgs", "adam"], default="lbfgs")
    f.add_argument("--n-layers", type=int, default=4, help="layer groups (layers model)")
    f.add_argument("--smoothness", type=float, default=0.0,
                   help="weight of the smoothness penalty on log layer factors")
    f.add_argument("--max-steps", type=int, default=200)
    f.add_argument("--nuisance", default=None,
                   help="nuisance parameters to fit, comma-separated (amplitude, shift, "
                   "thickness_offset) or 'none' (default: amplitude,shift, as "
                   "jaxlattice.fitting.make_model; amplitude for 3D curves)")
    f.set_defaults(func=cmd_fit)
    q = sub.add_parser("reproduce", help="reproduce the paper's figures and claims",
                       description="Run every figure of the paper, write PNG/PDF figures "
                       "and report.md.")
    q.add_argument("--only", nargs="*", help="figures and claims to run, in the paper's "
                   "numbering: fig1 ... fig11, fig4-dem, fig7-random, fig9-floor, shallow, "
                   "layers (the old name fig12 runs fig11, with a deprecation note)")
    q.add_argument("--out", default="out/reproduce")
    q.add_argument("--quick", action="store_true",
                   help="smaller systems, each size stated in the report (about 100 s of CPU)")
    q.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:  # bad input, or a file that cannot be written
        print(f"jaxlattice: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
