"""Batched solves: a parameter sweep in one call, vmapped and (optionally) sharded over
devices.

``sweep(scene, {"k_oblique": jnp.geomspace(0.1, 10, 32)})`` solves 32 scenes at once with
``jax.vmap``. With several devices (GPUs, or CPU host devices forced with
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before JAX starts) the batch axis is
sharded over a one-axis ``jax.sharding.Mesh``: each device solves its slice, results are the
same as the serial loop. On several hosts, start JAX's distributed runtime first
(``jax.distributed.initialize()`` on every host) and pass ``devices=jax.devices()``: the same
code then shards the sweep over all hosts' devices (JAX's multi-host machinery; each host
must run the same program).

The linear path (``method = "linear"``) runs on the host through a callback and is not
sharded; sweeps over devices use ``lbfgs`` or ``cg``, which are pure JAX (``method = "auto"``
on a linear scene becomes ``cg`` for a sharded sweep).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..scene import load_scene
from ._equilibrium import (
    Equilibrium,
    _progress,
    equilibrium,
    local_copy,
    put_global,
    resolve_solver,
)
from ._solvers import CG

__all__ = ["sweep"]


def sweep(scene, params: dict, devices=None, *, solver=None, throw: bool = False,
          progress: bool | float = False, **overrides) -> Equilibrium:
    """Solve ``scene`` for a batch of parameters (leading axis of every array in
    ``params``), vmapped, sharded over ``devices`` when more than one is given.

    Args:
      scene: Scene, path, built-in name or mapping.
      params: dict of parameter arrays with a common leading batch axis (see
        :func:`jaxlattice.equilibrium` for the keys).
      devices: None (the default device), ``"all"`` (every local device) or a list of
        devices. The batch size must be divisible by the number of devices.
      solver: a solver object (:mod:`jaxlattice.solvers`), or None for the scene's own.
      throw: False (default, as :func:`~jaxlattice.solve` and :func:`~jaxlattice.equilibrium`,
        which return statuses): each entry's status is in the result and one bad entry
        never loses the others; True raises :class:`UnconvergedError` unless every entry
        converged.
      progress: an iterative sweep (CG, L-BFGS) that runs longer than a few seconds shows
        on stderr the highest iteration of its entries and the largest residual among the
        entries still running (a number: that many seconds' delay); as
        :func:`~jaxlattice.solve` shows one solve's.
      **overrides: ``[solver]`` keys overriding the scene's.
    Returns:
      an :class:`~jaxlattice.Equilibrium` whose array leaves have the batch axis first.

    Example:
      >>> import jax.numpy as jnp, jaxlattice as jl
      >>> eqs = jl.sweep({"lattice": {"width": 9, "layers": 4}},
      ...                {"k_oblique": jnp.array([0.5, 1.0, 2.0, 4.0])}, method="cg")
      >>> eqs.floor_reaction_z.shape, list(eqs.status)
      ((4, 9), ['converged', 'converged', 'converged', 'converged'])
    """
    scene = load_scene(scene)
    if not params:
        raise ValueError("params must hold at least one batched parameter array")
    leaves = {k: jnp.asarray(v) for k, v in params.items()}
    sizes = {k: (v.shape[0] if v.ndim else None) for k, v in leaves.items()}
    if None in sizes.values() or len(set(sizes.values())) != 1:
        raise ValueError(f"every params array needs the same leading batch axis; got "
                         f"shapes { {k: v.shape for k, v in leaves.items()} }")
    n = next(iter(sizes.values()))
    devs = None if devices is None else (list(jax.devices()) if devices == "all"
                                         else list(devices))
    scene, chosen = resolve_solver(scene, solver, use="repeated", **overrides)
    if devs is not None and len(devs) > 1 and chosen.uses_host:
        if solver is None and scene.solver.method == "auto" and chosen.method == "linear":
            # the automatic choice for a sharded linear sweep: pure-JAX conjugate gradients
            chosen = CG(tol=chosen.tol, max_steps=chosen.max_steps,
                        divergence_bound=chosen.divergence_bound)
        elif solver is None and scene.solver.method == "auto":
            # auto gave L-BFGS the host's factorisation as H0 (a large nonlinear network):
            # the pure-JAX L-BFGS instead
            chosen = dataclasses.replace(chosen, precondition=None)
        else:
            raise ValueError("the direct solve (method = 'linear', precondition = 'factor') "
                             "runs on the host and cannot be sharded over devices; use "
                             "method = 'cg' or 'lbfgs' for a sharded sweep")
    show, report = _progress(progress, chosen, label=f"sweep of {n}: ", batched=True)
    fn = jax.vmap(lambda p: equilibrium(scene, p, solver=chosen, progress=show))
    call = fn
    if devs is not None and len(devs) > 1:
        if n % len(devs):
            raise ValueError(f"batch size {n} must be divisible by the number of devices "
                             f"({len(devs)}); pad the sweep")
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        mesh = Mesh(np.asarray(devs), ("batch",))
        shard = NamedSharding(mesh, PartitionSpec("batch"))
        leaves = put_global(leaves, {k: shard for k in leaves})
        if jax.process_count() == 1:
            call = jax.jit(fn)
        else:  # several processes: every one gets the whole batch (replicated), as one would
            whole = jax.jit(fn, out_shardings=NamedSharding(mesh, PartitionSpec()))
            call = lambda lv: local_copy(whole(lv))
    with report:  # open while the loop runs (progress); a no-op otherwise
        eqs = call(leaves)
        if show:
            eqs = jax.block_until_ready(eqs)
    return _thrown(eqs, throw)


def _thrown(eqs: Equilibrium, throw: bool) -> Equilibrium:
    """``eqs``, or (``throw``) an :class:`UnconvergedError` naming the unconverged entries."""
    return eqs.raise_unless_converged() if throw else eqs
