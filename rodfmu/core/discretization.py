"""Box scheme in s, generalized-α weighting in t: residual and banded Jacobian.

On cell j (nodes j, j+1, length ds) with ``ȳ = (y_j + y_{j+1})/2`` and
``Δy = (y_{j+1} − y_j)/ds`` the twelve residual rows are

    R_j = α_m M ẏ̄_{n+1} + α_f [K Δy_{n+1} + G(ȳ_{n+1})] + h_j,
    h_j = (1 − α_m) M ẏ̄_n + (1 − α_f) [K Δy_n + G(ȳ_n)]    (fixed during a step)

with nodal rates ``ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n`` (generalized_alpha.py;
the kernels receive the level-n weights 1 − α_m and 1 − α_f). Six end
conditions at each end fix six components of the end node:
``y[node, idx[k]] = val[k]`` (clamped, pinned, free, driven are choices of idx).

With the conjugate rows (``flags[S_COMPAT]`` = COMPAT_CONJUGATE, docs/supports.md) the cell
strain k̃ of the cell law (cell_law.py) replaces κ̄ in every term but the moment: the rate in
the OC rows is k̃̇ = K_κ κ̄̇ + K_f f̄̇ (a mass matrix that depends on the state, taken at the
level it weighs), the cross terms are −k̃ × f̄, −k̃ × Bκ̄, −k̃ × v̄, −k̃ × ω̄, and the geometric
corrections of compatibility.py are taken at k̃. The rate in the OC rows is the cell strain's
own, k̃̇_{n+1} = c_rate (k̃_{n+1} − k̃_n) − c_hist k̃̇_n (generalized-α on the cell variable k̃,
whose level-n values the stepper keeps): its constant part is in h_j, so the residual sees
α_m c_rate k̃(ȳ_{n+1}) and its Jacobian α_m c_rate (K_κ, K_f), exactly; f̄ needs no rate.

Rows ordered [6 at s = 0 | cell 0 | … | cell N−1 | 6 at s = L], unknowns node by
node: row 6 + 12j + i couples columns 12j … 12j + 23, so the matrix has
``KL = KU = 17`` (banded.py). Rows are scaled by the characteristic sizes of
each balance law so that partial pivoting compares like with like.
"""
import numpy as np
from numba import njit

from .balance import _skew_into, balance, balance_jacobian, mass_times, stiffness_times
from .banded import band_add
from .cell_law import solve_cell_law, stiffnesses
from .compatibility import add_compatibility, compatibility_jacobian
from .layout import (COMPAT_CONJUGATE, COMPAT_GEOMETRIC, FRC, KAP, NVAR, OMG, P_CE, P_CS, P_DS,
                     P_EI1, P_EI2, P_GJ, P_J1, P_J2, P_J3, P_M, ROW_AM, ROW_LM, ROW_OC, ROW_PC,
                     S_COMPAT, S_ROTARY, S_STRETCH, VEL)

NBC = 6                       # end conditions per end
KL = NVAR + NBC - 1           # sub-diagonals
KU = NVAR + NBC - 1           # super-diagonals


