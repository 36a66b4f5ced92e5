"""What the DEM experiments (``statistics.py`` 2D, ``statistics3d.py`` 3D,
``closure3d.py``) share: one finished pour as an ``.npz`` (its JSON metadata plus its
arrays, written whole by ``response.atomic_savez``), the bootstrap over pours, and the
record of the machine and its load."""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess

import numpy as np
import response


def save_pour(path: str, meta: dict, arrays: dict | None) -> None:
    """Write one pour: ``meta`` (JSON-able; numpy scalars and arrays converted) and its
    ``arrays``, whole or not at all."""
    response.atomic_savez(path, meta=np.array(json.dumps(meta, default=jsonable)),
                          **(arrays or {}))


def load_pour(path: str) -> dict:
    """One pour's metadata with its arrays as entries."""
    z = np.load(path)
    meta = json.loads(str(z["meta"]))
    for k in z.files:
        if k != "meta":
            meta[k] = z[k]
    return meta


def jsonable(v):
    """``json.dumps`` default for numpy scalars and arrays."""
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.bool_,)):
        return bool(v)
    raise TypeError(type(v))


def bootstrap(C: np.ndarray, B: int, seed: int) -> dict:
    """Bootstrap over the rows (pours) of ``C (n, X)``: the mean, the standard deviation
    and covariance of the resampled means, the relative error at the peak."""
    n = C.shape[0]
    rng = np.random.default_rng(seed)
    Wt = rng.multinomial(n, np.full(n, 1.0 / n), size=B) / n  # (B, n) resampling weights
    M = Wt @ C
    mean = C.mean(axis=0)
    err = M.std(axis=0, ddof=1)
    cov = np.cov(M, rowvar=False)
    ip = int(np.argmax(mean))
    return dict(mean=mean, err=err, cov=cov, ip=ip, peak=float(mean[ip]),
                rel_err=float(err[ip] / mean[ip]),
                rel_err_peak_height=float(M.max(axis=1).std(ddof=1) / mean[ip]),
                sem_rel=float(C[:, ip].std(ddof=1) / math.sqrt(n) / mean[ip]),
                pour_std_over_peak=float(C[:, ip].std(ddof=1) / mean[ip]))


def machine_info(with_jax: bool = False) -> dict:
    """The machine and its load now: node, CPU model, cores, Python, ``uptime``'s line and
    the load averages; ``with_jax``: also JAX's version and default device."""
    model = "?"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            model = next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith(
                "model name"))
    except (OSError, StopIteration):
        pass
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True, timeout=10
                            ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        up = "?"
    out = dict(node=platform.node(), cpu=model, cores=os.cpu_count(),
               python=platform.python_version(), uptime=up, loadavg=list(os.getloadavg()))
    if with_jax:
        import jax

        out.update(jax=jax.__version__, device=str(jax.devices()[0]))
    return out
