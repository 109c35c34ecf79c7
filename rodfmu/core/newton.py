"""Newton's method on one implicit step, inside numba (scipy's ``solve_bdf_system`` shape).

Every iteration re-assembles the exact Jacobian and factors it (banded LU,
O(N)). Converged when the largest scaled update is below ``tol``, or when the
scaled residual is below ``RESIDUAL_FLOOR · tol`` before an update: near a
gauge mode (the indeterminate tension of a taut rod, the neutral rotation of
clamped–clamped equilibria) the Jacobian is nearly singular and updates along
that mode are round-off, not progress (likewise updates that stop shrinking
within ``STALL · tol``). Stops early
when the updates stop contracting (rate ≥ 1 from the third iteration on), so
that the caller can cut the step instead of iterating in vain.
"""
import math

import numpy as np
from numba import njit

from .banded import band_lu, band_solve
from .discretization import KL, KU, assemble
from .layout import NVAR

RESIDUAL_FLOOR = 1e-3
STALL = 100.0
CONVERGED, MAX_ITERATIONS, DIVERGED, SINGULAR, NOT_FINITE = 0, 1, 2, 3, 4
STATUS_TEXT = {
    CONVERGED: "converged",
    MAX_ITERATIONS: "Newton did not converge within the iteration limit",
    DIVERGED: "Newton diverged (updates stopped contracting)",
    SINGULAR: "the Jacobian is singular",
    NOT_FINITE: "the solution became NaN or infinite",
}


@njit(cache=True)
def newton_solve(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                 rowscale, varscale, tol, max_iter, ab, ipiv, res, out):
    """Solve the step's residual for ``y`` (N+1, 12) in place, starting from its content.

    ``out`` (3,) receives (iterations, last scaled update, last scaled residual).
    Returns a status code (CONVERGED, ...).
    """
    nnode = y.shape[0]
    prev = np.inf
    for it in range(1, max_iter + 1):
        rnorm = assemble(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                         rowscale, varscale, res, ab, True)
        out[0] = it
        out[2] = rnorm
        if not math.isfinite(rnorm):
            return NOT_FINITE
        if rnorm <= RESIDUAL_FLOOR * tol:
            out[1] = 0.0
            return CONVERGED
        if band_lu(ab, KL, KU, ipiv) != 0:
            return SINGULAR
        band_solve(ab, KL, KU, ipiv, res)
        dnorm = 0.0
        for k in range(nnode):
            for c in range(NVAR):
                d = res[NVAR * k + c]
                y[k, c] -= d
                dnorm = max(dnorm, abs(d) / varscale[c])
        out[1] = dnorm
        if not math.isfinite(dnorm):
            return NOT_FINITE
        if dnorm <= tol:
            return CONVERGED
        if it >= 3 and dnorm >= prev:
            # updates that stall within STALL·tol are round-off of an ill-conditioned system
            return CONVERGED if dnorm <= STALL * tol else DIVERGED
        prev = dnorm
    return MAX_ITERATIONS
