"""Box scheme in s, generalized-α weighting in t: residual and banded Jacobian.

On cell j (nodes j, j+1, length ds) with ``ȳ = (y_j + y_{j+1})/2`` and
``Δy = (y_{j+1} − y_j)/ds`` the twelve residual rows are

    R_j = α_m M ẏ̄_{n+1} + α_f [K Δy_{n+1} + G(ȳ_{n+1})] + h_j,
    h_j = (1 − α_m) M ẏ̄_n + (1 − α_f) [K Δy_n + G(ȳ_n)]    (fixed during a step)

with nodal rates ``ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n`` (generalized_alpha.py;
the kernels receive the level-n weights 1 − α_m and 1 − α_f). Six end
conditions at each end fix six components of the end node:
``y[node, idx[k]] = val[k]`` (clamped, pinned, free, driven are choices of idx).

Rows ordered [6 at s = 0 | cell 0 | … | cell N−1 | 6 at s = L], unknowns node by
node: row 6 + 12j + i couples columns 12j … 12j + 23, so the matrix has
``KL = KU = 17`` (banded.py). Rows are scaled by the characteristic sizes of
each balance law so that partial pivoting compares like with like.
"""
import numpy as np
from numba import njit

from .balance import balance, balance_jacobian, mass_times, stiffness_times
from .compatibility import add_compatibility, compatibility_jacobian
from .banded import band_add
from .layout import (FRC, KAP, NVAR, OMG, P_DS, P_EI1, P_EI2, P_GJ, P_J1, P_J2, P_J3, P_M,
                     ROW_AM, ROW_LM, ROW_OC, ROW_PC, S_COMPAT, S_ROTARY, VEL)

NBC = 6                       # end conditions per end
KL = NVAR + NBC - 1           # sub-diagonals
KU = NVAR + NBC - 1           # super-diagonals


@njit(cache=True)
def cell_history(y_n, yd_n, par, flags, fext_n, one_minus_alpha_m, one_minus_alpha_f, out):
    """out[j] = h_j (N, 12): the level-n part of every cell residual, weighted by
    1 − α_m (rates) and 1 − α_f (everything else)."""
    ncell = y_n.shape[0] - 1
    ds = par[P_DS]
    yb = np.empty(NVAR)
    dy = np.empty(NVAR)
    tmp = np.empty(NVAR)
    g = np.empty(NVAR)
    for j in range(ncell):
        for c in range(NVAR):
            yb[c] = 0.5 * (yd_n[j, c] + yd_n[j + 1, c])
        mass_times(yb, par, flags, tmp)
        for c in range(NVAR):
            out[j, c] = one_minus_alpha_m * tmp[c]
            yb[c] = 0.5 * (y_n[j, c] + y_n[j + 1, c])
            dy[c] = (y_n[j + 1, c] - y_n[j, c]) / ds
        stiffness_times(dy, par, tmp)
        balance(yb, par, flags, fext_n[j], g)
        if flags[S_COMPAT]:
            add_compatibility(yb, dy, ds, g)
        for c in range(NVAR):
            out[j, c] += one_minus_alpha_f * (tmp[c] + g[c])


@njit(cache=True)
def _mass_matrix(par, flags, out):
    """Dense M (12, 12) of balance.mass_times."""
    out[:, :] = 0.0
    for i in range(3):
        out[ROW_LM + i, VEL + i] = par[P_M]
        out[ROW_OC + i, KAP + i] = 1.0
    if flags[S_ROTARY]:
        out[ROW_AM, OMG] = par[P_J1]
        out[ROW_AM + 1, OMG + 1] = par[P_J2]
        out[ROW_AM + 2, OMG + 2] = par[P_J3]


@njit(cache=True)
def _stiffness_matrix(par, out):
    """Dense K (12, 12) of balance.stiffness_times."""
    out[:, :] = 0.0
    out[ROW_AM, KAP] = -par[P_EI1]
    out[ROW_AM + 1, KAP + 1] = -par[P_EI2]
    out[ROW_AM + 2, KAP + 2] = -par[P_GJ]
    for i in range(3):
        out[ROW_LM + i, FRC + i] = -1.0
        out[ROW_PC + i, VEL + i] = -1.0
        out[ROW_OC + i, OMG + i] = -1.0