@njit(cache=True)
def conjugate_cell(yb, dy, rb, kt_weight, ktd, par, flags, fext_j, mass, g, want_jacobian, mm,
                   dgc, jd, work):
    """One cell's conjugate rows without their weights: ``mass`` = M r̄ for the cell-mean
    rates ``rb``, with the OC rows' rate ``kt_weight`` k̃ + ``ktd`` (3,) in place of the mean
    of the nodal κ rates, and ``g`` = G̃(ȳ, y') (both (12,)); if ``want_jacobian``,
    ``mm`` = ∂(M r̄)/∂r̄ with OC rows ∂k̃/∂ȳ (K_κ, K_f), ``dgc`` = ∂G̃/∂ȳ and ``jd`` = ∂G̃/∂y'
    (12, 12) (the constant K y' is the caller's). ``work`` (4, 12, 12): scratch, which after
    a successful call holds the cell strain k̃ in ``work[3][2, :3]`` and, with the Jacobian,
    K_κ, K_f in ``work[1][0:3, 0:3]``, ``work[1][3:6, 0:3]`` (what _assemble_conjugate keeps).
    Returns False if the cell law has no solution."""
    # the conjugate rows: k̃ in place of κ̄ in yt (its moment Bκ̄ stays)
    ds = par[P_DS]
    scratch = work[3]                     # views, no allocation: this runs per cell and iteration
    b, kb, kt = scratch[0, :3], scratch[1, :3], scratch[2, :3]
    fb, u = scratch[3, :3], scratch[4, :3]
    yt, rt = scratch[5], scratch[6]
    stiffnesses(par, b)
    rows_k = 3 if want_jacobian else 0     # K_κ, K_f only for the Jacobian
    Kk = work[1][0:rows_k, 0:3]
    Kf = work[1][3:3 + rows_k, 0:3]
    for i in range(3):
        kb[i] = yb[KAP + i]
        fb[i] = yb[FRC + i]
    if not solve_cell_law(kb, fb, b, 0.25 * ds * ds, kt, Kk, Kf):
        return False
    yt[:] = yb
    rt[:] = rb
    for i in range(3):
        yt[KAP + i] = kt[i]
        rt[KAP + i] = kt_weight * kt[i] + ktd[i]       # k̃̇ (its constant part: the caller's)
    mass_times(rt, par, flags, mass)
    balance(yt, par, flags, fext_j, g)
    for i in range(3):
        u[i] = b[i] * (kb[i] - kt[i])
    # −k̃ × Bk̃ (balance's) + (−k̃ × B(κ̄ − k̃)) = −k̃ × Bκ̄
    g[ROW_AM + 0] -= kt[1] * u[2] - kt[2] * u[1]
    g[ROW_AM + 1] -= kt[2] * u[0] - kt[0] * u[2]
    g[ROW_AM + 2] -= kt[0] * u[1] - kt[1] * u[0]
    add_compatibility(yt, dy, ds, g)
    if not want_jacobian:
        return True
    _mass_matrix(par, flags, mm)
    for i in range(3):
        mm[ROW_OC + i, KAP + i] = 0.0
        for a in range(3):
            mm[ROW_OC + i, KAP + a] = Kk[i, a]
            mm[ROW_OC + i, FRC + a] = Kf[i, a]
    gt = work[2]                          # ∂G̃/∂(yt), then mapped to ∂/∂ȳ through k̃(κ̄, f̄)
    balance_jacobian(yt, par, flags, gt)
    compatibility_jacobian(yt, dy, ds, work[0], jd)
    for i in range(NVAR):
        for c in range(NVAR):
            gt[i, c] += work[0][i, c]
    _skew_into(u, gt, ROW_AM, KAP, 1.0)        # ∂(−k̃ × u)/∂k̃ = [u]×, and u's own k̃: [k̃]× B
    for a in range(3):                    # column a of [k̃]× B is b_a k̃ × e_a
        gt[ROW_AM + 0, KAP + a] += (kt[1] * (a == 2) - kt[2] * (a == 1)) * b[a]
        gt[ROW_AM + 1, KAP + a] += (kt[2] * (a == 0) - kt[0] * (a == 2)) * b[a]
        gt[ROW_AM + 2, KAP + a] += (kt[0] * (a == 1) - kt[1] * (a == 0)) * b[a]
    for i in range(NVAR):
        for c in range(NVAR):
            dgc[i, c] = gt[i, c]
        for c in range(3):
            acc_k = 0.0
            acc_f = 0.0
            for a in range(3):
                acc_k += gt[i, KAP + a] * Kk[a, c]
                acc_f += gt[i, KAP + a] * Kf[a, c]
            dgc[i, KAP + c] = acc_k
            dgc[i, FRC + c] = gt[i, FRC + c] + acc_f
    for a in range(3):                    # ∂(−k̃ × Bκ̄)/∂κ̄ at fixed k̃ = −[k̃]× B
        dgc[ROW_AM + 0, KAP + a] -= (kt[1] * (a == 2) - kt[2] * (a == 1)) * b[a]
        dgc[ROW_AM + 1, KAP + a] -= (kt[2] * (a == 0) - kt[0] * (a == 2)) * b[a]
        dgc[ROW_AM + 2, KAP + a] -= (kt[0] * (a == 1) - kt[1] * (a == 0)) * b[a]
    return True


