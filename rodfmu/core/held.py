"""The far support held inside the implicit step: its pose rows and their multipliers.

A clamped, pinned, hinged or sliding end at s = L is held by the velocity rows of
its end node (v = ω = 0 at a clamp). With the box rows those rows do not keep the
rebuilt far pose g(κ) (supports.py) where it belongs: the box compatibility rows
are the time derivative of the Cayley rebuild only up to O(ds²) terms quadratic in
the motion, so g drifts (docs/supports.md). Here every step's Newton system gets,
as in the stabilised index-2 formulation of Gear, Gupta & Leimkuhler (1985), m more
unknowns μ and m more rows:

    OC rows of cell j:   κ̄̇_j − ω'_j − κ̄_j × ω̄_j + t_j(μ, κ) = 0,
                         t_j = W (∂g_s/∂κ̄_j)ᵀ μ / (ds L T),   W = EI B⁻¹,
    support rows:        gscale · g_s(κ_{n+1}) = 0,            g_s = g / (L for positions, 1 for angles),

while the far node keeps its velocity rows (v = ω = 0 at a clamp) and their
reactions f(L), Bκ(L). So g = 0 holds after every step to the Newton tolerance
and nothing is changed after the step. t_j is the correction of least elastic
energy norm (the one the projection makes, now a rate inside the step); μ is not
zero because the box rows' drift is not: its work −Σ ds Bκ̄·t per unit time is
booked (:func:`multiplier_work`, the trapezoidal rule, as the loads' work). μ is an
algebraic unknown like f: t is α-weighted with the rest of the cell rows,
α_f t_{n+1} + (1 − α_f) t_n (the level-n part in the history,
:func:`multiplier_history`, from the accepted step, :func:`commit_multipliers`), so
that its work is booked to second order in dt. ``gscale = T c_rate`` (T the rod's
time scale) makes the support rows the size of the rates.

The rows are dense in κ and the columns of μ in the OC rows of every cell, so the
Newton matrix is the banded one of the box scheme, A (factored by banded.py as
before), bordered by m columns B and m rows C:

    [A  B] [δy]   [r  ]        x = A⁻¹ r,   Z = A⁻¹ B  (m banded solves per factorization),
    [C  0] [δμ] = [r_g],       δμ = (C Z)⁻¹ (C x − r_g),   δy = x − Z δμ,

O(N m) per solve on top of the banded one. B's dependence on κ (a term μ ∂²g) is
left out of the Jacobian: Newton then contracts at a rate of the size of μ dt, and
the answer is the same. For the midpoint scheme Newton solves for y_m and
y_{n+1} = 2 y_m − y_n: the support rows are then g(2 κ_m − κ_n) (``extrap`` = 1).

The support's arrays travel as one tuple (:func:`support_block`, :data:`B_*`).
"""
import numpy as np
from numba import njit

from .banded import band_solve
from .cell_law import cell_strain_jacobians, cell_strains
from .discretization import KL, KU, NBC
from .layout import COMPAT_CONJUGATE, FRC, KAP, NVAR, ROW_OC, S_COMPAT
from .supports import (SUPPORT_CLAMP, SUPPORT_HINGE, SUPPORT_NONE, SUPPORT_PIN, SUPPORT_SLIDE,
                       cell_jacobians, position_rows, support_error, support_rows)

# the far end rows (indices into the six end conditions at s = L) that a support's pose rows
# replace in the static problem of a base state, in the order of its rows (base_state.py,
# rodfmu.onset); at rest the far velocity rows are implied by the others
SUPPORT_SLOTS = {SUPPORT_CLAMP: (0, 1, 2, 3, 4, 5), SUPPORT_PIN: (0, 1, 2),
                 SUPPORT_SLIDE: (0, 1, 3, 4, 5),
                 SUPPORT_HINGE: (0, 1, 2, 3, 4)}    # v, then ω1, ω3 (κ2 = 0 stays)

# --- the tuple of a held support -------------------------------------------------------------
# ints: kind, m; floats: the pose of the s = 0 section (q0, r0) and of the support (q_s, r_s),
# ds [m], L [m], extrap, the rod's time scale T [s], the weights W = EI/B (3), the reference
# stiffness EI [N m²], the scaled pose error of the last evaluation, and 1 for the conjugate rows
# (their C has f columns)
I_KIND, I_M = 0, 1
F_Q0, F_R0, F_QS, F_RS, F_DS, F_L, F_EXTRAP, F_T, F_W, F_EI, F_ERROR, F_CONJUGATE = (
    0, 4, 7, 11, 14, 15, 16, 17, 18, 21, 22, 23)
