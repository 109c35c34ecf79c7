"""Supports held at position level: the far end's pose as a function of κ, and the projection onto it.

The dynamics hold the ends through velocities (v = ω = 0 at a clamp). The far
support's *pose* is the rebuilt end of the rod (kinematics.py), a function of
every κ̄_j, so nothing in the velocity conditions keeps it where it belongs:
time-stepping error moves it along the directions that the velocity
conditions cannot see. After each accepted step the nodal κ are therefore
projected onto the support constraints g(κ) = 0 — six for a clamp (position and
orientation), three for a pin, five for a sliding clamp (lateral position and
orientation), five for a hinge (position and the direction of its axis) — by
the correction that changes the elastic energy norm ½ Σ w_k δκ_k·B δκ_k least
(Gauss–Newton, O(N) per iteration). This is coordinate projection onto the
constraint manifold (Hairer, Lubich & Wanner, *Geometric Numerical Integration*,
§IV.4); it keeps the integrator's order.
It does not hold the energy: undoing a drift δg of the support costs the
reaction's work λ·δg, and near a loaded equilibrium ∇E lies in the span of ∇g
(the reactions are its multipliers), so no correction could hold it.

The same g and its Jacobian J = ∂g/∂κ close the static problem of a base state
(the far velocity rows, redundant at rest, give way to g = 0).

Shapes: y (N+1, 12); J (6, 3(N+1)), columns κ of node k at 3k..3k+2; g (6,).
Rows: position error [m] (pin: 3; clamp: 3; sliding: 2 lateral; hinge: 3), then
orientation error [rad] (clamp, sliding: 3, global components; hinge: 2, the tilt of the
end section's hinge axis a2 about the support's axes s1 and s3: a2·s3 and −a2·s1).
"""
import math

import numpy as np
from numba import njit

from .cell_law import cell_strain_jacobians, cell_strains, stiffnesses, strain_columns
from .kinematics import cell_chord_of, cell_parameter, reconstruct, rotate
from .layout import P_DS

SUPPORT_NONE, SUPPORT_CLAMP, SUPPORT_PIN, SUPPORT_SLIDE, SUPPORT_HINGE = 0, 1, 2, 3, 4
HINGE_AXIS = 1      # the hinge turns about body axis a2 (0-based 1): normal to the e1–e3 plane
                    # in which planar base states buckle (curvature κ2)


@njit(cache=True)
def support_rows(kind):
    """Number of position-level constraints of a support kind."""
    if kind == SUPPORT_CLAMP:
        return 6
    if kind == SUPPORT_PIN:
        return 3
    if kind == SUPPORT_SLIDE or kind == SUPPORT_HINGE:
        return 5
    return 0


@njit(cache=True)
def position_rows(kind):
    """How many of a support kind's rows are position errors [m] (the first ones)."""
    if kind == SUPPORT_SLIDE:
        return 2
    return 3 if kind in (SUPPORT_CLAMP, SUPPORT_PIN, SUPPORT_HINGE) else 0


