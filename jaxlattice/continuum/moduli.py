"""Elastic moduli: isotropic, triangular-lattice, simple-cubic and Born moduli of any network.

Conventions
-----------
The floor-stress solutions use the orthotropic (x, z) form of the stiffness, z vertical:

    sigma_xx = C11 e_xx + C13 e_zz,   sigma_zz = C13 e_xx + C33 e_zz,   sigma_xz = 2 C55 e_xz

(plane strain in 2D; in 3D the same four numbers describe a medium that is transversely
isotropic about z, C55 = C44, read in any vertical plane). Units: force per length in 2D
(spring constant k of a 2D network), force per area in 3D (k / d). Signs of moduli do not
depend on the compression-positive stress convention.

Isotropic media: C11 = C33 = lam + 2 mu, C13 = lam, C55 = mu. ``nu`` is the plane-strain /
3D Poisson ratio nu = lam / (2 (lam + mu)) and kappa = 3 - 4 nu = (lam + 3 mu)/(lam + mu).
A genuinely 2D material with 2D Lame constants (lam, mu), such as the triangular lattice, is
described by the same formulas with the same lam, mu (its "2D Poisson ratio" lam/(lam + 2 mu)
= 1/3 for lam = mu corresponds to nu = 1/4 here).

Every ``Moduli`` is a JAX pytree (leaves C11, C33, C13, C55; the ``kind`` string is static),
so it passes through ``jit``, ``vmap`` and ``grad``.

Example
-------
>>> import jaxlattice.continuum as jc
>>> m = jc.triangular_moduli(1.0, 1.0)
>>> round(float(m.lam), 6), round(float(m.mu), 6)    # sqrt(3)/4 each
(0.433013, 0.433013)
>>> jc.isotropic(nu=0.25).kappa
Array(2., dtype=float64)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ._util import asarray, check_positive, is_concrete

__all__ = [
    "Moduli",
    "CubicModuli",
    "isotropic",
    "triangular_moduli",
    "cubic_moduli",
    "born_moduli",
    "voigt",
    "moduli_from_tensor",
    "cubic_from_tensor",
    "kittel_anisotropy",
    "as_moduli",
    "check_moduli",
]

_KEYS = ("C11", "C33", "C13", "C55")
SQRT3 = float(np.sqrt(3.0))


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True, eq=False)
class Moduli(Mapping):
    """Orthotropic (x, z) stiffness C11, C33, C13, C55; a read-only mapping and a pytree.

    ``kind`` is "isotropic" (built by :func:`isotropic`; the closed-form transfer functions
    apply) or "orthotropic" (anything else; the bounded 4x4 propagator is used).
    """

    C11: jax.Array
    C33: jax.Array
    C13: jax.Array
    C55: jax.Array
    kind: str = "orthotropic"

    # pytree
    def tree_flatten(self):
        return (self.C11, self.C33, self.C13, self.C55), self.kind

    @classmethod
    def tree_unflatten(cls, kind, children):
        return cls(*children, kind=kind)

    # mapping
    def __getitem__(self, key):
        if key not in _KEYS:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(_KEYS)

    def __len__(self):
        return 4

    def __repr__(self):
        vals = ", ".join(f"{k}={np.asarray(getattr(self, k)).round(6).tolist()}"
                         if is_concrete(getattr(self, k)) else f"{k}=<traced>" for k in _KEYS)
        return f"Moduli({vals}, kind={self.kind!r})"

    # derived quantities (isotropic reading: lam = C13, mu = C55)
    @property
    def lam(self):
        """Lame lambda = C13 (exact for isotropic media)."""
        return self.C13

    @property
    def mu(self):
        """Shear modulus mu = C55."""
        return self.C55

    @property
    def nu(self):
        """Plane-strain / 3D Poisson ratio lam / (2 (lam + mu)) (isotropic media)."""
        return self.C13 / (2.0 * (self.C13 + self.C55))

    @property
    def kappa(self):
        """kappa = 3 - 4 nu = (lam + 3 mu) / (lam + mu) (isotropic media)."""
        return (self.C13 + 3.0 * self.C55) / (self.C13 + self.C55)

    def scaled(self, factor) -> Moduli:
        """All moduli multiplied by ``factor`` (a layer factor); keeps ``kind``."""
        f = asarray(factor)
        return Moduli(self.C11 * f, self.C33 * f, self.C13 * f, self.C55 * f, kind=self.kind)

    def as_orthotropic(self) -> Moduli:
        """The same numbers with kind 'orthotropic' (forces the propagator)."""
        return Moduli(self.C11, self.C33, self.C13, self.C55, kind="orthotropic")


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True, eq=False)
class CubicModuli(Mapping):
    """Cubic stiffness C11, C12, C44 (Voigt); a read-only mapping and a pytree."""

    C11: jax.Array
    C12: jax.Array
    C44: jax.Array

    def tree_flatten(self):
        return (self.C11, self.C12, self.C44), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls(*children)

    def __getitem__(self, key):
        if key not in ("C11", "C12", "C44"):
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(("C11", "C12", "C44"))

    def __len__(self):
        return 3

    @property
    def anisotropy(self):
        """Zener ratio A = 2 C44 / (C11 - C12); A = 1 iff isotropic (Kittel)."""
        return kittel_anisotropy(self.C11, self.C12, self.C44)

    def plane(self) -> Moduli:
        """(x, z)-plane orthotropic form: C11, C33 = C11, C13 = C12, C55 = C44."""
        return Moduli(self.C11, self.C11, self.C12, self.C44, kind="orthotropic")

    def to_isotropic(self, rtol: float = 1e-10) -> Moduli:
        """Isotropic moduli lam = C12, mu = C44; ValueError if (concretely) not isotropic."""
        if is_concrete(self.C11, self.C12, self.C44):
            a = float(np.asarray(self.anisotropy))
            if abs(a - 1.0) > rtol:
                raise ValueError(
                    "cubic moduli are not isotropic (Zener ratio 2 C44/(C11 - C12) = "
                    f"{a:.6g}, need 1; for springs that means k_nearest == k_diagonal)"
                )
        return isotropic(lam=self.C12, mu=self.C44)


def check_moduli(m: Moduli, name: str = "moduli") -> None:
    """ValueError (naming ``name``) unless concrete moduli are positive definite."""
    if not is_concrete(m.C11, m.C33, m.C13, m.C55):
        return
    c11, c33, c13, c55 = (np.asarray(v, dtype=float) for v in (m.C11, m.C33, m.C13, m.C55))
    ok = (
        np.all(np.isfinite([c11, c33, c13, c55]))
        and np.all(c11 > 0)
        and np.all(c33 > 0)
        and np.all(c55 > 0)
        and np.all(c11 * c33 - c13**2 > 0)
    )
    if not ok:
        raise ValueError(
            f"{name} must be positive definite: need C11 > 0, C33 > 0, C55 > 0 and "
            f"C11*C33 > C13**2; got C11={c11.tolist()}, C33={c33.tolist()}, "
            f"C13={c13.tolist()}, C55={c55.tolist()}"
        )


def isotropic(nu=None, E=1.0, *, lam=None, mu=None) -> Moduli:
    """Isotropic moduli from (nu, E) or from (lam, mu).

    Parameters
    ----------
    nu : plane-strain / 3D Poisson ratio, -1 < nu < 1/2 (kappa = 3 - 4 nu).
    E : Young's modulus (default 1; the floor profile does not depend on it).
    lam, mu : Lame constants instead of (nu, E); mu > 0, lam + mu > 0.

    Returns a :class:`Moduli` of kind "isotropic": C11 = C33 = lam + 2 mu, C13 = lam,
    C55 = mu, with lam = E nu / ((1 + nu)(1 - 2 nu)), mu = E / (2 (1 + nu)).

    >>> m = isotropic(nu=0.25)
    >>> [round(float(m[k]), 12) for k in ("C11", "C33", "C13", "C55")]
    [1.2, 1.2, 0.4, 0.4]
    """
    if nu is not None:
        if lam is not None or mu is not None:
            raise ValueError("isotropic: give either nu (and E) or lam and mu, not both")
        if isinstance(nu, (str, bool)):
            raise ValueError(f"isotropic: nu must be a number, got {nu!r}")
        if is_concrete(nu):
            nv = np.asarray(nu, dtype=float)
            if not np.all((nv > -1.0) & (nv < 0.5)):
                raise ValueError(f"nu must satisfy -1 < nu < 1/2; got {nv.tolist()}")
        check_positive("E", E)
        nu, E = asarray(nu), asarray(E)
        lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        mu = E / (2.0 * (1.0 + nu))
    else:
        if lam is None or mu is None:
            raise ValueError("isotropic: give nu (and optionally E), or both lam and mu")
        check_positive("mu", mu)
        if is_concrete(lam, mu) and not np.all(np.asarray(lam) + np.asarray(mu) > 0):
            raise ValueError(f"lam + mu must be > 0 (positive bulk modulus); got lam={lam}")
        lam, mu = asarray(lam), asarray(mu)
    return Moduli(lam + 2.0 * mu, lam + 2.0 * mu, lam, mu, kind="isotropic")


def triangular_moduli(k_horizontal=1.0, k_oblique=1.0) -> Moduli:
    """2D moduli of the triangular spring lattice (spacing-independent, force per length).

    Horizontal bonds K1 = ``k_horizontal``, oblique (+-60 deg) bonds K2 = ``k_oblique``
    (affine Born sums, exact for this Bravais lattice; docs/continuum.md):

        C11 = (8 K1 + K2) / (4 sqrt3),  C33 = 3 sqrt3 K2 / 4,  C13 = C55 = sqrt3 K2 / 4.

    K1 = K2 = k is isotropic with lam = mu = sqrt3 k / 4 (nu = 1/4 in the plane-strain
    formulas). The result has kind "orthotropic" (use ``isotropic(lam=.., mu=..)`` to get
    the closed-form path explicitly). Both constants must be > 0.
    """
    check_positive("k_horizontal", k_horizontal)
    check_positive("k_oblique", k_oblique)
    k1, k2 = asarray(k_horizontal), asarray(k_oblique)
    c11 = (8.0 * k1 + k2) / (4.0 * SQRT3)
    c33 = 3.0 * SQRT3 * k2 / 4.0
    c13 = SQRT3 * k2 / 4.0
    return Moduli(c11, c33, c13, c13, kind="orthotropic")


def hcp_moduli(k_inplane=1.0, k_interlayer=1.0) -> Moduli:
    """3D moduli of the hexagonal close-packed spring lattice (nearest-neighbour distance 1,
    force per area): springs K1 = ``k_inplane`` between the 6 neighbours within a
    close-packed (horizontal) layer, K2 = ``k_interlayer`` to the 3 + 3 neighbours in the
    layers above and below. Its affine (Born) moduli are transversely isotropic about z,
    the symmetry of a sedimented granular layer; with ``V = 1/sqrt2`` per particle:

        C11 = sqrt2 (9 K1 + K2) / 8,  C33 = 4 sqrt2 K2 / 3,  C13 = C44 = sqrt2 K2 / 3,

    (C12 = sqrt2 (9 K1 + K2) / 24 = C66 = (C11 - C12) / 2). Returned as the axisymmetric
    (x, z) :class:`Moduli` (C11, C33, C13, C55 = C44) of a 3D floor profile. K1 = K2 is not
    isotropic (C33 / C11 = 32 / 30); C33 = C11 at K2 / K1 = 27 / 29. Both constants > 0.

    >>> m = hcp_moduli(1.0, 1.0)
    >>> [round(float(m[k]), 6) for k in ("C11", "C33", "C13", "C55")]
    [1.767767, 1.885618, 0.471405, 0.471405]
    """
    check_positive("k_inplane", k_inplane)
    check_positive("k_interlayer", k_interlayer)
    k1, k2 = asarray(k_inplane), asarray(k_interlayer)
    r2 = np.sqrt(2.0)
    c13 = r2 * k2 / 3.0
    return Moduli(r2 * (9.0 * k1 + k2) / 8.0, 4.0 * r2 * k2 / 3.0, c13, c13,
                  kind="orthotropic")


def cubic_moduli(k_nearest=1.0, k_diagonal=1.0, spacing=1.0) -> CubicModuli:
    """Simple-cubic spring lattice, nearest k1 and face-diagonal k2, spacing a:

        C11 = (k1 + 2 k2) / a,   C12 = C44 = k2 / a   (force per area).

    Isotropic iff k1 = k2 (Kittel): then lam = mu = k / a, nu = 1/4.
    """
    check_positive("k_nearest", k_nearest)
    check_positive("k_diagonal", k_diagonal)
    check_positive("spacing", spacing)
    k1, k2, a = asarray(k_nearest), asarray(k_diagonal), asarray(spacing)
    return CubicModuli((k1 + 2.0 * k2) / a, k2 / a, k2 / a)


def kittel_anisotropy(C11, C12, C44):
    """Zener ratio 2 C44 / (C11 - C12): 1 for an isotropic cubic medium."""
    return 2.0 * asarray(C44) / (asarray(C11) - asarray(C12))


def born_moduli(bond_vectors, k, volume):
    """Affine (Born) elastic tensor of a central-spring network without prestress.

        C_abcd = (1/V) sum_b k_b L_b^2 n_a n_b n_c n_d = (1/V) sum_b k_b r_a r_b r_c r_d / L_b^2

    Parameters
    ----------
    bond_vectors : (B, D) array, the bond vectors r_ij (either orientation; each bond once).
    k : (B,) spring constants (or a scalar).
    volume : total area (2D) or volume (3D) the bonds belong to (e.g. the periodic cell).

    Returns the (D, D, D, D) tensor, force per length (2D) or area (3D). It has the full
    (Cauchy) symmetry C_abcd = C_acbd. Differentiable in every input.

    >>> import numpy as np
    >>> r = np.array([[1, 0], [0.5, 3**0.5/2], [-0.5, 3**0.5/2]])    # one triangular cell
    >>> C = born_moduli(r, np.ones(3), 3**0.5 / 2)
    >>> round(float(C[0, 0, 0, 0]), 6)                                  # 9 / (4 sqrt 3)
    1.299038
    """
    r = asarray(bond_vectors)
    if r.ndim != 2:
        raise ValueError(f"bond_vectors must have shape (B, D); got shape {r.shape}")
    k = jnp.broadcast_to(asarray(k), r.shape[:1])
    check_positive("volume", volume)
    l2 = jnp.sum(r * r, axis=1)
    if is_concrete(l2) and np.any(np.asarray(l2) <= 0):
        raise ValueError("bond_vectors must all have non-zero length")
    w = k / l2
    return jnp.einsum("b,ba,bc,bd,be->acde", w, r, r, r, r) / asarray(volume)


def voigt(C):
    """Voigt matrix of a (D,D,D,D) tensor: 2D order (xx, zz, xz); 3D (xx, yy, zz, yz, xz, xy)."""
    C = asarray(C)
    d = C.shape[0]
    pairs = [(0, 0), (1, 1), (0, 1)] if d == 2 else [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2),
                                                       (0, 1)]
    return jnp.array([[C[a, b, c, e] for (c, e) in pairs] for (a, b) in pairs])


def moduli_from_tensor(C) -> Moduli:
    """The (x, z) orthotropic form of a tensor: C11 = C_xxxx, C33 = C_zzzz, C13 = C_xxzz,
    C55 = C_xzxz (z = last axis). Off-axis terms (C_xxxz, ...) are ignored: check they vanish."""
    C = asarray(C)
    z = C.shape[0] - 1
    return Moduli(C[0, 0, 0, 0], C[z, z, z, z], C[0, 0, z, z], C[0, z, 0, z])


def cubic_from_tensor(C) -> CubicModuli:
    """C11 = C_xxxx, C12 = C_xxyy, C44 = C_xyxy of a 3D tensor."""
    C = asarray(C)
    return CubicModuli(C[0, 0, 0, 0], C[0, 0, 1, 1], C[0, 1, 0, 1])


def as_moduli(m, name: str = "moduli", dim: int = 2) -> Moduli:
    """Normalise the accepted moduli inputs to :class:`Moduli` and check them.

    Accepted: a :class:`Moduli`; a mapping with C11, C33, C13, C55 (orthotropic); a mapping
    with lam and mu, or with nu (and optional E) (isotropic); a :class:`CubicModuli` or a
    mapping with C11, C12, C44 (its (x, z) form; in 3D it must be isotropic).
    """
    if isinstance(m, Moduli):
        out = m
    elif isinstance(m, CubicModuli) or (
        isinstance(m, Mapping) and {"C11", "C12", "C44"} <= set(m) and "C33" not in m
    ):
        cm = m if isinstance(m, CubicModuli) else CubicModuli(
            asarray(m["C11"]), asarray(m["C12"]), asarray(m["C44"]))
        out = cm.to_isotropic() if dim == 3 else cm.plane()
    elif isinstance(m, Mapping) and set(_KEYS) <= set(m):
        out = Moduli(*(asarray(m[k]) for k in _KEYS), kind="orthotropic")
    elif isinstance(m, Mapping) and {"lam", "mu"} <= set(m):
        out = isotropic(lam=m["lam"], mu=m["mu"])
    elif isinstance(m, Mapping) and "nu" in m:
        out = isotropic(nu=m["nu"], E=m.get("E", 1.0))
    else:
        raise ValueError(
            f"{name} must be a Moduli (isotropic(...), triangular_moduli(...)) or a mapping "
            "with keys C11, C33, C13, C55 (or lam and mu, or nu [, E], or C11, C12, C44); "
            f"got {type(m).__name__}"
        )
    check_moduli(out, name)
    return out
