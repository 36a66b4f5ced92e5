"""Shared helpers for the benchmarks: timing medians, peak memory, machine, output."""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import time

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def median_time(fn, repeat: int = 3) -> tuple[float, list[float]]:
    """Median wall time of ``fn()`` over ``repeat`` runs (after whatever warm-up the caller
    did)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def machine() -> dict:
    import jax

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "jax": jax.__version__,
            "device": str(jax.devices()[0])}


def atomic_open(path: str):
    """:func:`jaxlattice._files.atomic_open` (imported when called: importing this module
    must not import JAX, whose flags some workers set first)."""
    from jaxlattice._files import atomic_open as _open

    return _open(path)


def write(name: str, payload: dict, table: str, out: str = RESULTS) -> tuple[str, str]:
    """Write ``OUT/NAME.json`` and ``OUT/NAME.md`` (default: ``experiments/results``);
    returns their paths."""
    os.makedirs(out, exist_ok=True)
    jp = os.path.join(out, f"{name}.json")
    mp = os.path.join(out, f"{name}.md")
    with atomic_open(jp) as fh:  # whole or not at all
        json.dump(payload, fh, indent=1)
    m = payload.get("machine", {})
    with atomic_open(mp) as fh:
        fh.write(f"# {name}\n\nMachine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, "
                 f"{m.get('device', '?')}, jax {m.get('jax', '?')}. Date: "
                 f"{time.strftime('%Y-%m-%d')}.\n\n{table}\n")
    return jp, mp


def md_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Markdown table from dict rows; columns are (key, header, format)."""
    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for k, _, fmt in columns:
            v = r.get(k)
            cells.append("" if v is None else (format(v, fmt) if fmt else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def scipy_floor_reactions(lat, solver: str = "spsolve"):
    """The peer reference: assemble the linear stiffness of ``lat`` (numpy, vectorised,
    independent of jaxlattice's solvers), solve K u = f for a unit point load on the rough
    floor and return the vertical floor reactions. Timed as a whole, assembly included.
    ``solver``: ``spsolve`` (``scipy.sparse.linalg.spsolve``, SuperLU, MMD on A^T + A),
    ``cholmod`` (scikit-sparse) or ``superlu`` (a symmetric SuperLU factorisation)."""
    return scipy_reference_solve(lat, solver)[0]


def scipy_reference_solve(lat, solver: str = "spsolve"):
    """:func:`scipy_floor_reactions` that also returns the solver of the free-dof stiffness
    (``b -> K_ff^-1 b``; None for ``spsolve``) and the free dofs: ``(R_z, solve, free)``."""
    import numpy as np
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu, spsolve

    N, D = lat.positions.shape
    v = lat.bond_vectors()
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    nn = n[:, :, None] * n[:, None, :]
    i, j = lat.bonds[:, 0], lat.bonds[:, 1]
    a = np.arange(D)
    rows, cols, vals = [], [], []
    for e1, s1 in ((i, 1), (j, -1)):
        for e2, s2 in ((i, 1), (j, -1)):
            rows.append(np.broadcast_to(e1[:, None, None] * D + a[None, :, None], nn.shape))
            cols.append(np.broadcast_to(e2[:, None, None] * D + a[None, None, :], nn.shape))
            vals.append(s1 * s2 * nn)
    K = sp.csr_matrix((np.concatenate([x.ravel() for x in vals]),
                       (np.concatenate([x.ravel() for x in rows]),
                        np.concatenate([x.ravel() for x in cols]))), shape=(N * D, N * D))
    fixed = np.zeros((N, D), bool)
    fixed[lat.row == 0] = True
    free = np.flatnonzero(~fixed.ravel())
    held = np.flatnonzero(fixed.ravel())
    f = np.zeros(N * D)
    f[lat.load_index * D + D - 1] = -1.0
    u = np.zeros(N * D)
    Kf = K[free][:, free].tocsc()
    if solver == "cholmod":
        from sksparse.cholmod import cholesky

        solve = cholesky(Kf)
    elif solver == "superlu":
        solve = splu(Kf, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options=dict(SymmetricMode=True)).solve
    else:
        solve = None
    u[free] = spsolve(Kf, f[free], permc_spec="MMD_AT_PLUS_A") if solve is None else \
        solve(f[free])
    return (K[held] @ u).reshape(-1, D)[:, -1], solve, free
