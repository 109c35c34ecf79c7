"""The exact derivative of one converged generalized-α step: what the orbit solvers stand on.

A step solves R(y₁; y₀, ẏ₀) = 0 (:class:`~rodfmu.stepper.Stepper`). Its tangent is

    δy₁ = −(∂R/∂y₁)⁻¹ (∂R/∂y₀ δy₀ + ∂R/∂ẏ₀ δẏ₀),

and all three matrices are the box scheme's band Jacobian, assembled by the kernels the step
itself uses: R is affine in ẏ₀ and in y₀'s rate term, and its dependence on y₀ through the
level-n history is the same cell Jacobian evaluated at y₀ with other weights
(:meth:`StepTangent.history_jacobians`). This module owns that knowledge of the core's band
layout, so that the callers (``rodfmu.orbits``) see vectors and matrices only.

Only the step's own rows are differentiated: no far support held in the step, no kick.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import lapack

from .core import layout as lay
from .core.banded import band_width
from .core.discretization import KL, KU, NBC, assemble, cell_history


class StepRows:
    """The residual of a step and its band Jacobians for one model (its packed parameters,
    flags, scales and end values; the loads as they are set when called)."""

    def __init__(self, model):
        self.model = model
        n = model.scene.numerics.N
        self.ny = lay.NVAR * (n + 1)
        self._fext = np.zeros((n, 3))                # autonomous: no kick
        self._hist = np.empty((n, lay.NVAR))
        self._strain_rates = np.zeros((n, 3))        # read by the conjugate rows only
        self._scratch_band = np.empty((self.ny, band_width(KL, KU)))

    def residual(self, y, y_n, yd_n, coef) -> np.ndarray:
        """The scaled residual (12(N+1),) of a step with coefficients ``coef`` from
        (``y_n``, ``yd_n``) at ``y``."""
        return self._assemble(y, y_n, yd_n, coef, False)[0]

    def _assemble(self, y, y_n, yd_n, coef, jacobian):
        m = self.model
        cell_history(y_n, yd_n, self._strain_rates, m.par, m.flags, self._fext, coef[2],
                     coef[3], self._hist)
        ab = np.empty((self.ny, band_width(KL, KU))) if jacobian else self._scratch_band
        res = np.empty(self.ny)
        assemble(y, y_n, yd_n, self._hist, m.par, m.flags, self._fext, coef, m.bc_idx,
                 m.bc_val, m.rowscale, m.varscale, res, ab, jacobian)
        return res, ab

    def tangent(self, y1, y0, yd0, coef) -> "StepTangent":
        """The tangent of the converged step from (``y0``, ``yd0``) to ``y1``."""
        _, ab = self._assemble(y1, y0, yd0, coef, True)
        lu, piv, info = lapack.dgbtrf(np.ascontiguousarray(ab.T), KL, KU)
        if info != 0:
            raise np.linalg.LinAlgError(f"the step Jacobian is singular (dgbtrf info {info})")
        dy0, dyd0 = self.history_jacobians(y0, yd0, coef)
        history = sparse.hstack([_band_to_sparse(dy0), _band_to_sparse(dyd0)]).tocsr()
        return StepTangent(lu, piv, history)

    def history_jacobians(self, y0, yd0, coef):
        """∂R/∂y₀ and ∂R/∂ẏ₀ as band arrays (cell rows; the end rows do not depend on level n).

        ``assemble`` at a state z with coefficients (c, c_h, a_m', a_k') differentiates to
        ½[(1 − a_m') c M + (1 − a_k') G'] ± (1 − a_k') K/ds per cell. R's level-n part is
        −(1 − a_m) c_rate M ȳ₀ + a_k [K Δy₀ + G(ȳ₀)] + [a_m − (1 − a_m) c_hist] M ẏ̄₀, so
        the same kernel at y₀ with c = −c_rate, a_k' = 1 − a_k gives ∂R/∂y₀, and with
        c = [a_m − (1 − a_m) c_hist]/(1 − a_m), a_k' = 1 (no stiffness) gives ∂R/∂ẏ₀.
        """
        c_rate, c_hist, a_m, a_k = coef
        wm = 1.0 - a_m
        _, dy0 = self._assemble(y0, y0, yd0, np.array([-c_rate, 0.0, a_m, 1.0 - a_k]), True)
        _, dyd0 = self._assemble(y0, y0, yd0,
                                 np.array([(a_m - wm * c_hist) / wm, 0.0, a_m, 1.0]), True)
        for ab in (dy0, dyd0):
            _clear_end_rows(ab, self.ny)
        return dy0, dyd0


class StepTangent:
    """The factored ∂R/∂y₁ of a converged step and [∂R/∂y₀ | ∂R/∂ẏ₀] (sparse)."""

    def __init__(self, lu, piv, history):
        self.lu, self.piv, self.history = lu, piv, history

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """−(∂R/∂y₁)⁻¹ rhs for ``rhs`` (12(N+1),) or (12(N+1), k)."""
        return -lapack.dgbtrs(self.lu, KL, KU, rhs, self.piv)[0]

    def apply(self, V: np.ndarray) -> np.ndarray:
        """δy₁ for the columns of V = [δy₀; δẏ₀] (24(N+1), k)."""
        return self.solve(self.history @ V)

    @property
    def nbytes(self) -> int:
        h = self.history
        return (self.lu.nbytes + self.piv.nbytes + h.data.nbytes + h.indices.nbytes
                + h.indptr.nbytes)


def _clear_end_rows(ab, n):
    """Zero the end-condition rows (first and last NBC) of a band matrix in this layout."""
    d = KL + KU
    for i in list(range(NBC)) + list(range(n - NBC, n)):
        for j in range(max(0, i - KL), min(n, i + KU + 1)):
            ab[j, d + i - j] = 0.0


def _band_to_sparse(ab):
    """A in scipy's DIA format from the core's band layout (ab[j, kl + ku + i − j] = A[i, j]:
    the column of ab for offset j − i is exactly DIA's data row of that offset)."""
    d = KL + KU
    offsets = np.arange(-KL, KU + 1)
    n = ab.shape[0]
    return sparse.dia_matrix((ab[:, d - offsets].T, offsets), shape=(n, n))
