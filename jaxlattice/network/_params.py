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

import jax.numpy as jnp
import numpy as np

from .. import _check
from ..scene._spec import Scene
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


def default_params(scene: Scene) -> dict:
    """The scene's spring parameters as the params dict of :func:`resolve_params`."""
    k0, k1 = scene.springs.family_constants(scene.lattice.kind)
    names = ("k_nearest", "k_diagonal") if scene.lattice.kind == "cubic" else (
        "k_horizontal", "k_oblique")
    out = {names[0]: k0, names[1]: k1}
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
    params = dict(params or {})
    unknown = sorted(set(params) - set(PARAM_KEYS))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {', '.join(PARAM_KEYS)}")
    cubic = scene.lattice.kind == "cubic"
    wrong = [k for k in params if k in (("k_horizontal", "k_oblique") if cubic
                                        else ("k_nearest", "k_diagonal"))]
    if wrong:
        use = "k_nearest, k_diagonal" if cubic else "k_horizontal, k_oblique"
        raise ValueError(f"parameter(s) {wrong} do not apply to a {scene.lattice.kind} "
                         f"lattice; use {use}")
    if "floor_stiffness" in params and not model.compliant:
        raise ValueError("parameter floor_stiffness needs [boundary] floor = 'compliant'")
    dt = jnp.float32 if model.dtype == "float32" else jnp.float64
    base = default_params(scene)
    names = ("k_nearest", "k_diagonal") if cubic else ("k_horizontal", "k_oblique")

    def value(name, shape, default, *, stiffness=True):
        # one check for every parameter: a number (not a string or bool) of the right
        # shape; spring constants finite and >= 0 (zero is allowed: a floppy network is then
        # reported by the solve's status). Traced values are checked by the solve (NaN).
        v = params.get(name, default)
        checked = _check.array(f"parameter {name}", v, shape=shape, nonneg=stiffness)
        return jnp.asarray(checked, dt)

    kf = jnp.stack([value(n, (), base[n]) for n in names])
    theta = {"k_family": kf,
             "layer_factors": value("layer_factors", (model.n_layers,), base["layer_factors"])}
    if "k_bond" in params:
        theta["k_bond"] = value("k_bond", tuple(model.bond_i.shape), None)
    if "load_offset" in params:
        theta["load_offset"] = value("load_offset", (), None, stiffness=False)
    if model.compliant:
        theta["floor_stiffness"] = value("floor_stiffness", (),
                                         scene.boundary.floor_stiffness)
    return theta
