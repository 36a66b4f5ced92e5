"""The spring parameters of a scene: their names, physical meaning and internal form.

This is the one place the parameter vocabulary is defined. A user's ``params`` dict (of
:func:`jaxlattice.equilibrium`, :func:`jaxlattice.floor_reaction_z`, :func:`jaxlattice.sweep`)
and the ``[springs]`` table of a scene use the names of :data:`PARAMETERS`; the fits derive
theirs from them (``k_ratio = k_oblique / k_horizontal``, i.e. K2/K1 of the paper).
Internally (:func:`resolve_params`) they become a typed pytree, :class:`Params`, with one
field per quantity: the two family constants of a lattice stacked as ``k_family = [K1, K2]``
(triangular) or ``[k1, k2]`` (cubic), in the order of the bond families
(``HORIZONTAL``/``NEAREST`` = 0, ``OBLIQUE``/``DIAGONAL`` = 1), ``layer_factors`` one per row,
and the optional per-bond constants, compliant-floor stiffness and load offset. Every
solver, the energy and the stiffness operator read them by attribute, never by a string.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check
from ..scene import Scene
from ._model import Model

__all__ = ["PARAMETERS", "PARAM_KEYS", "Params", "default_params", "resolve_params"]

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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """The spring parameters of a model, typed (a pytree: arrays or tracers; None fields
    are absent). Units: spring constants in the scene's units (force / d), the load offset
    in d.

    Attributes:
      k_family: ``(2,)`` the two bond families' constants: ``[K1, K2]`` (triangular:
        horizontal, oblique) or ``[k1, k2]`` (cubic: nearest, face diagonal); for networks
        the scene's ``[springs] k`` twice.
      layer_factors: ``(L,)`` one factor per row (layer), multiplying the constants of the
        bonds whose lower end is in it (the fits' layer groups map onto rows by
        :func:`jaxlattice.fitting.layer_groups`).
      k_bond: ``(B,)`` per-bond constants replacing family constants and layer factors, or
        None.
      floor_stiffness: ``()`` the compliant floor's spring constant ``k_f``, or None (the
        floor is not compliant).
      load_offset: ``()`` the load's horizontal offset from the middle top particle, in
        [-1, 1] d, or None (the scene's ``[load] offset``).
    """

    k_family: jax.Array
    layer_factors: jax.Array
    k_bond: jax.Array | None = None
    floor_stiffness: jax.Array | None = None
    load_offset: jax.Array | None = None

    def leaves(self) -> list:
        """The arrays that are set, in field order."""
        return [v for v in (self.k_family, self.layer_factors, self.k_bond,
                            self.floor_stiffness, self.load_offset) if v is not None]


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


def resolve_params(scene: Scene, params: dict | None, model: Model) -> Params:
    """The :class:`Params` of a model from a user params dict (the names of
    :data:`PARAMETERS`) that overrides the scene's values.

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
    dt = np.float32 if model.dtype == "float32" else np.float64
    base = default_params(scene)

    def value(name, shape, default, *, stiffness=True):
        # one check for every parameter: a number (not a string or bool) of the right
        # shape; spring constants finite and >= 0 (zero is allowed: a floppy network is then
        # reported by the solve's status). Traced values are checked by the solve (NaN).
        # Concrete values are put on the device together at the end (one batched transfer,
        # not one device put per parameter).
        v = params.get(name, default)
        checked = _check.array(f"parameter {name}", v, shape=shape, nonneg=stiffness)
        return jnp.asarray(checked, dt) if _check.is_traced(checked) else np.asarray(checked,
                                                                                     dt)

    k0, k1 = scene.springs.family_constants(kind)
    kf = ([value(n, (), base[n]) for n in own] if own else
          [np.asarray(k0, dt), np.asarray(k1, dt)])
    kf = jnp.stack(kf) if _check.is_traced(*kf) else np.stack(kf).astype(dt)
    k_bond = offset = kfloor = None
    if "k_bond" in params:
        k_bond = value("k_bond", tuple(model.bond_i.shape), None)
    if "load_offset" in params:
        offset = value("load_offset", (), None, stiffness=False)
        if not _check.is_traced(params["load_offset"]) and abs(float(offset)) > 1.0:
            raise ValueError(f"parameter load_offset must be within [-1, 1] (d), got "
                             f"{float(offset):g}")
    if model.compliant:
        kfloor = value("floor_stiffness", (), scene.boundary.floor_stiffness)
    out = Params(k_family=kf,
                 layer_factors=value("layer_factors", (model.n_layers,), base["layer_factors"]),
                 k_bond=k_bond, floor_stiffness=kfloor, load_offset=offset)
    return out if _check.is_traced(*out.leaves()) else jax.device_put(out)
