"""Dead loads: gravity (with buoyancy) on every cell and world-fixed forces at the ends.

The balance laws are written in the body frame, where a follower force is a
constant and a world-fixed ("dead") load is not: its body-frame image turns with
the section. With the frames R_k of the nodes (the box scheme's Cayley map
R_{j+1} = R_j cay(x_j) from the s = 0 pose, kinematics.py), the weight per unit length
w [N/m] (global) is γ_k = R_kᵀ w at node k, and cell j carries the applied force density

    φ_j = (I − x̂_j) γ_j = (I + x̂_j) γ_{j+1},     x_j = (ds/2) k̃_j,

the two forms being equal because γ_{j+1} = cay(x_j)ᵀ γ_j; that is also how γ is carried
from node to node, γ_{j+1} = (I + x̂_j)⁻¹ φ_j, without the frames. With this φ the static
linear-momentum row of the cell, (I + x̂) f_{j+1} − (I − x̂) f_j = ds φ_j (box scheme),
says exactly R_{j+1} f_{j+1} − R_j f_j = ds w: every cell's weight reaches the
supports in full, to round-off, at any N (the cell mean of γ would miss it by O(ds²)).
An end force P [N] (global) fixes the end's force rows to its image:
f(L) = R_Nᵀ P_L at s = L, f(0) = −R_0ᵀ P_0 at s = 0.

The rows stay exact: φ and the end values are rebuilt from the iterate at every
residual. The frames depend on every cell before the node, so the exact Jacobian
is dense; the banded one keeps the local part only, the turn of node k's frame
by its own angular velocity, δγ_k = γ_k × δθ_k with δθ_k = τ δω_k and
τ = α_f/(α_m c_rate), the ratio of the OC rows' weights (κ̇ = ω' to first order).
Newton then converges to the same answer at a rate of the size of the missing
coupling (measured in docs/dead_loads.md); a static solve (c_rate = 0) has no
such term, so base states with dead loads are not offered.

Everything travels in one tuple (:func:`dead_block`, :data:`D_*`); with no dead
load the residual skips it in one test.
"""
import math

import numpy as np
from numba import njit

from .banded import band_add
from .cell_law import cell_strains
from .kinematics import quat_exp, quat_mul, rotate_back
from .layout import FRC, NVAR, OMG, P_DS, ROW_LM

# floats: on (1/0), w [N/m] (3), P_0 [N] (3), P_L [N] (3), the s = 0 quaternion at the start of
# the step (4), dt [s], 1 if the s = 0 section turns with ω(0) (a start that is not clamped)
D_ON, D_W, D_P0, D_PL, D_Q0, D_DT, D_TURNS, D_REPLAY = 0, 1, 4, 7, 10, 14, 15, 16
NDF = 17
# arrays: floats, cell strains (N, 3 or 6), images γ_k of w (N+1, 3), the other applied force
# density (the kick) at the step's level (N, 3), the end rows' values without dead loads
# (2, 6), images of P_0 and P_L (2, 3), q0 scratch (4,), and the images the last Jacobian was
# built from (N+3, 3): γ_k, then P_0's and P_L's, which a snapshot carries so that a restored
# factor is rebuilt bit for bit (D_REPLAY: use them once)
(DB_FLOATS, DB_KC, DB_IMG, DB_KICK, DB_BC, DB_PIMG, DB_Q, DB_JAC) = range(8)


def dead_block(n_nodes: int, on: bool):
    """The arrays of the dead loads of a rod of ``n_nodes`` nodes (``on`` False: a block of
    two nodes that the kernels skip)."""
    n = n_nodes if on else 2
    fl = np.zeros(NDF)
    fl[D_ON] = 1.0 if on else 0.0
    fl[D_Q0] = 1.0
    return (fl, np.zeros((n - 1, 3)), np.zeros((n, 3)), np.zeros((n - 1, 3)),
            np.zeros((2, 6)), np.zeros((2, 3)), np.zeros(4),
            np.zeros((n_nodes + 2, 3)))       # the rod's size on or off: one snapshot layout


@njit(cache=True)
def _carry(x0, x1, x2, g):
    """Carry the body image ``g`` (3,) of a world vector across a cell of Cayley parameter
    x, in place: g ← cay(x)ᵀ g = (I + x̂)⁻¹ u with u = (I − x̂) g, which is returned (the cell's
    load, φ_j for the weight); no frames needed."""
    u0 = g[0] - (x1 * g[2] - x2 * g[1])
    u1 = g[1] - (x2 * g[0] - x0 * g[2])
    u2 = g[2] - (x0 * g[1] - x1 * g[0])
    s = 1.0 + x0 * x0 + x1 * x1 + x2 * x2
    xu = x0 * u0 + x1 * u1 + x2 * u2
    g[0] = (u0 - (x1 * u2 - x2 * u1) + x0 * xu) / s
    g[1] = (u1 - (x2 * u0 - x0 * u2) + x1 * xu) / s
    g[2] = (u2 - (x0 * u1 - x1 * u0) + x2 * xu) / s
    return u0, u1, u2


