"""Frames and centerline of the discrete rod, rebuilt from its cell strains by the box scheme's
own cell map.

Quaternions are (w, x, y, z), body-to-global. On cell j the box scheme averages
κ, and its orientation-compatibility and momentum rows are, for a rod at rest,
exactly the statements that the nodal frames are related by the **Cayley map**
of ``x = (ds/2) κ̄_j`` (with the conjugate rows, of the cell strain k̃_j instead: cell_law.py):

    R_{j+1} = R_j cay(x),    cay(x) = (I − x̂)⁻¹ (I + x̂),    quaternion ∝ (1, x),

and that the nodal positions are related by the chord

    r_{j+1} − r_j = ds R_j (e3 + x × e3) / (1 + |x|²).

With these two maps (and only with them) the static box rows are a discrete
conservation law: the internal force R_j f_j is the same at every node of an
unloaded cell, and the internal moment changes by exactly the moment of that
force about the chord, so the support reactions of any discrete equilibrium
balance to round-off. Both maps are second order in ds. (The exponential map
per cell, used before, is second order too but fits none of the box rows
exactly; its error was the far support's drift.)
"""
import math

import numpy as np
from numba import njit


@njit(cache=True)
def quat_mul(p, q, out):
    """out = p ⊗ q."""
    w = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    x = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    y = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    z = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    out[0] = w
    out[1] = x
    out[2] = y
    out[3] = z


@njit(cache=True)
def quat_exp(theta, scale, out):
    """Unit quaternion of the rotation vector ``scale · theta``."""
    a = scale * math.sqrt(theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2)
    out[0] = math.cos(0.5 * a)
    s = 0.5 * scale * (math.sin(0.5 * a) / (0.5 * a) if a > 1e-12 else 1.0 - a * a / 24.0)
    for i in range(3):
        out[i + 1] = s * theta[i]


@njit(cache=True)
def quat_cayley(x, out):
    """Unit quaternion of cay(x) = (I − x̂)⁻¹(I + x̂): (1, x)/√(1 + |x|²)."""
    s = 1.0 / math.sqrt(1.0 + x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    out[0] = s
    for i in range(3):
        out[i + 1] = s * x[i]


@njit(cache=True)
def rotate(q, v, out):
    """out = R(q) v (body components → global)."""
    _rotate(q[0], q[1], q[2], q[3], v, out)


@njit(cache=True)
def rotate_back(q, v, out):
    """out = R(q)ᵀ v (global components → body): the rotation by q's conjugate."""
    _rotate(q[0], -q[1], -q[2], -q[3], v, out)


@njit(cache=True)
def _rotate(w, x, y, z, v, out):
    """out = R v for the unit quaternion (w, x, y, z): v + 2w (u × v) + 2u × (u × v)."""
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + y * tz - z * ty
    out[1] = v[1] + w * ty + z * tx - x * tz
    out[2] = v[2] + w * tz + x * ty - y * tx


@njit(cache=True)
def cell_chord(x, out):
    """Body-frame chord per unit length of a cell, (e3 + x × e3)/(1 + |x|²)."""
    s = 1.0 + x[0] ** 2 + x[1] ** 2 + x[2] ** 2
    out[0] = x[1] / s
    out[1] = -x[0] / s
    out[2] = 1.0 / s


@njit(cache=True)
def cell_chord_of(kc, j, x, out):
    """Cell j's chord per unit length: :func:`cell_chord`, or for a rod that stretches and
    shears (``kc`` of six columns, cell_law.cell_strains) (r̄ + x × r̄)/(1 + |x|²) with its
    strain r̄ = kc[j, 3:6], which makes the static box rows as exact a conservation law as r̄ = e3
    does (docs/stretch.md)."""
    if kc.shape[1] < 6:
        cell_chord(x, out)
        return
    r0, r1, r2 = kc[j, 3], kc[j, 4], kc[j, 5]
    s = 1.0 + x[0] ** 2 + x[1] ** 2 + x[2] ** 2
    out[0] = (r0 + x[1] * r2 - x[2] * r1) / s
    out[1] = (r1 + x[2] * r0 - x[0] * r2) / s
    out[2] = (r2 + x[0] * r1 - x[1] * r0) / s


@njit(cache=True)
def cell_parameter(kc, j, ds, out):
    """out (3,) = x_j = (ds/2) k̃_j, the Cayley parameter of cell j (``kc`` (N, 3): the cell
    strains [1/m], cell_law.cell_strains)."""
    for i in range(3):
        out[i] = 0.5 * ds * kc[j, i]


@njit(cache=True)
def mean_curvatures(y, out):
    """out (N, 3) = κ̄_j [1/m], the cell strains of the box and geometric rows."""
    for j in range(y.shape[0] - 1):
        for i in range(3):
            out[j, i] = 0.5 * (y[j, i] + y[j + 1, i])


@njit(cache=True)
def reconstruct(kc, ds, q0, r0, quats, centerline):
    """Frames ``quats`` (N+1, 4) and positions ``centerline`` (N+1, 3) [m] from the pose (q0, r0)
    at s = 0 and the cell strains ``kc`` (N, 3) [1/m], or (N, 6) with the stretch and shear
    strains of a Cosserat rod (cell_law.cell_strains)."""
    quats[0, :] = q0
    centerline[0, :] = r0
    x = np.empty(3)
    c = np.empty(3)
    dq = np.empty(4)
    t = np.empty(3)
    for j in range(kc.shape[0]):
        cell_parameter(kc, j, ds, x)
        cell_chord_of(kc, j, x, c)
        rotate(quats[j], c, t)
        for i in range(3):
            centerline[j + 1, i] = centerline[j, i] + ds * t[i]
        quat_cayley(x, dq)
        quat_mul(quats[j], dq, quats[j + 1])
        nrm = math.sqrt(quats[j + 1, 0] ** 2 + quats[j + 1, 1] ** 2 + quats[j + 1, 2] ** 2
                        + quats[j + 1, 3] ** 2)
        for i in range(4):
            quats[j + 1, i] /= nrm


@njit(cache=True)
def advance_pose(q0, r0, v_a, w_a, v_b, w_b, dt):
    """Move the s = 0 pose over one step with the mean end velocities (body frame); in place."""
    wb = 0.5 * (w_a + w_b)
    vb = 0.5 * (v_a + v_b)
    dq = np.empty(4)
    qm = np.empty(4)
    quat_exp(wb, 0.5 * dt, dq)
    quat_mul(q0, dq, qm)
    g = np.empty(3)
    rotate(qm, vb, g)
    for i in range(3):
        r0[i] += dt * g[i]
    quat_exp(wb, dt, dq)
    quat_mul(q0, dq, qm)
    nrm = math.sqrt(qm[0] ** 2 + qm[1] ** 2 + qm[2] ** 2 + qm[3] ** 2)
    for i in range(4):
        q0[i] = qm[i] / nrm