@njit(cache=True)
def cell_history(y_n, yd_n, ktd_n, par, flags, fext_n, one_minus_alpha_m, one_minus_alpha_f,
                 out):
    """out[j] = h_j (N, 12): the level-n part of every cell residual, weighted by
    1 − α_m (rates) and 1 − α_f (everything else); ``ktd_n`` (N, 3) [1/(m s)]: the conjugate
    rows' cell strain rates k̃̇_n (unread by the other rows). Returns False if a cell law of
    the conjugate rows has no solution at level n."""
    if flags[S_COMPAT] == COMPAT_CONJUGATE:
        return _conjugate_history(y_n, yd_n, ktd_n, par, flags, fext_n, one_minus_alpha_m,
                                  one_minus_alpha_f, out)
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
        if flags[S_COMPAT] == COMPAT_GEOMETRIC:
            add_compatibility(yb, dy, ds, g)
        for c in range(NVAR):
            out[j, c] += one_minus_alpha_f * (tmp[c] + g[c])
    return True


@njit(cache=True)
def _conjugate_history(y_n, yd_n, ktd_n, par, flags, fext_n, one_minus_alpha_m,
                       one_minus_alpha_f, out):
    """cell_history for the conjugate rows: the OC rows' level-n rate is k̃̇_n."""
    ncell = y_n.shape[0] - 1
    ds = par[P_DS]
    yb = np.empty(NVAR)
    dy = np.empty(NVAR)
    rb = np.empty(NVAR)
    tmp = np.empty(NVAR)
    g = np.empty(NVAR)
    k = np.empty(NVAR)
    mat = np.empty((NVAR, NVAR))
    work = np.empty((4, NVAR, NVAR))
    ok = True
    for j in range(ncell):
        for c in range(NVAR):
            rb[c] = 0.5 * (yd_n[j, c] + yd_n[j + 1, c])
            yb[c] = 0.5 * (y_n[j, c] + y_n[j + 1, c])
            dy[c] = (y_n[j + 1, c] - y_n[j, c]) / ds
        if not conjugate_cell(yb, dy, rb, 0.0, ktd_n[j], par, flags, fext_n[j], tmp, g, False,
                              mat, mat, mat, work):
            ok = False                    # NaN rows: the step's Newton fails, the step is cut
            out[j, :] = np.nan
            continue
        stiffness_times(dy, par, k)
        for c in range(NVAR):
            out[j, c] = one_minus_alpha_m * tmp[c] + one_minus_alpha_f * (k[c] + g[c])
    return ok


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
    if flags[S_STRETCH]:
        out[ROW_PC, FRC] = par[P_CS]
        out[ROW_PC + 1, FRC + 1] = par[P_CS]
        out[ROW_PC + 2, FRC + 2] = par[P_CE]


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
def _end_rows(y, bc_idx, bc_val, varscale, res, ab, want_jacobian):
    """The six end-condition rows at each end, scaled, into ``res`` (and ``ab``)."""
    ncell = y.shape[0] - 1
    for e in range(2):
        node = 0 if e == 0 else ncell
        row0 = 0 if e == 0 else NBC + NVAR * ncell
        for k in range(NBC):
            c = bc_idx[e, k]
            s = 1.0 / varscale[c]
            res[row0 + k] = (y[node, c] - bc_val[e, k]) * s
            if want_jacobian:
                band_add(ab, KL, KU, row0 + k, NVAR * node + c, s)


@njit(cache=True)
def _cell_means(y, y_n, yd_n, j, c_rate, c_hist, ds, rb, yb, dy):
    """Cell j's mean rate r̄ (level n+1), mean ȳ and difference y'."""
    for c in range(NVAR):
        r0 = c_rate * (y[j, c] - y_n[j, c]) - c_hist * yd_n[j, c]
        r1 = c_rate * (y[j + 1, c] - y_n[j + 1, c]) - c_hist * yd_n[j + 1, c]
        rb[c] = 0.5 * (r0 + r1)
        yb[c] = 0.5 * (y[j, c] + y[j + 1, c])
        dy[c] = (y[j + 1, c] - y[j, c]) / ds


