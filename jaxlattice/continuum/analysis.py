"""What users read off a floor profile: peak height, FWHM, one peak or two, peak positions.

All functions take samples (x increasing, p = profile values, any units). ``peak_height``
and ``fwhm`` are jit-able and differentiable with respect to the samples (the crossing points
are linearly interpolated); ``peak_positions`` and ``is_double_peaked`` return concrete
numpy results (the number of peaks is data-dependent). For the curvature criterion of a
symmetric profile (dip over the load <=> two peaks) see ``profile.load_curvature``; for the
half plane see ``orthotropic.half_plane_double_peaked``.

Example
-------
>>> import jax.numpy as jnp, jaxlattice.continuum as jc
>>> x = jnp.linspace(-5, 5, 10001)
>>> p = jc.flamant(x, 1.0)
>>> round(float(jc.fwhm(x, p)), 4)                        # 2 sqrt(sqrt2 - 1)
1.2872
>>> jc.peak_positions(x, jc.anisotropic_floor_profile(x, 1.0, 10.0, "half-space")).round(3)
array([-0.447,  0.447])
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._util import asarray

__all__ = ["peak_height", "fwhm", "peak_positions", "is_double_peaked"]


def _parabola(x, p, i):
    """Vertex (x, p) of the parabola through samples i-1, i, i+1 (uniform or not)."""
    x0, x1, x2 = x[i - 1], x[i], x[i + 1]
    y0, y1, y2 = p[i - 1], p[i], p[i + 1]
    d01 = (y1 - y0) / (x1 - x0)
    d12 = (y2 - y1) / (x2 - x1)
    a = (d12 - d01) / (x2 - x0)
    b = d01 - a * (x0 + x1)
    xv = jnp.where(a < 0, -b / (2.0 * jnp.where(a < 0, a, -1.0)), x1)
    xv = jnp.clip(xv, x0, x2)
    # the interpolating parabola (Newton form) at xv
    yv = y0 + d01 * (xv - x0) + a * (xv - x0) * (xv - x1)
    return xv, yv


def peak_height(x, p):
    """Maximum of the profile, refined by a parabola through the three highest samples."""
    x, p = asarray(x), asarray(p)
    i = jnp.clip(jnp.argmax(p), 1, p.shape[0] - 2)
    _, yv = _parabola(x, p, i)
    return jnp.maximum(yv, jnp.max(p))


def fwhm(x, p):
    """Full width at half maximum: distance between the outermost half-maximum crossings.

    For a double-peaked profile this is the full width of the pair. Linear interpolation
    between samples (error ~ spacing^2 * curvature). NaN if the profile does not fall below
    half its maximum inside the grid on both sides.
    """
    x, p = asarray(x), asarray(p)
    n = p.shape[0]
    half = 0.5 * peak_height(x, p)
    above = p >= half
    i0 = jnp.argmax(above)  # first sample above
    i1 = n - 1 - jnp.argmax(above[::-1])  # last sample above
    ok = (i0 > 0) & (i1 < n - 1)
    a0 = jnp.clip(i0 - 1, 0, n - 2)
    b1 = jnp.clip(i1, 0, n - 2)

    def cross(j):
        t = (half - p[j]) / (p[j + 1] - p[j])
        return x[j] + t * (x[j + 1] - x[j])

    width = cross(b1) - cross(a0)
    return jnp.where(ok, width, jnp.nan)


def peak_positions(x, p, min_height=0.05):
    """Positions of the local maxima higher than ``min_height`` x the global maximum.

    Parabolic refinement around each sample maximum; returns a sorted numpy array. The
    threshold keeps ripples of the tails (e.g. behind the tensile dip of a frictionless
    floor) out of the count.
    """
    x = np.asarray(x, dtype=float)
    p = np.asarray(p, dtype=float)
    if x.ndim != 1 or x.shape != p.shape or x.size < 3:
        raise ValueError("x and p must be 1D arrays of the same length >= 3")
    top = p.max()
    inner = np.arange(1, p.size - 1)
    is_max = (p[inner] > p[inner - 1]) & (p[inner] >= p[inner + 1]) & (p[inner] >= min_height
                                                                         * top)
    out = []
    for i in inner[is_max]:
        xv, _ = _parabola(jnp.asarray(x), jnp.asarray(p), int(i))
        out.append(float(xv))
    return np.sort(np.asarray(out))


def is_double_peaked(x, p, min_height=0.05):
    """True if the profile has (at least) two maxima with a dip between them."""
    return bool(len(peak_positions(x, p, min_height)) >= 2)