@njit(cache=True)
def _matrix(q, out):
    """out (3, 3) = R(q): kinematics.rotate of the unit vectors, operation for operation,
    without its arrays (this runs per cell in every Newton iteration of a held support)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    for c in range(3):
        v0 = 1.0 if c == 0 else 0.0
        v1 = 1.0 if c == 1 else 0.0
        v2 = 1.0 if c == 2 else 0.0
        tx = 2.0 * (y * v2 - z * v1)
        ty = 2.0 * (z * v0 - x * v2)
        tz = 2.0 * (x * v1 - y * v0)
        out[0, c] = v0 + w * tx + y * tz - z * ty
        out[1, c] = v1 + w * ty + z * tx - x * tz
        out[2, c] = v2 + w * tz + x * ty - y * tx


@njit(cache=True)
def support_error(kc, ds, q0, r0, q_s, r_s, kind, quats, centerline, g):
    """g[:m] = the far end's pose error (rebuilt from q0, r0 at s = 0 and the cell strains
    ``kc`` (N, 3) [1/m]) w.r.t. the support (q_s, r_s).

    Leaves the rebuilt frames and centerline in ``quats``, ``centerline``. Returns m.
    """
    reconstruct(kc, ds, q0, r0, quats, centerline)
    n = kc.shape[0]
    m = 0
    dr = np.empty(3)
    for i in range(3):
        dr[i] = centerline[n, i] - r_s[i]
    if kind == SUPPORT_CLAMP or kind == SUPPORT_PIN or kind == SUPPORT_HINGE:
        for i in range(3):
            g[i] = dr[i]
        m = 3
    elif kind == SUPPORT_SLIDE:
        rs = np.empty((3, 3))
        _matrix(q_s, rs)
        for a in range(2):
            g[a] = rs[0, a] * dr[0] + rs[1, a] * dr[1] + rs[2, a] * dr[2]
        m = 2
    if kind == SUPPORT_CLAMP or kind == SUPPORT_SLIDE:
        # q_err = q_N ⊗ conj(q_s): the global rotation from the support's frame to the rod's
        qn = quats[n]
        w = qn[0] * q_s[0] + qn[1] * q_s[1] + qn[2] * q_s[2] + qn[3] * q_s[3]
        vx = -qn[0] * q_s[1] + qn[1] * q_s[0] - qn[2] * q_s[3] + qn[3] * q_s[2]
        vy = -qn[0] * q_s[2] + qn[1] * q_s[3] + qn[2] * q_s[0] - qn[3] * q_s[1]
        vz = -qn[0] * q_s[3] - qn[1] * q_s[2] + qn[2] * q_s[1] + qn[3] * q_s[0]
        sgn = 2.0 if w >= 0.0 else -2.0
        g[m] = sgn * vx
        g[m + 1] = sgn * vy
        g[m + 2] = sgn * vz
        m += 3
    elif kind == SUPPORT_HINGE:
        # the end section may turn about its hinge axis a2 only: a2 stays along the
        # support's s2, i.e. its components along s3 and s1 vanish. Ordered and signed as
        # small turns about s1 and s3 (a turn φ about s1 gives a2·s3 = sin φ, about s3
        # −a2·s1 = sin φ), so that they take the static slots of ω1 and ω3 (base_state.py).
        rs = np.empty((3, 3))
        _matrix(q_s, rs)
        a2 = np.zeros(3)
        e = np.zeros(3)
        e[HINGE_AXIS] = 1.0
        rotate(quats[n], e, a2)
        g[m] = a2[0] * rs[0, 2] + a2[1] * rs[1, 2] + a2[2] * rs[2, 2]
        g[m + 1] = -(a2[0] * rs[0, 0] + a2[1] * rs[1, 0] + a2[2] * rs[2, 0])
        m += 2
    return m


@njit(cache=True)
def support_jacobian(kc, ds, q_s, kind, quats, centerline, J):
    """J[:m] = ∂g/∂κ (m, 3(N+1)) at the frames/centerline left by :func:`support_error`, for
    the box and geometric rows (k̃ = κ̄): each cell's ∂g/∂κ̄_j (:func:`cell_jacobians`) shared
    half and half by its two nodes."""
    n = kc.shape[0]
    D = np.empty((n, 6, 3))
    m = cell_jacobians(kc, ds, q_s, kind, quats, centerline, D)
    Kk = np.zeros((n, 3, 3))
    for j in range(n):
        for i in range(3):
            Kk[j, i, i] = 1.0
    _nodal_jacobian(D, Kk, m, J)
    return m


@njit(cache=True)
def _nodal_jacobian(D, Kk, m, J):
    """J[:m] (m, 3(N+1)) = ∂g/∂κ: each cell's ∂g/∂k̃_j (``D``) times ∂k̃_j/∂κ̄_j (``Kk``), shared
    half and half by its two nodes (∂κ̄_j/∂κ_k = 1/2)."""
    J[:, :] = 0.0
    for j in range(D.shape[0]):
        for a in range(m):
            for i in range(3):
                acc = 0.0
                for b in range(3):
                    acc += D[j, a, b] * Kk[j, b, i]
                J[a, 3 * j + i] += 0.5 * acc
                J[a, 3 * (j + 1) + i] += 0.5 * acc


@njit(cache=True)
def cell_jacobians(kc, ds, q_s, kind, quats, centerline, D):
    """D[j, :m] = ∂g/∂k̃_j (m, 3) of every cell j (D (N, 6, 3)), at the cell strains ``kc`` and
    the frames/centerline left by :func:`support_error`.

    A change δx_j of cell j's Cayley parameter turns every frame past the cell by
    the global angle Φ_j δx_j, Φ_j = R_{j+1} · 2(I − x̂_j)/(1 + |x_j|²), and moves
    the far end by ds R_j C_j δx_j (its own chord, C = ∂chord/∂x) plus that turn
    about r_{j+1}; and x_j = (ds/2) k̃_j. The hinge rows a2·s3 and −a2·s1 change
    by δθ·(a2 × s3) and δθ·(s1 × a2) under a global turn δθ of the end frame (exact for
    every κ, not only on the support).
    """
    n = kc.shape[0]
    D[:, :, :] = 0.0
    rs = np.empty((3, 3))
    _matrix(q_s, rs)
    h = np.zeros((2, 3))          # hinge: δg[3 + a] = h[a] · δθ_global
    if kind == SUPPORT_HINGE:
        a2 = np.zeros(3)
        e = np.zeros(3)
        e[HINGE_AXIS] = 1.0
        rotate(quats[n], e, a2)
        h[0, 0] = a2[1] * rs[2, 2] - a2[2] * rs[1, 2]      # a2 × s3
        h[0, 1] = a2[2] * rs[0, 2] - a2[0] * rs[2, 2]
        h[0, 2] = a2[0] * rs[1, 2] - a2[1] * rs[0, 2]
        h[1, 0] = rs[1, 0] * a2[2] - rs[2, 0] * a2[1]      # s1 × a2
        h[1, 1] = rs[2, 0] * a2[0] - rs[0, 0] * a2[2]
        h[1, 2] = rs[0, 0] * a2[1] - rs[1, 0] * a2[0]
    ra = np.empty((3, 3))
    rb = np.empty((3, 3))
    x = np.empty(3)
    c = np.empty(3)
    dth = np.empty((3, 3))
    cj = np.empty((3, 3))
    phi = np.empty((3, 3))
    jr = np.empty((3, 3))
    d = np.empty(3)
    _matrix(quats[0], rb)
    for j in range(n):
        ra[:, :] = rb                # R_j: the previous cell's R_{j+1}
        _matrix(quats[j + 1], rb)
        cell_parameter(kc, j, ds, x)
        cell_chord_of(kc, j, x, c)
        s = 1.0 + x[0] ** 2 + x[1] ** 2 + x[2] ** 2
        # dθ_body = 2 (I − x̂) δx / s
        for a in range(3):
            for b in range(3):
                dth[a, b] = 2.0 * (1.0 if a == b else 0.0) / s
        dth[0, 1] += 2.0 * x[2] / s
        dth[0, 2] -= 2.0 * x[1] / s
        dth[1, 0] -= 2.0 * x[2] / s
        dth[1, 2] += 2.0 * x[0] / s
        dth[2, 0] += 2.0 * x[1] / s
        dth[2, 1] -= 2.0 * x[0] / s
        # C = ∂c/∂x = −r̂/s − 2 c xᵀ/s,  r̂ δx = r × δx; r = e3 unless the rod stretches or
        # shears (its strain r̄_j, kinematics.cell_chord_of; f, and so r̄, held fixed)
        for a in range(3):
            for b in range(3):
                cj[a, b] = -2.0 * c[a] * x[b] / s
        if kc.shape[1] < 6:
            cj[0, 1] += 1.0 / s
            cj[1, 0] -= 1.0 / s
        else:
            r0, r1, r2 = kc[j, 3], kc[j, 4], kc[j, 5]
            cj[0, 1] += r2 / s
            cj[0, 2] -= r1 / s
            cj[1, 0] -= r2 / s
            cj[1, 2] += r0 / s
            cj[2, 0] += r1 / s
            cj[2, 1] -= r0 / s
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for k in range(3):
                    acc += rb[a, k] * dth[k, b]
                phi[a, b] = acc
        for i in range(3):
            d[i] = centerline[n, i] - centerline[j + 1, i]
        for b in range(3):
            # −d × Φ[:, b] + ds R_j C[:, b]
            p0, p1, p2 = phi[0, b], phi[1, b], phi[2, b]
            jr[0, b] = -(d[1] * p2 - d[2] * p1)
            jr[1, b] = -(d[2] * p0 - d[0] * p2)
            jr[2, b] = -(d[0] * p1 - d[1] * p0)
            for a in range(3):
                acc = 0.0
                for k in range(3):
                    acc += ra[a, k] * cj[k, b]
                jr[a, b] += ds * acc
        w = 0.5 * ds             # ∂x_j/∂k̃_j
        m = 0
        if kind == SUPPORT_CLAMP or kind == SUPPORT_PIN or kind == SUPPORT_HINGE:
            for a in range(3):
                for b in range(3):
                    D[j, a, b] = w * jr[a, b]
            m = 3
        elif kind == SUPPORT_SLIDE:
            for a in range(2):
                for b in range(3):
                    D[j, a, b] = w * (rs[0, a] * jr[0, b] + rs[1, a] * jr[1, b]
                                      + rs[2, a] * jr[2, b])
            m = 2
        if kind == SUPPORT_CLAMP or kind == SUPPORT_SLIDE:
            for a in range(3):
                for b in range(3):
                    D[j, m + a, b] = w * phi[a, b]
        elif kind == SUPPORT_HINGE:
            for a in range(2):
                for b in range(3):
                    D[j, m + a, b] = w * (h[a, 0] * phi[0, b] + h[a, 1] * phi[1, b]
                                          + h[a, 2] * phi[2, b])
    return support_rows(kind)


@njit(cache=True)
def project_onto_support(y, par, flags, q0, r0, q_s, r_s, kind, tol, max_iter, quats, centerline,
                         J, info):
    """Move the nodal κ of ``y`` (in place) least in the energy norm so that g(k̃) = 0, the
    cell strains k̃ (cell_law.py) at fixed f.

    ``par``, ``flags``: the rod's (stiffnesses, ds, the rows); ``tol`` bounds the scaled
    error (position/L, angle). The far node's κ components that its end rows fix (pin: κ; hinge: κ2) are
    not moved. Returns the scaled error after the last iteration (quats/centerline then
    hold the rebuilt rod); ``info`` (2,) = (scaled error before, iterations).
    """
    n = y.shape[0] - 1
    ds = par[P_DS]
    stiff = np.empty(3)
    stiffnesses(par, stiff)
    L = ds * n
    g = np.zeros(6)
    kc = np.empty((n, strain_columns(flags)))      # with the stretch strains, if any
    Kk = np.empty((n, 3, 3))
    Kf = np.empty((n, 3, 3))
    D = np.empty((n, 6, 3))
    if not cell_strains(y, par, flags, kc):
        return np.inf
    m = support_error(kc, ds, q0, r0, q_s, r_s, kind, quats, centerline, g)
    info[0] = 0.0
    info[1] = 0.0
    if m == 0:
        return 0.0
    npos = position_rows(kind)
    scale = np.ones(6)
    for a in range(npos):
        scale[a] = 1.0 / L
    winv = np.empty(3 * (n + 1))
    for k in range(n + 1):
        wk = ds if 0 < k < n else 0.5 * ds
        for i in range(3):
            winv[3 * k + i] = 1.0 / (wk * stiff[i])
    # κ components the far end's own rows fix (a pin's κ = 0, a hinge's κ2 = 0: no moment)
    # are not moved: a correction there would break those end rows until the next step's
    # Newton restores them, and its rates would see a jump (the other nodes have room)
    if kind == SUPPORT_PIN:
        for i in range(3):
            winv[3 * n + i] = 0.0
    elif kind == SUPPORT_HINGE:
        winv[3 * n + HINGE_AXIS] = 0.0
    err = 0.0
    for a in range(m):
        err = max(err, abs(g[a]) * scale[a])
    info[0] = err
    it = 0
    S = np.empty((m, m))
    rhs = np.empty(m)
    while err > tol and it < max_iter:
        cell_jacobians(kc, ds, q_s, kind, quats, centerline, D)
        cell_strain_jacobians(y, par, flags, Kk, Kf)
        _nodal_jacobian(D, Kk, m, J)
        for a in range(m):
            rhs[a] = g[a] * scale[a]
            for b in range(m):
                acc = 0.0
                for c in range(3 * (n + 1)):
                    acc += J[a, c] * winv[c] * J[b, c]
                S[a, b] = acc * scale[a] * scale[b]
        lam = np.linalg.solve(S, rhs)
        for c in range(3 * (n + 1)):
            acc = 0.0
            for a in range(m):
                acc += J[a, c] * scale[a] * lam[a]
            y[c // 3, c % 3] -= winv[c] * acc
        if not cell_strains(y, par, flags, kc):
            return np.inf
        m = support_error(kc, ds, q0, r0, q_s, r_s, kind, quats, centerline, g)
        err = 0.0
        for a in range(m):
            err = max(err, abs(g[a]) * scale[a])
        it += 1
    info[1] = it
    return err


@njit(cache=True)
def strain_energy(y, ds, stiff):
    """½ Σ_cells ds κ̄·B κ̄ [J], the quadrature of diagnostics.energies."""
    e = 0.0
    for j in range(y.shape[0] - 1):
        for i in range(3):
            kb = 0.5 * (y[j, i] + y[j + 1, i])
            e += stiff[i] * kb * kb
    return 0.5 * ds * e
