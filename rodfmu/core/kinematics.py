"""Orientation and centerline, reconstructed from κ (outputs only; the dynamics never need them).

Quaternions are (w, x, y, z), body-to-global. Along s the frame obeys
``dq/ds = ½ q ⊗ (0, κ)``; on each cell κ is taken constant (its mean), so a
cell is an exact rotation by ``κ̄ ds`` and the centerline step is ``ds`` along
the tangent of the mid-cell frame: second order in ds, and every chord has
length ds exactly.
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
def rotate(q, v, out):
    """out = R(q) v (body components → global)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + y * tz - z * ty
    out[1] = v[1] + w * ty + z * tx - x * tz
    out[2] = v[2] + w * tz + x * ty - y * tx


@njit(cache=True)
def reconstruct(y, ds, q0, r0, quats, centerline):
    """Frames ``quats`` (N+1, 4) and positions ``centerline`` (N+1, 3) from the pose (q0, r0) at s = 0."""
    quats[0, :] = q0
    centerline[0, :] = r0
    kb = np.empty(3)
    dq = np.empty(4)
    qm = np.empty(4)
    e3 = np.array([0.0, 0.0, 1.0])
    t = np.empty(3)
    for j in range(y.shape[0] - 1):
        for i in range(3):
            kb[i] = 0.5 * (y[j, i] + y[j + 1, i])
        quat_exp(kb, 0.5 * ds, dq)
        quat_mul(quats[j], dq, qm)
        rotate(qm, e3, t)
        for i in range(3):
            centerline[j + 1, i] = centerline[j, i] + ds * t[i]
        quat_exp(kb, ds, dq)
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