NF = 24
# arrays: ints, floats, y where g is evaluated, frames, centerline, ∂g_s/∂k̃ per cell at the
# current iterate and (times α_f) at the Jacobian's point, C (the rows' Jacobian, columns as
# y.ravel()), Z, (C Z)⁻¹, the support rows' residual, μ, μ at the start of the solve,
# Σ_a ∂g_s/∂k̃ μ (N, 3) of the last accepted step (its t, up to the weights), the cell strains
# where g is evaluated and their derivatives K_κ, K_f (cell_law.py)
(B_INTS, B_FLOATS, B_YE, B_QUATS, B_CL, B_D, B_DJ, B_C, B_Z, B_CAPINV, B_RG, B_MU,
 B_MU0, B_TN, B_KC, B_KK, B_KF) = range(17)


def support_block(kind: int, n_nodes: int, columns: int = 3):
    """The arrays of a support held in the step, for a rod of ``n_nodes`` nodes (kind
    SUPPORT_NONE: an empty block, nothing is held); ``columns``: of its cell strains
    (cell_law.strain_columns: 6 for a rod that stretches or shears)."""
    m = support_rows(kind)
    ints = np.array([kind, m], dtype=np.int64)
    nk = n_nodes if m else 2
    return (ints, np.zeros(NF), np.zeros((nk, NVAR)), np.zeros((nk, 4)), np.zeros((nk, 3)),
            np.zeros((nk - 1, 6, 3)), np.zeros((nk - 1, 6, 3)), np.zeros((6, NVAR * nk)),
            np.zeros((6, NVAR * nk)), np.zeros((6, 6)), np.zeros(6), np.zeros(6), np.zeros(6),
            np.zeros((nk - 1, 3)), np.zeros((nk - 1, columns)), np.zeros((nk - 1, 3, 3)),
            np.zeros((nk - 1, 3, 3)))


def no_support(n_nodes: int):
    """A block that holds nothing (free or driven far end, or the projection)."""
    return support_block(SUPPORT_NONE, n_nodes)


@njit(cache=True)
def _oc_row(j, i):
    return NBC + NVAR * j + ROW_OC + i


