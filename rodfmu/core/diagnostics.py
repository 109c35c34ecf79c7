"""Energies, powers and end loads of a rod state (paper eqs. 8–11). Outputs only.

Integrals over s use the cell midpoint values ``ȳ``, the same quadrature the
box scheme uses for every non-derivative term.
"""
import numpy as np
from numba import njit

from .cell_law import cell_strains
from .drag import drag_force
from .kinematics import rotate
from .layout import (DRAG_NONE, FRC, KAP, OMG, P_CE, P_CS, P_DRAG_N, P_DRAG_T, P_DS, P_EI1,
                     P_EI2, P_FOLLOW, P_GJ, P_J1, P_J2, P_J3, P_M, S_DRAG, S_FOLLOW, S_ROTARY,
                     S_STRETCH, VEL)


@njit(cache=True)
def energies(y, par, flags, out):
    """out (5,) = (E_B, E_T, E_K translational, E_K rotational, E_S stretch and shear) [J];
    the strain energies are those of the cell strains (κ̄, or the conjugate rows' k̃:
    cell_law.py), E_S = ½ Σ ds f̄·C f̄ (0 for the Kirchhoff rod)."""
    ds = par[P_DS]
    eb = et = ekt = ekr = es = 0.0
    kt = np.empty((y.shape[0] - 1, 3))
    cell_strains(y, par, flags, kt)
    for j in range(y.shape[0] - 1):
        k1, k2, k3 = kt[j, 0], kt[j, 1], kt[j, 2]
        eb += par[P_EI1] * k1 * k1 + par[P_EI2] * k2 * k2
        et += par[P_GJ] * k3 * k3
        vv = 0.0
        for i in range(3):
            vi = 0.5 * (y[j, VEL + i] + y[j + 1, VEL + i])
            vv += vi * vi
        ekt += par[P_M] * vv
        if flags[S_ROTARY]:
            for i, jm in enumerate((par[P_J1], par[P_J2], par[P_J3])):
                wi = 0.5 * (y[j, OMG + i] + y[j + 1, OMG + i])
                ekr += jm * wi * wi
        if flags[S_STRETCH]:
            for i, c in enumerate((par[P_CS], par[P_CS], par[P_CE])):
                fi = 0.5 * (y[j, FRC + i] + y[j + 1, FRC + i])
                es += c * fi * fi
    out[4] = 0.5 * ds * es
    out[0] = 0.5 * ds * eb
    out[1] = 0.5 * ds * et
    out[2] = 0.5 * ds * ekt
    out[3] = 0.5 * ds * ekr


@njit(cache=True)
def load_powers(y, par, flags, fext, out):
    """out (3,) = power [W] of (follower force density, drag, applied force density ``fext``)."""
    ds = par[P_DS]
    pf = pd = pe = 0.0
    vb = np.empty(3)
    fd = np.empty(3)
    for j in range(y.shape[0] - 1):
        for i in range(3):
            vb[i] = 0.5 * (y[j, VEL + i] + y[j + 1, VEL + i])
        if flags[S_FOLLOW]:
            pf -= par[P_FOLLOW] * vb[2]           # f_e · v with f_e = −F a3
        if flags[S_DRAG] != DRAG_NONE:
            drag_force(vb, flags[S_DRAG], par[P_DRAG_N], par[P_DRAG_T], fd)
            pd += fd[0] * vb[0] + fd[1] * vb[1] + fd[2] * vb[2]
        pe += fext[j, 0] * vb[0] + fext[j, 1] * vb[1] + fext[j, 2] * vb[2]
    out[0] = ds * pf
    out[1] = ds * pd
    out[2] = ds * pe


@njit(cache=True)
def end_power(y, par):
    """Power [W] the ends deliver to the rod: f·v + q·ω at s = L minus the same at s = 0."""
    b = (par[P_EI1], par[P_EI2], par[P_GJ])
    p = 0.0
    for sign, k in ((-1.0, 0), (1.0, y.shape[0] - 1)):
        for i in range(3):
            p += sign * (y[k, FRC + i] * y[k, VEL + i] + b[i] * y[k, KAP + i] * y[k, OMG + i])
    return p


@njit(cache=True)
def end_loads(y, par, q0, qL, out):
    """out (4, 3) = F0, M0, FL, ML: force and moment the rod exerts on its supports, global [N, N m]."""
    n = y.shape[0] - 1
    loc = np.empty(3)
    g = np.empty(3)
    b = (par[P_EI1], par[P_EI2], par[P_GJ])
    for row, k, q, sign in ((0, 0, q0, 1.0), (2, n, qL, -1.0)):
        for i in range(3):
            loc[i] = sign * y[k, FRC + i]
        rotate(q, loc, g)
        out[row, :] = g
        for i in range(3):
            loc[i] = sign * b[i] * y[k, KAP + i]
        rotate(q, loc, g)
        out[row + 1, :] = g


@njit(cache=True)
def follower_moment(quats, centerline, par, out):
    """out (3,) = ∫ R × (−F a3) ds about the origin, global components [N m] (paper Fig. 4)."""
    ds = par[P_DS]
    e3 = np.array([0.0, 0.0, 1.0])
    a = np.empty(3)
    out[:] = 0.0
    for j in range(centerline.shape[0] - 1):
        rotate(quats[j], e3, a)
        t0 = a.copy()
        rotate(quats[j + 1], e3, a)
        for i in range(3):
            a[i] = -par[P_FOLLOW] * 0.5 * (t0[i] + a[i])
        rb = 0.5 * (centerline[j] + centerline[j + 1])
        out[0] += ds * (rb[1] * a[2] - rb[2] * a[1])
        out[1] += ds * (rb[2] * a[0] - rb[0] * a[2])
        out[2] += ds * (rb[0] * a[1] - rb[1] * a[0])
