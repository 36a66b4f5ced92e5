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

Example
-------
>>> [round(float(v), 3) for v in gcv_scores(100, np.array([120.0, 95.0]), np.array([2.0, 6.0]))]
[1.249, 1.075]
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRID", "gcv_scores"]

#: smoothness weights tried by GCV, largest first
GRID = np.logspace(6.0, -2.0, 9)


def gcv_scores(n: int, chi2, p_eff) -> np.ndarray:
    """GCV ``n chi2 / (n - p_eff)^2`` for arrays of chi2 and p_eff (module docstring)."""
    chi2, p_eff = np.asarray(chi2, float), np.asarray(p_eff, float)
    return n * chi2 / np.maximum(n - p_eff, 1e-12) ** 2