@njit(cache=True)
def support_residual(y, y_n, par, flags, coef, sup, res, want_jacobian, known_strains=False):
    """Add the multipliers' terms to the OC rows of ``res``, put the support rows' residual
    into the block and, if asked, the border (B at this point, C) too; ``coef`` the step's
    coefficients (c_rate = coef[0] sets gscale); ``par``, ``flags`` the rod's (the cell
    strains the pose is rebuilt from). ``known_strains``: the block's cell strains (and, with
    the Jacobian, K_κ, K_f) are already those of ``y``, left by
    discretization.assemble_keeping_strains (conjugate rows without extrapolation only; the
    cell laws are not solved again). Returns the largest |residual| of all rows."""
    ints, fl = sup[B_INTS], sup[B_FLOATS]
    m = ints[I_M]
    rmax = 0.0
    finite = True
    for i in range(res.shape[0]):
        rmax = max(rmax, abs(res[i]))
        finite &= res[i] == res[i]        # NaN rows: a cell law without solution
    if not finite:
        return np.nan
    if m == 0:
        return rmax
    kind = ints[I_KIND]
    ye, quats, cl, D, rg, mu = sup[B_YE], sup[B_QUATS], sup[B_CL], sup[B_D], sup[B_RG], sup[B_MU]
    n = y.shape[0] - 1
    ds, L, e = fl[F_DS], fl[F_L], fl[F_EXTRAP]
    for k in range(n + 1):
        for i in range(3):         # what the cell strains read: κ, and f for the conjugate rows
            ye[k, KAP + i] = (1.0 + e) * y[k, KAP + i] - e * y_n[k, KAP + i]
            ye[k, FRC + i] = (1.0 + e) * y[k, FRC + i] - e * y_n[k, FRC + i]
    g = np.zeros(6)
    kc = sup[B_KC]
    reuse = known_strains and e == 0.0 and flags[S_COMPAT] == COMPAT_CONJUGATE
    if not reuse and not cell_strains(ye, par, flags, kc):
        return np.inf
    support_error(kc, ds, fl[F_Q0:F_Q0 + 4], fl[F_R0:F_R0 + 3], fl[F_QS:F_QS + 4],
                  fl[F_RS:F_RS + 3], kind, quats, cl, g)
    cell_jacobians(kc, ds, fl[F_QS:F_QS + 4], kind, quats, cl, D)
    npos = position_rows(kind)
    gscale = fl[F_T] * coef[0]
    err = 0.0
    for a in range(m):
        s = 1.0 / L if a < npos else 1.0
        err = max(err, abs(g[a]) * s)
        rg[a] = gscale * s * g[a]
        rmax = max(rmax, abs(rg[a]))
        for j in range(n):
            for i in range(3):
                D[j, a, i] *= s                     # ∂g_s/∂κ̄_j
    fl[F_ERROR] = err
    alpha_f = 1.0 - coef[3]
    for j in range(n):
        for i in range(3):
            acc = 0.0
            for a in range(m):
                acc += D[j, a, i] * mu[a]
            r = _oc_row(j, i)
            res[r] += alpha_f * fl[F_W + i] * acc / ds
            rmax = max(rmax, abs(res[r]))
    if want_jacobian:
        Dj, C = sup[B_DJ], sup[B_C]
        for j in range(n):
            for a in range(m):
                for i in range(3):
                    Dj[j, a, i] = alpha_f * D[j, a, i]
        C[:, :] = 0.0
        w = 0.5 * gscale * (1.0 + e)                # ∂ȳ_j/∂y_k = 1/2 for its two nodes
        if flags[S_COMPAT] != COMPAT_CONJUGATE:     # k̃ = κ̄
            for j in range(n):
                for a in range(m):
                    for i in range(3):
                        C[a, NVAR * j + KAP + i] += w * D[j, a, i]
                        C[a, NVAR * (j + 1) + KAP + i] += w * D[j, a, i]
            return rmax
        Kk, Kf = sup[B_KK], sup[B_KF]
        if not reuse:
            cell_strain_jacobians(ye, par, flags, Kk, Kf)
        for j in range(n):
            for a in range(m):
                for i in range(3):
                    ck = 0.0
                    cf = 0.0
                    for b in range(3):              # through k̃_j(κ̄_j, f̄_j)
                        ck += D[j, a, b] * Kk[j, b, i]
                        cf += D[j, a, b] * Kf[j, b, i]
                    for k in (j, j + 1):
                        C[a, NVAR * k + KAP + i] += w * ck
                        C[a, NVAR * k + FRC + i] += w * cf
    return rmax


@njit(cache=True)
def border_factor(ab, ipiv, ext, sup):
    """Z = A⁻¹ B and (C Z)⁻¹ from the band factors of A. Returns False if C Z is singular."""
    ints, fl = sup[B_INTS], sup[B_FLOATS]
    m = ints[I_M]
    if m == 0:
        return True
    Dj, C, Z, capinv = sup[B_DJ], sup[B_C], sup[B_Z], sup[B_CAPINV]
    ncell = Dj.shape[0]
    ds = fl[F_DS]
    for a in range(m):
        Z[a, :] = 0.0
        for j in range(ncell):
            for i in range(3):
                Z[a, _oc_row(j, i)] = fl[F_W + i] * Dj[j, a, i] / ds
        band_solve(ab, KL, KU, ipiv, Z[a], ext)
    cap = np.empty((m, m))
    conjugate = fl[F_CONJUGATE] != 0.0          # C has f columns too
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for k in range(ncell + 1):
                for i in range(3):
                    acc += C[a, NVAR * k + KAP + i] * Z[b, NVAR * k + KAP + i]
                if conjugate:
                    for i in range(3):
                        acc += C[a, NVAR * k + FRC + i] * Z[b, NVAR * k + FRC + i]
            cap[a, b] = acc
    if not np.all(np.isfinite(cap)) or np.linalg.det(cap) == 0.0:
        return False
    capinv[:m, :m] = np.linalg.inv(cap)
    return True


