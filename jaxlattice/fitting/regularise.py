r"""The default regularisation of layered inversions: generalised cross-validation (GCV).

When a layers fit with smoothness 0 asks for more groups than the data resolve (its
verdict is ``not_identifiable`` or ``at_bound``, :mod:`~jaxlattice.fitting.verdict`), the
weight lambda of the penalty ``lambda sum_g (log f_{g+1} - log f_g)^2`` is chosen by GCV:
the fit is redone for each lambda of :data:`GRID` (largest first, each from the previous
solution), and

.. math::  \mathrm{GCV}(\lambda) = \frac{n\, \chi^2(\lambda)}{(n - p_\mathrm{eff}(\lambda))^2},
           \qquad p_\mathrm{eff} = \mathrm{tr}\, J_d (J^T J)^{-1} J_d^T

(n data points, J_d the data Jacobian, J with the penalty rows, at each solution) is
minimised over the fits that end inside the parameters' ranges. Large lambda gives a
homogeneous stack (p_eff -> the nuisance parameters + 1); lambda -> 0 the unregularised fit.

**The edge of the grid.** When the minimum is at an end of the grid, the grid is extended
once beyond that end by :data:`EXTENSION` more weights, one per decade
(:func:`extension`; each fit from its neighbour's solution), and the minimum taken again.
If it is still at an end, the result says so (``regularisation`` ``("edge", "low" |
"high")`` and a quality note): at the low end the GCV minimum may lie at a weaker penalty,
towards the unregularised fit the data do not resolve (the weight is the grid's limit,
not the rule's optimum); at the high end the data prefer a homogeneous stack.

Example
-------
>>> [round(float(v), 3) for v in gcv_scores(100, np.array([120.0, 95.0]), np.array([2.0, 6.0]))]
[1.249, 1.075]
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRID", "EXTENSION", "gcv_scores", "extension", "edge"]

#: smoothness weights tried by GCV, largest first
GRID = np.logspace(6.0, -2.0, 9)
#: weights (one per decade) added once beyond the end of the grid where GCV's minimum is
EXTENSION = 2


def extension(grid, side: str, n: int = EXTENSION) -> np.ndarray:
    """``n`` weights beyond the ``side`` (``"low"`` | ``"high"``) end of ``grid`` (largest
    first), one per decade, ordered as they are tried: away from the grid.

    >>> extension(GRID, "low").tolist(), extension(GRID, "high").tolist()
    ([0.001, 0.0001], [10000000.0, 100000000.0])
    """
    grid = np.asarray(grid, float)
    if side == "low":
        return grid[-1] * 10.0 ** -np.arange(1, n + 1)
    return grid[0] * 10.0 ** np.arange(1, n + 1)


def edge(k: int, n: int) -> str:
    """``"high"`` when index ``k`` of a grid of ``n`` weights (largest first) is its first,
    ``"low"`` when its last, else ``""``.

    >>> edge(0, 9), edge(8, 9), edge(3, 9)
    ('high', 'low', '')
    """
    if n > 1 and k == 0:
        return "high"
    if n > 1 and k == n - 1:
        return "low"
    return ""


def gcv_scores(n: int, chi2, p_eff) -> np.ndarray:
    """GCV ``n chi2 / (n - p_eff)^2`` for arrays of chi2 and p_eff (module docstring)."""
    chi2, p_eff = np.asarray(chi2, float), np.asarray(p_eff, float)
    return n * chi2 / np.maximum(n - p_eff, 1e-12) ** 2