@njit(cache=True)
def _band_cell(ab, rowscale, j, alpha_m, c_rate, alpha_f, ds, mm, dg, jb, kk, jd):
    """Cell j's rows of the Jacobian into ``ab``: ∂/∂ȳ (mass mm, G's dg + jb) shared by its
    two nodes, ∂/∂y' (kk + jd) with the difference's signs."""
    row0 = NBC + NVAR * j
    for i in range(NVAR):
        s = rowscale[i]
        for c in range(NVAR):
            common = 0.5 * (alpha_m * c_rate * mm[i, c] + alpha_f * (dg[i, c] + jb[i, c]))
            step = alpha_f * (kk[i, c] + jd[i, c]) / ds
            if common != 0.0 or step != 0.0:
                band_add(ab, KL, KU, row0 + i, NVAR * j + c, (common - step) * s)
                band_add(ab, KL, KU, row0 + i, NVAR * (j + 1) + c, (common + step) * s)


@njit(cache=True)
def _largest(res):
    rmax = 0.0
    for i in range(res.shape[0]):
        rmax = max(rmax, abs(res[i]))
    return rmax


@njit(cache=True)
def assemble(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
             rowscale, varscale, res, ab, want_jacobian):
    """Scaled residual ``res`` (12(N+1),) and, if asked, its Jacobian in ``ab`` (band storage).

    ``coef = (c_rate, c_hist, 1 − α_m, 1 − α_f)`` (AlphaCoefficients.newton_coefficients);
    ``bc_idx``/``bc_val`` (2, 6): end
    conditions at s = 0 (row 0) and s = L (row 1); ``rowscale`` (12,) scales
    cell rows, ``varscale`` (12,) the end-condition rows.
    With the conjugate rows ``hist`` holds the constant part of k̃̇ too (:func:`strain_history`).
    Returns the largest scaled residual (NaN rows and inf where a cell law of the conjugate
    rows has no solution: Newton then fails and the step is cut).
    """
    if flags[S_COMPAT] == COMPAT_CONJUGATE:
        none = np.empty((0, 3))
        none3 = np.empty((0, 3, 3))
        return _assemble_conjugate(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                                   rowscale, varscale, res, ab, want_jacobian, none, none3,
                                   none3)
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
    _end_rows(y, bc_idx, bc_val, varscale, res, ab, want_jacobian)
    for j in range(ncell):
        _cell_means(y, y_n, yd_n, j, c_rate, c_hist, ds, rb, yb, dy)
        mass_times(rb, par, flags, tmp)
        stiffness_times(dy, par, g)
        for c in range(NVAR):
            tmp[c] = alpha_m * tmp[c] + alpha_f * g[c]
        balance(yb, par, flags, fext[j], g)
        if flags[S_COMPAT] == COMPAT_GEOMETRIC:
            add_compatibility(yb, dy, ds, g)
        row0 = NBC + NVAR * j
        for c in range(NVAR):
            res[row0 + c] = (tmp[c] + alpha_f * g[c] + hist[j, c]) * rowscale[c]
        if want_jacobian:
            balance_jacobian(yb, par, flags, dg)
            if flags[S_COMPAT] == COMPAT_GEOMETRIC:
                compatibility_jacobian(yb, dy, ds, jb, jd)
            else:
                jb[:, :] = 0.0
                jd[:, :] = 0.0
            _band_cell(ab, rowscale, j, alpha_m, c_rate, alpha_f, ds, mm, dg, jb, kk, jd)
    return _largest(res)


@njit(cache=True)
def assemble_keeping_strains(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                             rowscale, varscale, res, ab, want_jacobian, kc, Kk, Kf):
    """:func:`assemble`, which with the conjugate rows also leaves the cell strains k̃ of
    ``y`` in ``kc`` (N, 3) [1/m] and, with the Jacobian, K_κ, K_f in ``Kk``, ``Kf`` (N, 3, 3)
    (cell_law.cell_strain_jacobians): the cell laws it solved anyway, for the far support's
    rows at the same point (held.support_residual's ``known_strains``). Arrays of another
    length are left alone."""
    if flags[S_COMPAT] == COMPAT_CONJUGATE:
        return _assemble_conjugate(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                                   rowscale, varscale, res, ab, want_jacobian, kc, Kk, Kf)
    return assemble(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val, rowscale,
                    varscale, res, ab, want_jacobian)


