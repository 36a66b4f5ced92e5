"""One lattice split over 1, 2 and 4 devices: solve time and agreement with one device.

Each device count runs in its own fresh subprocess (CPU host devices are forced with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``; on a GPU machine pass ``--gpu`` to
use its devices as they are). Per case: compile time, median of ``--repeat`` solves, and
the largest difference of the floor reactions from the 1-device solve. Note that host
devices share the machine's cores: on a 2-core machine 4 host devices cannot be faster
than 2; the numbers say what the partitioning costs there.

``--processes 2`` adds the 2D multigrid case over two processes of one device each (JAX's
distributed runtime over the loopback, ``experiments/two_processes.py``).

Run: ``python experiments/sharded_scaling.py [--repeat 5] [--processes 2] [--out DIR]``;
writes ``DIR/sharded_scaling.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402

CASES = {
    "2D 400x150 cg (Jacobi), tol 1e-8": ({"lattice": {"width": 400, "layers": 150}},
                                         {"method": "cg", "tol": 1e-8}),
    "2D 400x150 cg multigrid, tol 1e-8": ({"lattice": {"width": 400, "layers": 150}},
                                          {"method": "cg", "precondition": "multigrid",
                                           "tol": 1e-8}),
    "3D 40x40x20 cg multigrid, tol 1e-8": ({"lattice": {"kind": "cubic", "width": 40,
                                                        "layers": 20}},
                                           {"method": "cg", "precondition": "multigrid",
                                            "tol": 1e-8}),
}

WORKER = r"""
import json, os, sys, time, statistics
n, repeat, gpu = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1"
if not gpu:
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={n}"
import jax, numpy as np, jaxlattice as jl
cases = json.loads(sys.argv[4])
out = {}
for name, (scene, solver) in cases.items():
    devs = jax.devices()[:n]
    eq = jl.solve(scene, devices=devs if n > 1 else None, **solver)
    times = [jl.solve(scene, devices=devs if n > 1 else None, **solver).timings["solve"]
             for _ in range(repeat)]
    out[name] = {"compile": eq.timings["compile"], "median": statistics.median(times),
                 "times": times, "status": eq.status, "iterations": int(eq.iterations),
                 "R": np.asarray(eq.floor_reaction_z, float).tolist(),
                 "device": str(devs[0])}
print(json.dumps(out))
"""


def _processes_row(args, runs, env) -> dict:
    """The 2D multigrid case over ``args.processes`` processes of one device each."""
    import socket
    import tempfile

    import numpy as np

    name = "2D 400x150 cg multigrid, tol 1e-8"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with tempfile.TemporaryDirectory() as tmp:
        cmd = lambda r: [sys.executable, os.path.join(HERE, "two_processes.py"), "--rank",
                         str(r), "--processes", str(args.processes), "--port", str(port),
                         "--out", tmp, "--width", "400", "--layers", "150", "--tol", "1e-8",
                         "--repeat", str(args.repeat)]
        procs = [subprocess.Popen(cmd(r), env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
                 for r in range(args.processes)]
        errs = [p.communicate()[1] for p in procs]
        if any(p.returncode for p in procs):
            raise RuntimeError("the processes failed:\n" + "\n".join(errs))
        got = np.load(os.path.join(tmp, "rank0.npz"))
        R = got["solve"]
    base = runs[args.counts[0]][name]
    return {"case": name, "devices": f"{args.processes} processes x 1", "device": "cpu",
            "compile": float(got["compile_s"]), "time": float(got["median_s"]),
            "speedup": base["median"] / float(got["median_s"]), "status": str(got["status"]),
            "iterations": int(got["iterations"]),
            "max_dR": float(np.max(np.abs(np.subtract(R, base["R"]))))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--gpu", action="store_true", help="use the machine's own devices")
    p.add_argument("--processes", type=int, default=0,
                   help="also run the 2D multigrid case over this many processes")
    p.add_argument("--out", default=_bench.RESULTS)
    args = p.parse_args(argv)
    import numpy as np
    from tqdm.auto import tqdm

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    runs = {}
    for n in tqdm(args.counts, desc="device counts"):
        res = subprocess.run([sys.executable, "-c", WORKER, str(n), str(args.repeat),
                              "1" if args.gpu else "0", json.dumps(CASES)],
                             capture_output=True, text=True, env=env, check=True)
        runs[n] = json.loads(res.stdout.strip().splitlines()[-1])
    rows = []
    for name in CASES:
        base = runs[args.counts[0]][name]
        for n in args.counts:
            r = runs[n][name]
            rows.append({"case": name, "devices": n, "device": r["device"],
                         "compile": r["compile"], "time": r["median"],
                         "speedup": base["median"] / r["median"], "status": r["status"],
                         "iterations": r["iterations"],
                         "max_dR": float(np.max(np.abs(np.subtract(r["R"], base["R"]))))})
    if args.processes > 1:
        rows.append(_processes_row(args, runs, env))
    result = {"machine": _bench.machine(), "repeat": args.repeat, "rows": rows}
    md = (f"One lattice over {', '.join(map(str, args.counts))} devices (median of "
          f"{args.repeat} solves; each count in a fresh process).\n\n"
          + _bench.md_table(rows, [("case", "case", ""), ("devices", "devices", ""),
                                   ("device", "device", ""), ("compile", "compile (s)", ".2f"),
                                   ("time", "solve (s)", ".3g"),
                                   ("speedup", "vs 1 device", ".2f"),
                                   ("iterations", "iterations", ""),
                                   ("max_dR", "max abs dR_z vs 1 device", ".1e")]))
    _bench.write("sharded_scaling", result, md, args.out)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