@njit(cache=True)
def dead_loads(y, y_n, par, flags, dead, fext, bc_idx, bc_val, moved):
    """Put the dead loads of state ``y`` into ``fext`` (N, 3) [N/m] (on top of the block's
    kick) and, if ``bc_val`` is not empty, into the end rows' values: f(L) = R_Nᵀ P_L,
    f(0) = −R_0ᵀ P_0 where the end fixes f. ``moved``: the s = 0 section of ``y`` has turned
    over the step from ``y_n`` (mean ω(0) times dt, as observers.Pose.advance turns it);
    else it is the step's starting one. The images are carried from node to node by the
    cells' Cayley maps (R_{j+1} = R_j cay(x_j), kinematics.py), O(N) and no frame rebuilt.
    Returns False if a cell law has no solution (the conjugate rows)."""
    fl = dead[DB_FLOATS]
    if fl[D_ON] == 0.0:
        return True
    kc, img, kick, bcv, pimg, q0 = (dead[DB_KC], dead[DB_IMG], dead[DB_KICK], dead[DB_BC],
                                    dead[DB_PIMG], dead[DB_Q])
    for i in range(4):
        q0[i] = fl[D_Q0 + i]
    if moved and fl[D_TURNS] != 0.0:
        wb = 0.5 * (y_n[0, OMG:OMG + 3] + y[0, OMG:OMG + 3])
        dq = np.empty(4)
        qm = np.empty(4)
        quat_exp(wb, fl[D_DT], dq)
        quat_mul(q0, dq, qm)
        nrm = math.sqrt(qm[0] ** 2 + qm[1] ** 2 + qm[2] ** 2 + qm[3] ** 2)
        for i in range(4):
            q0[i] = qm[i] / nrm
    if not cell_strains(y, par, flags, kc):
        return False
    end_load = bc_val.shape[0] != 0
    rotate_back(q0, fl[D_W:D_W + 3], img[0])
    rotate_back(q0, fl[D_PL:D_PL + 3], pimg[1])       # carried to s = L with the weight's image
    rotate_back(q0, fl[D_P0:D_P0 + 3], pimg[0])
    h = 0.5 * par[P_DS]
    for j in range(kc.shape[0]):
        x0, x1, x2 = h * kc[j, 0], h * kc[j, 1], h * kc[j, 2]
        img[j + 1, :] = img[j, :]
        u0, u1, u2 = _carry(x0, x1, x2, img[j + 1])  # φ_j = (I − x̂_j) γ_j, and γ_{j+1}
        fext[j, 0] = kick[j, 0] + u0
        fext[j, 1] = kick[j, 1] + u1
        fext[j, 2] = kick[j, 2] + u2
        if end_load:
            _carry(x0, x1, x2, pimg[1])
    if not end_load:
        return True
    for e in range(2):
        sign = -1.0 if e == 0 else 1.0
        for k in range(bc_idx.shape[1]):
            c = bc_idx[e, k]
            bc_val[e, k] = bcv[e, k]
            if FRC <= c < FRC + 3:
                bc_val[e, k] += sign * pimg[e, c - FRC]
    return True


@njit(cache=True)
def _skew_band(ab, kl, ku, row, col, a, scale, rowscale, varscale_row):
    """ab[row + i, col + c] += scale · [a]×[i, c] · rowscale[i] / varscale_row[i]."""
    band_add(ab, kl, ku, row + 0, col + 1, -scale * a[2] * rowscale[0] / varscale_row[0])
    band_add(ab, kl, ku, row + 0, col + 2, scale * a[1] * rowscale[0] / varscale_row[0])
    band_add(ab, kl, ku, row + 1, col + 0, scale * a[2] * rowscale[1] / varscale_row[1])
    band_add(ab, kl, ku, row + 1, col + 2, -scale * a[0] * rowscale[1] / varscale_row[1])
    band_add(ab, kl, ku, row + 2, col + 0, -scale * a[1] * rowscale[2] / varscale_row[2])
    band_add(ab, kl, ku, row + 2, col + 1, scale * a[0] * rowscale[2] / varscale_row[2])


@njit(cache=True)
def dead_load_jacobian(dead, coef, bc_idx, rowscale, varscale, ab, kl, ku, nbc):
    """Add the local part of the dead loads' Jacobian (module docstring) to the band ``ab``:
    the LM rows of each cell and the end force rows, in the columns of the nodes' ω."""
    fl = dead[DB_FLOATS]
    c_rate, alpha_m, alpha_f = coef[0], 1.0 - coef[2], 1.0 - coef[3]
    if fl[D_ON] == 0.0 or c_rate <= 0.0:
        return
    tau = alpha_f / (alpha_m * c_rate)
    jac = dead[DB_JAC]
    nimg = dead[DB_IMG].shape[0]
    if fl[D_REPLAY] != 0.0:               # a restored factor: the images it was built from
        fl[D_REPLAY] = 0.0
    else:
        jac[:nimg] = dead[DB_IMG]
        jac[nimg:] = dead[DB_PIMG]
    img, pimg = jac[:nimg], jac[nimg:]
    ones = np.ones(3)
    lm_scale = rowscale[ROW_LM:ROW_LM + 3]
    ncell = img.shape[0] - 1
    for j in range(ncell):
        row = nbc + NVAR * j + ROW_LM
        for k in (j, j + 1):
            # res_LM = … − α_f φ_j,  ∂φ_j/∂ω_k ≈ ½ [γ_k]× τ
            _skew_band(ab, kl, ku, row, NVAR * k + OMG, img[k], -0.5 * alpha_f * tau,
                       lm_scale, ones)
    for e in range(2):
        node = 0 if e == 0 else ncell
        row0 = 0 if e == 0 else nbc + NVAR * ncell
        sign = -1.0 if e == 0 else 1.0
        k0 = -1
        for k in range(bc_idx.shape[1]):
            if bc_idx[e, k] == FRC and k + 2 < bc_idx.shape[1] and bc_idx[e, k + 2] == FRC + 2:
                k0 = k
        if k0 < 0:
            continue                      # the end fixes no full force: nothing to add
        # res = (f − bc_val)/varscale, bc_val = … + sign R_nodeᵀ P: ∂/∂ω = −sign [p]× τ
        _skew_band(ab, kl, ku, row0 + k0, NVAR * node + OMG, pimg[e], -sign * tau, ones,
                   varscale[FRC:FRC + 3])