@njit(cache=True)
def assemble(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
             rowscale, varscale, res, ab, want_jacobian):
    """Scaled residual ``res`` (12(N+1),) and, if asked, its Jacobian in ``ab`` (band storage).

    ``coef = (c_rate, c_hist, 1 − α_m, 1 − α_f)`` (AlphaCoefficients.newton_coefficients);
    ``bc_idx``/``bc_val`` (2, 6): end
    conditions at s = 0 (row 0) and s = L (row 1); ``rowscale`` (12,) scales
    cell rows, ``varscale`` (12,) the end-condition rows.
    Returns the largest scaled residual.
    """
    nnode = y.shape[0]
    ncell = nnode - 1
    ds = par[P_DS]
    c_rate, c_hist, one_minus_alpha_m, one_minus_alpha_f = coef[0], coef[1], coef[2], coef[3]
    alpha_m = 1.0 - one_minus_alpha_m        # weight of the level-(n+1) rates
    alpha_f = 1.0 - one_minus_alpha_f        # weight of the level-(n+1) K y' + G(y)
    yb = np.empty(NVAR)
    dy = np.empty(NVAR)
    rb = np.empty(NVAR)
    tmp = np.empty(NVAR)
    g = np.empty(NVAR)
    if want_jacobian:
        ab[:, :] = 0.0
        mm = np.empty((NVAR, NVAR))
        kk = np.empty((NVAR, NVAR))
        dg = np.empty((NVAR, NVAR))
        jb = np.empty((NVAR, NVAR))
        jd = np.empty((NVAR, NVAR))
        _mass_matrix(par, flags, mm)
        _stiffness_matrix(par, kk)
    # end conditions
    for e in range(2):
        node = 0 if e == 0 else ncell
        row0 = 0 if e == 0 else NBC + NVAR * ncell
        for k in range(NBC):
            c = bc_idx[e, k]
            s = 1.0 / varscale[c]
            res[row0 + k] = (y[node, c] - bc_val[e, k]) * s
            if want_jacobian:
                band_add(ab, KL, KU, row0 + k, NVAR * node + c, s)
    # cells
    for j in range(ncell):
        for c in range(NVAR):
            r0 = c_rate * (y[j, c] - y_n[j, c]) - c_hist * yd_n[j, c]
            r1 = c_rate * (y[j + 1, c] - y_n[j + 1, c]) - c_hist * yd_n[j + 1, c]
            rb[c] = 0.5 * (r0 + r1)
            yb[c] = 0.5 * (y[j, c] + y[j + 1, c])
            dy[c] = (y[j + 1, c] - y[j, c]) / ds
        mass_times(rb, par, flags, tmp)
        stiffness_times(dy, par, g)
        for c in range(NVAR):
            tmp[c] = alpha_m * tmp[c] + alpha_f * g[c]
        balance(yb, par, flags, fext[j], g)
        if flags[S_COMPAT]:
            add_compatibility(yb, dy, ds, g)
        row0 = NBC + NVAR * j
        for c in range(NVAR):
            res[row0 + c] = (tmp[c] + alpha_f * g[c] + hist[j, c]) * rowscale[c]
        if want_jacobian:
            balance_jacobian(yb, par, flags, dg)
            if flags[S_COMPAT]:
                compatibility_jacobian(yb, dy, ds, jb, jd)
            else:
                jb[:, :] = 0.0
                jd[:, :] = 0.0
            for i in range(NVAR):
                s = rowscale[i]
                for c in range(NVAR):
                    common = 0.5 * (alpha_m * c_rate * mm[i, c] + alpha_f * (dg[i, c] + jb[i, c]))
                    step = alpha_f * (kk[i, c] + jd[i, c]) / ds
                    if common != 0.0 or step != 0.0:
                        band_add(ab, KL, KU, row0 + i, NVAR * j + c, (common - step) * s)
                        band_add(ab, KL, KU, row0 + i, NVAR * (j + 1) + c, (common + step) * s)
    rmax = 0.0
    for i in range(res.shape[0]):
        rmax = max(rmax, abs(res[i]))
    return rmax
