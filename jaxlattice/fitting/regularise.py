r"""The default regularisation of layered inversions: generalised cross-validation (GCV).

When a layers fit asks for more groups than the data resolve (:mod:`~jaxlattice.fitting.
verdict`), the smoothness weight lambda of the penalty ``lambda sum_g (log f_{g+1} -
log f_g)^2`` is chosen by GCV on the linearisation at the unregularised solution x0:
with J the data Jacobian, r the data residuals there and L the penalty matrix (penalty
residuals ``sqrt(lambda) L x``),

.. math::  A_\lambda = J^T J + \lambda L^T L, \quad
           \delta_\lambda = -A_\lambda^{-1} (J^T r + \lambda L^T L x_0), \quad
           H_\lambda = J A_\lambda^{-1} J^T,

.. math::  \mathrm{GCV}(\lambda) = \frac{n\, |r + J \delta_\lambda|^2}
                                        {(n - \mathrm{tr}\, H_\lambda)^2},

minimised over a log grid of lambda (:data:`GRID`); ``tr H`` is the effective number of
parameters. The fit is then redone (nonlinear) with the chosen weight.

Example
-------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> J = rng.normal(size=(40, 3)); J[:, 2] = J[:, 1] + 1e-4 * rng.normal(size=40)
>>> L = np.array([[0.0, 1.0, -1.0]])
>>> lam, table = gcv_weight(J, rng.normal(size=40), L, np.zeros(3))
>>> bool(lam > GRID[0]), len(table) == GRID.size
(True, True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRID", "gcv_weight"]

#: smoothness weights searched by GCV
GRID = np.logspace(-6.0, 8.0, 57)


def gcv_weight(J, r, L, x0, grid=GRID) -> tuple[float, np.ndarray]:
    """(the weight minimising GCV, ``(len(grid), 3)`` rows of lambda, GCV, tr H)."""
    J, r, L, x0 = (np.asarray(a, float) for a in (J, r, L, x0))
    n = J.shape[0]
    JJ, Jr, LL = J.T @ J, J.T @ r, L.T @ L
    rows = []
    for lam in grid:
        A = JJ + lam * LL
        Ai = np.linalg.pinv(A, rcond=1e-12, hermitian=True)
        d = -Ai @ (Jr + lam * LL @ x0)
        rn = r + J @ d
        tr = float(np.trace(J @ Ai @ J.T))
        den = max(n - tr, 1e-12)
        rows.append((lam, n * float(rn @ rn) / den**2, tr))
    table = np.asarray(rows)
    return float(table[int(np.argmin(table[:, 1])), 0]), table