@njit(cache=True)
def border_solve(x, sup):
    """x = A⁻¹ r in, δy out (in place); μ −= δμ. Returns |δμ| (largest)."""
    ints = sup[B_INTS]
    m = ints[I_M]
    if m == 0:
        return 0.0
    C, Z, capinv, rg, mu = sup[B_C], sup[B_Z], sup[B_CAPINV], sup[B_RG], sup[B_MU]
    nnode = C.shape[1] // NVAR
    conjugate = sup[B_FLOATS][F_CONJUGATE] != 0.0
    w = np.empty(m)
    for a in range(m):
        acc = 0.0
        for k in range(nnode):
            for i in range(3):
                acc += C[a, NVAR * k + KAP + i] * x[NVAR * k + KAP + i]
            if conjugate:
                for i in range(3):
                    acc += C[a, NVAR * k + FRC + i] * x[NVAR * k + FRC + i]
        w[a] = acc - rg[a]
    dmu = np.zeros(m)
    big = 0.0
    for a in range(m):
        for b in range(m):
            dmu[a] += capinv[a, b] * w[b]
        mu[a] -= dmu[a]
        big = max(big, abs(dmu[a]))
    for b in range(m):
        for r in range(x.shape[0]):
            x[r] -= Z[b, r] * dmu[b]
    return big


@njit(cache=True)
def keep_multipliers(sup):
    """μ at the start of a solve, for :func:`restart_multipliers`."""
    sup[B_MU0][:] = sup[B_MU]


@njit(cache=True)
def restart_multipliers(sup):
    """Newton starts again from its starting point: μ too."""
    sup[B_MU][:] = sup[B_MU0]


@njit(cache=True)
def commit_multipliers(sup):
    """An accepted step: keep Σ_a ∂g_s/∂κ̄ μ (from the evaluation at its solution) for the
    next step's history and work."""
    m = sup[B_INTS][I_M]
    D, mu, tn = sup[B_D], sup[B_MU], sup[B_TN]
    for j in range(tn.shape[0]):
        for i in range(3):
            acc = 0.0
            for a in range(m):
                acc += D[j, a, i] * mu[a]
            tn[j, i] = acc


@njit(cache=True)
def multiplier_history(hist, one_minus_alpha_f, sup):
    """hist (N, 12) += (1 − α_f) t_n in the OC rows (physical units, as cell_history)."""
    fl, tn = sup[B_FLOATS], sup[B_TN]
    if sup[B_INTS][I_M] == 0:
        return
    c = one_minus_alpha_f / (fl[F_DS] * fl[F_L] * fl[F_T])
    for j in range(tn.shape[0]):
        for i in range(3):
            hist[j, ROW_OC + i] += c * fl[F_W + i] * tn[j, i]


@njit(cache=True)
def _power(y, t):
    """Σ_j κ̄_j·t_j."""
    acc = 0.0
    for j in range(t.shape[0]):
        for i in range(3):
            acc += 0.5 * (y[j, KAP + i] + y[j + 1, KAP + i]) * t[j, i]
    return acc


@njit(cache=True)
def multiplier_work(y_n, y_new, dt, sup):
    """Work [J] of the multipliers' terms over a step of ``dt`` [s] from ``y_n`` to
    ``y_new``, by the trapezoidal rule: the power −Σ_j ds Bκ̄_j·t_j at level n (the last
    :func:`commit_multipliers`) and at the new level (the evaluation at ``y_new``); for the
    midpoint scheme (``y_new`` = y_m) dt times the power at y_m."""
    fl = sup[B_FLOATS]
    m = sup[B_INTS][I_M]
    if m == 0:
        return 0.0
    D, mu, tn = sup[B_D], sup[B_MU], sup[B_TN]
    t_new = np.zeros_like(tn)
    for j in range(tn.shape[0]):
        for i in range(3):
            for a in range(m):
                t_new[j, i] += D[j, a, i] * mu[a]
    # ds B_i κ̄_i t_i with t_i = W_i (Σ_a D μ)/(ds L T) and B_i W_i = EI
    c = fl[F_EI] / (fl[F_L] * fl[F_T])
    if fl[F_EXTRAP] != 0.0:         # the midpoint scheme: t acts at y_m = y_new alone
        return -dt * c * _power(y_new, t_new)
    return -0.5 * dt * c * (_power(y_n, tn) + _power(y_new, t_new))