@njit(cache=True)
def _assemble_conjugate(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                        rowscale, varscale, res, ab, want_jacobian, kc, Kk, Kf):
    """:func:`assemble` for the conjugate rows (conjugate_cell per cell); the cell strains
    into ``kc``, ``Kk``, ``Kf`` if they have a row per cell (assemble_keeping_strains)."""
    nnode = y.shape[0]
    ncell = nnode - 1
    keep = kc.shape[0] == ncell
    keep_jacobians = keep and want_jacobian and Kk.shape[0] == ncell and Kf.shape[0] == ncell
    ds = par[P_DS]
    c_rate, c_hist, one_minus_alpha_m, one_minus_alpha_f = coef[0], coef[1], coef[2], coef[3]
    alpha_m = 1.0 - one_minus_alpha_m        # weight of the level-(n+1) rates
    alpha_f = 1.0 - one_minus_alpha_f        # weight of the level-(n+1) K y' + G(y)
    yb = np.empty(NVAR)
    dy = np.empty(NVAR)
    rb = np.empty(NVAR)
    tmp = np.empty(NVAR)
    g = np.empty(NVAR)
    k = np.empty(NVAR)
    mm = np.empty((NVAR, NVAR))
    kk = np.empty((NVAR, NVAR))
    dg = np.empty((NVAR, NVAR))
    jd = np.empty((NVAR, NVAR))
    zero = np.zeros((NVAR, NVAR))         # conjugate_cell's dg has the corrections in it
    work = np.empty((4, NVAR, NVAR))
    zero3 = np.zeros(3)
    if want_jacobian:
        ab[:, :] = 0.0
        _stiffness_matrix(par, kk)
    _end_rows(y, bc_idx, bc_val, varscale, res, ab, want_jacobian)
    solved = True
    for j in range(ncell):
        _cell_means(y, y_n, yd_n, j, c_rate, c_hist, ds, rb, yb, dy)
        row0 = NBC + NVAR * j
        if not conjugate_cell(yb, dy, rb, c_rate, zero3, par, flags, fext[j], tmp, g,
                              want_jacobian, mm, dg, jd, work):
            solved = False
            for c in range(NVAR):
                res[row0 + c] = np.nan
            continue
        if keep:                          # conjugate_cell's k̃ and K_κ, K_f (in work: its doc)
            for i in range(3):
                kc[j, i] = work[3][2, i]
                if keep_jacobians:
                    for a in range(3):
                        Kk[j, i, a] = work[1][i, a]
                        Kf[j, i, a] = work[1][3 + i, a]
        stiffness_times(dy, par, k)
        for c in range(NVAR):
            res[row0 + c] = (alpha_m * tmp[c] + alpha_f * (k[c] + g[c]) + hist[j, c]) * rowscale[c]
        if want_jacobian:
            _band_cell(ab, rowscale, j, alpha_m, c_rate, alpha_f, ds, mm, dg, zero, kk, jd)
    return _largest(res) if solved else np.inf


@njit(cache=True)
def strain_history(kt_n, ktd_n, coef, hist):
    """hist (N, 12) += −α_m (c_rate k̃_n + c_hist k̃̇_n) in the OC rows: the constant part of the
    conjugate rows' k̃̇_{n+1} = c_rate (k̃_{n+1} − k̃_n) − c_hist k̃̇_n (physical units, like
    cell_history; ``kt_n``, ``ktd_n`` (N, 3) [1/m, 1/(m s)])."""
    alpha_m = 1.0 - coef[2]
    for j in range(hist.shape[0]):
        for i in range(3):
            hist[j, ROW_OC + i] -= alpha_m * (coef[0] * kt_n[j, i] + coef[1] * ktd_n[j, i])
