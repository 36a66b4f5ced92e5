"""Command line: ``jaxlattice run | scenes | fit | reproduce``."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings

from .._files import atomic_open, check_output_dir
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
        f"scene       {eq.scene.name or '(unnamed)'}: {_lattice_text(eq)}, "
        f"{eq.scene.springs.law}{' (linearised)' if eq.scene.springs.linear else ''}, floor "
        f"{eq.scene.boundary.floor}, walls {eq.scene.boundary.walls}",
        f"size        {eq.model.n_particles} particles, {len(eq.bonds)} bonds, "
        f"{eq.model.n_free} free dofs",
        f"solver      {_method(eq)}, status {eq.status}: {eq.message}",
        f"residual    {float(eq.residual):.3e} (tol {eq.scene.solver.tol:g})",
        f"time        compile {eq.timings['compile']:.3f} s, solve {eq.timings['solve']:.4f} s",
        f"sum R_z     {R.sum():.12g} (load {eq.scene.load.force:g}, gravity "
        f"{eq.scene.load.gravity:g} per free particle)",
        head + ", ".join(where),
    ]
    if eq.scene.springs.law == "one-sided":
        lines.append(f"open bonds  {int(np.sum(eq.bond_open))} of {len(eq.bonds)}")
    return "\n".join(lines)


def _lattice_text(eq) -> str:
    """``triangular 41x15``, ``cubic 9x9x5``, or for a network from a file ``network of 18
    particles (2D)``: a network has no width and layers."""
    lat = eq.scene.lattice
    if lat.kind == "network":
        return f"network of {int(eq.model.n_particles)} particles ({lat.dim}D)"
    return f"{lat.kind} {'x'.join(map(str, _shape(eq.scene)))}"


def _method(eq) -> str:
    """The solver that made ``eq``: its method, the preconditioner, the L-BFGS backend
    (optax or jaxopt; only L-BFGS has one), and ``(auto)`` when the scene left it to auto."""
    from ..solvers import solver_for

    solver = eq.solver if eq.solver is not None else solver_for(eq.scene)
    text = solver.method
    if solver.method == "lbfgs":
        text += " (jaxopt)" if type(solver).__name__ == "JaxoptLBFGS" else " (optax)"
    pre = solver.precondition
    if pre is not None and solver.method in ("lbfgs", "cg"):
        text += f", precondition {type(pre).__name__.lower()}"
    return f"{text} (auto)" if eq.scene.solver.method == "auto" else text


def _shape(scene):
    s = scene.lattice
    return (s.width, s.depth or s.width, s.layers) if s.kind == "cubic" else (s.width, s.layers)


def run_files() -> tuple[str, ...]:
    """The names of the files ``jaxlattice run`` may write: an earlier run's files of these
    names in ``--out`` are replaced as a set by a new run's (other files are left alone)."""
    from .export import export_names
    from .figures import FIGURE_STEMS

    figures = tuple(f"{stem}.{ext}" for stem in ("force_chains", *FIGURE_STEMS)
                    for ext in ("png", "pdf"))
    return ("result.json", *export_names("result"), *figures)


def _run_scene(args):
    """The scene of ``jaxlattice run`` with ``--method`` / ``--tol`` applied, validated."""
    from ..scene import DEFAULT_SCENE, load_scene, replace

    scene = load_scene(args.scene or DEFAULT_SCENE)
    overrides = {}
    if args.method:
        overrides["method"] = args.method
    if args.tol is not None:
        overrides["tol"] = args.tol  # validated by the scene: tol = 0 is refused, not ignored
    return replace(scene, solver=overrides) if overrides else scene


def _run_stress_grid(values, formats, dim: int):
    """``--stress-grid``, checked against the formats and the scene's dimension."""
    if values is None:
        return None
    if "vtu" not in formats:
        raise ValueError("--stress-grid sets the grid of the vtu export's stress file "
                         "(result_stress.vtu); add --format vtu, or leave --stress-grid out")
    names = "NX NZ" if dim == 2 else "NX NY NZ"
    if len(values) != dim or any(n < 1 for n in values):
        raise ValueError(f"--stress-grid must be {dim} positive integers ({names}) for this "
                         f"{dim}D scene, got {' '.join(map(str, values))}")
    return tuple(values)


