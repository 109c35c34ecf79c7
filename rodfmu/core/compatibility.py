"""Compatibility rows that are the exact time derivatives of the rod's own frame and chord maps.

The box rows of eqs. (3)–(4) in their plain form, ``κ̄̇ = ω' + κ̄ × ω̄`` and
``v' + κ̄ × v̄ = ω̄ × e3``, are the time derivatives of the cell maps of
kinematics.py (Cayley frame step, chord) only up to O(ds²) terms that are
quadratic in the motion. Those terms are what made the far support drift: a
discrete rod whose rows are not the derivative of its own geometry has no
reason to keep its end where the geometry puts it. Differentiating the cell
maps, with ṙ_j = R_j v_j and Ṙ_j = R_j ω̂_j at the nodes, gives exactly

    OC   κ̄̇ = ω' + κ̄ × ω̄ + c (κ̄·ω') κ̄,                          c = ds²/4
    PC   v' + κ̄ × v̄ = ω̄ × d + c κ̄ × (ω' × d) + ḋ,                 d = e3 − c κ̄3 κ̄ / s,

with s = 1 + c |κ̄|² and ḋ the rate of d along κ̄̇ of the OC row. So the
rows the stepper solves get the corrections below (added to G, like every other
nonlinear term); with them the far end's pose is an exact invariant of the
semi-discrete dynamics, and the projection of supports.py only removes the
time integrator's O(dt³) per step. Linearised about a straight rod the
corrections vanish: the linear beam is unchanged.

The Jacobian is taken by the complex step in κ̄ (the corrections are rational in it) and
exactly in ω̄, ω' (they are linear in those): exact to round-off and free of
hand-derivation slips.
"""
import numpy as np
from numba import njit

from .layout import KAP, OMG, ROW_OC, ROW_PC

COMPLEX_STEP = 1e-30


@njit(cache=True)
def _corrections(k, w, p, c, out):
    """out (6,) = (PC, OC) corrections for κ̄ = k, ω̄ = w, ω' = p (any float/complex dtype)."""
    s = 1.0 + c * (k[0] * k[0] + k[1] * k[1] + k[2] * k[2])
    kp = k[0] * p[0] + k[1] * p[1] + k[2] * p[2]
    # u = κ̄̇ implied by the OC row
    u0 = p[0] + k[1] * w[2] - k[2] * w[1] + c * kp * k[0]
    u1 = p[1] + k[2] * w[0] - k[0] * w[2] + c * kp * k[1]
    u2 = p[2] + k[0] * w[1] - k[1] * w[0] + c * kp * k[2]
    # d = e3 − c k3 k / s and its rate
    a = c * k[2] / s
    d0 = -a * k[0]
    d1 = -a * k[1]
    d2 = 1.0 - a * k[2]
    ku = k[0] * u0 + k[1] * u1 + k[2] * u2
    b = 2.0 * c * c * k[2] * ku / (s * s)
    dd0 = -(c / s) * (k[2] * u0 + u2 * k[0]) + b * k[0]
    dd1 = -(c / s) * (k[2] * u1 + u2 * k[1]) + b * k[1]
    dd2 = -(c / s) * (k[2] * u2 + u2 * k[2]) + b * k[2]
    # ω̄ × (d − e3)
    e0, e1, e2 = d0, d1, d2 - 1.0
    t0 = w[1] * e2 - w[2] * e1
    t1 = w[2] * e0 - w[0] * e2
    t2 = w[0] * e1 - w[1] * e0
    # c κ̄ × (ω' × d)
    q0 = p[1] * d2 - p[2] * d1
    q1 = p[2] * d0 - p[0] * d2
    q2 = p[0] * d1 - p[1] * d0
    t0 += c * (k[1] * q2 - k[2] * q1)
    t1 += c * (k[2] * q0 - k[0] * q2)
    t2 += c * (k[0] * q1 - k[1] * q0)
    # PC row: −v' − κ̄×v̄ + ω̄×e3 + [ω̄×(d − e3) + c κ̄×(ω'×d) + ḋ] = 0
    out[0] = t0 + dd0
    out[1] = t1 + dd1
    out[2] = t2 + dd2
    # OC row: κ̄̇ − ω' − κ̄×ω̄ − c (κ̄·ω') κ̄ = 0
    out[3] = -c * kp * k[0]
    out[4] = -c * kp * k[1]
    out[5] = -c * kp * k[2]


@njit(cache=True)
def add_compatibility(yb, dy, ds, out):
    """out[ROW_PC:ROW_PC+3], out[ROW_OC:ROW_OC+3] += corrections at cell values ȳ, y'."""
    corr = np.empty(6)
    _corrections(yb[KAP:KAP + 3], yb[OMG:OMG + 3], dy[OMG:OMG + 3], 0.25 * ds * ds, corr)
    for i in range(3):
        out[ROW_PC + i] += corr[i]
        out[ROW_OC + i] += corr[3 + i]


@njit(cache=True)
def compatibility_jacobian(yb, dy, ds, jb, jd):
    """jb, jd (12, 12) = ∂(corrections)/∂ȳ, ∂/∂y' (overwritten; only PC/OC rows, κ/ω columns).

    The corrections are linear in (ω̄, ω') at fixed κ̄ and vanish at ω̄ = ω' = 0, so those six
    columns are the corrections at unit vectors, in real arithmetic; only the κ̄ columns need
    the complex step."""
    jb[:, :] = 0.0
    jd[:, :] = 0.0
    c = 0.25 * ds * ds
    z = np.empty(9, dtype=np.complex128)
    for i in range(3):
        z[i] = yb[KAP + i]
        z[3 + i] = yb[OMG + i]
        z[6 + i] = dy[OMG + i]
    corr = np.empty(6, dtype=np.complex128)
    for col in range(3):
        z[col] += 1j * COMPLEX_STEP
        _corrections(z[0:3], z[3:6], z[6:9], c, corr)
        z[col] -= 1j * COMPLEX_STEP
        for r in range(6):
            jb[(ROW_PC if r < 3 else ROW_OC) + r % 3, KAP + col] = corr[r].imag / COMPLEX_STEP
    k = yb[KAP:KAP + 3]
    unit = np.zeros(6)                    # (ω̄, ω') = a unit vector
    lin = np.empty(6)
    for col in range(6):
        unit[col] = 1.0
        _corrections(k, unit[0:3], unit[3:6], c, lin)
        unit[col] = 0.0
        for r in range(6):
            row = (ROW_PC if r < 3 else ROW_OC) + r % 3
            if col < 3:
                jb[row, OMG + col] = lin[r]
            else:
                jd[row, OMG + col - 3] = lin[r]
