"""The spring parameters of a scene: their names, physical meaning and internal form.

This is the one place the parameter vocabulary is defined. A user's ``params`` dict (of
:func:`jaxlattice.equilibrium`, :func:`jaxlattice.floor_reaction_z`, :func:`jaxlattice.sweep`)
and the ``[springs]`` table of a scene use the names of :data:`PARAMETERS`; the fits derive
theirs from them (``k_ratio = k_oblique / k_horizontal``, i.e. K2/K1 of the paper).
Internally (:func:`resolve_params`) the two family constants of a lattice are stacked as
``theta["k_family"] = [K1, K2]`` (triangular) or ``[k1, k2]`` (cubic), in the order of the
bond families of :mod:`jaxlattice.network._lattice` (``HORIZONTAL``/``NEAREST`` = 0,
``OBLIQUE``/``DIAGONAL`` = 1).
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from .. import _check
from ..scene import Scene
from ._model import Model

__all__ = ["PARAMETERS", "PARAM_KEYS", "default_params", "resolve_params"]

#: name -> physical meaning (units: spring constants in units of the scene's k, lengths in d)
PARAMETERS = {
    "k_horizontal": "K1: constant of the in-row (horizontal) bonds of a triangular lattice",
    "k_oblique": "K2: constant of the between-row (oblique) bonds of a triangular lattice",
    "k_nearest": "k1: constant of the nearest-neighbour bonds of a simple cubic lattice",
    "k_diagonal": "k2: constant of the face-diagonal bonds of a simple cubic lattice",
    "layer_factors": "one factor per layer (row) multiplying the constants of the bonds whose "
                     "lower end is in it (layered moduli); shape (layers,)",
    "floor_stiffness": "k_f: stiffness of the springs tying a compliant floor's particles "
                       "to their sites",
    "k_bond": "one constant per bond, replacing family constants and layer factors; shape "
              "(bonds,)",
    "load_offset": "horizontal position of the point load from the middle top particle, in "
                   "d, in [-1, 1] (shared linearly with its top-row neighbour)",
}
#: keys of the params dict that :func:`jaxlattice.floor_reaction_z` accepts
PARAM_KEYS = tuple(PARAMETERS)


def _family_names(kind: str) -> tuple[str, ...]:
    """The params keys of a lattice kind's two bond families (none for a network: its
    contacts are one family, set by ``[springs] k`` and per contact by ``k_bond``)."""
    return {"cubic": ("k_nearest", "k_diagonal"), "network": ()}.get(
        kind, ("k_horizontal", "k_oblique"))


def default_params(scene: Scene) -> dict:
    """The scene's spring parameters as the params dict of :func:`resolve_params`."""
    k0, k1 = scene.springs.family_constants(scene.lattice.kind)
    out = dict(zip(_family_names(scene.lattice.kind), (k0, k1), strict=False))
    out["layer_factors"] = np.asarray(scene.springs.layer_factors or
                                      (1.0,) * scene.lattice.layers, float)
    if scene.boundary.floor == "compliant":
        out["floor_stiffness"] = scene.boundary.floor_stiffness
    return out


def resolve_params(scene: Scene, params: dict | None, model: Model) -> dict:
    """Internal parameter pytree ``{"k_family": (2,), "layer_factors": (L,), "k_bond": (B,)
    or absent, "floor_stiffness": ()}`` from a user params dict that overrides the scene.

    Raises ValueError for unknown keys, keys that do not belong to the scene's lattice,
    values of the wrong shape, strings, and (concrete) constants that are negative or not
    finite; traced values are checked inside the solve (an invalid one gives NaN results
    with status ``invalid``).
    """
    if params is not None and not isinstance(params, Mapping):
        raise ValueError(f"params must be a dict of spring parameters (e.g. {{'k_oblique': "
                         f"2.0}}; keys: {', '.join(PARAM_KEYS)}), got {params!r}")
    params = dict(params or {})
    unknown = sorted(set(params) - set(PARAM_KEYS))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {', '.join(PARAM_KEYS)}")
    kind = scene.lattice.kind
    own = _family_names(kind)
    wrong = [k for k in params if k in ("k_horizontal", "k_oblique", "k_nearest",
                                        "k_diagonal") and k not in own]
    if wrong:
        use = ", ".join(own) if own else "k_bond (one constant per contact)"
        raise ValueError(f"parameter(s) {wrong} do not apply to a {kind} lattice; use {use}")
    if "floor_stiffness" in params and not model.compliant:
        raise ValueError("parameter floor_stiffness needs [boundary] floor = 'compliant'")
    dt = jnp.float32 if model.dtype == "float32" else jnp.float64
    base = default_params(scene)

    def value(name, shape, default, *, stiffness=True):
        # one check for every parameter: a number (not a string or bool) of the right
        # shape; spring constants finite and >= 0 (zero is allowed: a floppy network is then
        # reported by the solve's status). Traced values are checked by the solve (NaN).
        v = params.get(name, default)
        checked = _check.array(f"parameter {name}", v, shape=shape, nonneg=stiffness)
        return jnp.asarray(checked, dt)

    k0, k1 = scene.springs.family_constants(kind)
    kf = ([value(n, (), base[n]) for n in own] if own else
          [jnp.asarray(k0, dt), jnp.asarray(k1, dt)])
    # concrete constants are stacked on the host (an eager jnp.stack compiles a program)
    kf = jnp.stack(kf) if _check.is_traced(*kf) else jnp.asarray(np.stack(kf), dt)
    theta = {"k_family": kf,
             "layer_factors": value("layer_factors", (model.n_layers,), base["layer_factors"])}
    if "k_bond" in params:
        theta["k_bond"] = value("k_bond", tuple(model.bond_i.shape), None)
    if "load_offset" in params:
        theta["load_offset"] = value("load_offset", (), None, stiffness=False)
        if not _check.is_traced(params["load_offset"]) and abs(float(
                theta["load_offset"])) > 1.0:
            raise ValueError(f"parameter load_offset must be within [-1, 1] (d), got "
                             f"{float(theta['load_offset']):g}")
    if model.compliant:
        theta["floor_stiffness"] = value("floor_stiffness", (),
                                         scene.boundary.floor_stiffness)
    return theta