def cmd_run(args) -> int:
    """Check every argument, solve, write the whole set of files into a temporary folder
    next to ``--out`` and move it in place (``jaxlattice._files.output_set``): an error or
    Ctrl-C leaves ``--out`` as it was."""
    from .. import solve
    from .._files import output_set
    from .export import check_formats

    try:  # before the solve, so that a mistake fails fast
        formats = check_formats(args.format) if args.format else ()
    except ImportError as err:
        raise ValueError(str(err)) from None
    scene = _run_scene(args)
    grid = _run_stress_grid(args.stress_grid, formats, scene.dim)
    check_output_dir(args.out)
    _enable_compile_cache()
    with output_set(args.out, run_files()) as tmp:
        # an iterative solve longer than a few seconds shows its progress on stderr: one
        # line rewritten in place on a terminal, plain lines into a log file or a pipe
        eq = solve(scene, progress=True)
        names = _write_run(eq, tmp, formats, grid, figures=not args.no_figures)
        print(_summary(eq))
    print("wrote       " + ", ".join(os.path.join(args.out, n) for n in names))
    return 0 if eq.status == "converged" else 2


def _write_run(eq, folder: str, formats, grid, *, figures: bool) -> list[str]:
    """Write ``result.json``, the exports and the figures of ``eq`` into ``folder``; the
    file names, in the order written."""
    from .export import export

    with atomic_open(os.path.join(folder, "result.json")) as fh:
        json.dump(result_dict(eq), fh, indent=1)
    files = [os.path.join(folder, "result.json")]
    if formats:
        files += export(eq, folder, formats, stress_grid=grid)
    if figures:
        files += _figures(eq, folder)
    return [os.path.relpath(f, folder) for f in files]


def _figures(eq, out: str) -> list[str]:
    """The force chains, stress-map and floor-profile figures."""
    from ..plot import force_chains, save_figure
    from ._report import pyplot
    from .figures import scene_figures

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.8), constrained_layout=True)
    force_chains(eq, ax, title=f"force chains: {eq.scene.name or 'scene'}")
    files = save_figure(fig, os.path.join(out, "force_chains"))
    plt.close(fig)
    return files + scene_figures(eq, out)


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


#: exit codes of every command (docs/getting-started.md): 0 done (converged, every claim
#: holds), 1 bad input or a file that cannot be written (argparse's usage errors included),
#: 2 the work ran but did not converge (run, fit; the outputs are written), 130 Ctrl-C
EXIT_OK, EXIT_BAD_INPUT, EXIT_UNCONVERGED, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """argparse exits 2 on a usage error, the code of an unconverged run here: exit 1, the
    code of every other bad input. (Sub-parsers are made of the same class.)"""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxlattice", description="Differentiable lattice "
                "mechanics: force chains, floor stress, continuum references.",
                epilog="exit status: 0 done (converged; every claim holds), 1 bad input (a "
                "usage error included) or a claim that does not hold, 2 did not converge "
                "(the outputs are written), 130 interrupted (Ctrl-C). run, fit and "
                "reproduce write their files as a set: into a temporary folder next to "
                "--out, moved in place when all are written.")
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
    from .fit_cli import configure_parser  # its arguments, with their defaults in --help

    f = configure_parser(sub.add_parser(
        "fit", help="fit anisotropy or layered moduli to a measured curve",
        description="Fit a model to DATA.csv (the format: docs/fitting.md) and write "
        "DIR/fit.json and a figure of data, fit and residuals."))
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


def _is_library_warning(category) -> bool:
    return getattr(category, "__module__", "").split(".")[0] == "jaxlattice"


@contextlib.contextmanager
def _one_line_warnings():
    """Inside the block, the library's warnings print as one line ``jaxlattice: warning:
    MESSAGE (CATEGORY)``, without the file, line number and source line that Python shows
    (they would point into the command line's own code); other warnings print as Python
    prints them. Only the formatting changes (filters, ``catch_warnings(record=True)`` and
    ``pytest.warns`` work as before); the previous ``warnings.formatwarning`` is put back
    when the block ends."""
    previous = warnings.formatwarning

    def formatwarning(message, category, filename, lineno, line=None):
        if _is_library_warning(category):
            return f"jaxlattice: warning: {message} ({category.__name__})\n"
        return previous(message, category, filename, lineno, line)

    warnings.formatwarning = formatwarning
    try:
        yield
    finally:
        warnings.formatwarning = previous


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    with _one_line_warnings():
        return _run_command(args)


def _run_command(args) -> int:
    """``args.func(args)`` with the exit codes of bad input and Ctrl-C."""
    try:
        return args.func(args)
    except (ValueError, OSError) as err:  # bad input, or a file that cannot be written
        print(f"jaxlattice: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # the outputs are written as a set: nothing half-written
        out = getattr(args, "out", None)
        where = f"; {out!r} is as it was" if out else ""
        print(f"jaxlattice: interrupted (Ctrl-C){where}", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
