"""The four balance laws of the Kirchhoff rod, split as ``M ẏ + K y' + G(y) = 0``.

Paper eqs. (1)–(4) with ``q = Bκ`` (eq. 5), ``r = a3 = (0, 0, 1)``, body-frame
components, rows and columns as in :mod:`rodfmu.core.layout`:

    LM  m v̇            − f'   + [m ω×v − κ×f − f_e]              = 0   eq. (1)
    AM  I_m ω̇          − Bκ'  + [ω×(I_m ω) − κ×(Bκ) + f×r]       = 0   eq. (2)
    PC                 − v'   + [ω×r − κ×v]                      = 0   eq. (3)
    OC  κ̇              − ω'   + [−κ×ω]                           = 0   eq. (4)

``M`` and ``K`` are constant for a uniform rod; every nonlinearity and every
load sits in ``G``.

A rod that stretches and shears (``flags[S_STRETCH]``, the special Cosserat rod) has the
strain r = a3 + C f, C = diag(c_s, c_s, c_e) = diag(1/GA, 1/GA, 1/EA) (GA with its shear
coefficient), in place of r = a3: the PC rows gain its rate C ḟ (in M) and ω × C f, the AM
rows f × C f (docs/stretch.md).

External loads ``f_e`` per unit length: follower force
``−F r`` (constant in the body frame, so its Jacobian is zero), drag (drag.py)
and an optional applied force density (a perturbation pulse). Terms whose
effect is off are skipped, not multiplied by zero.
"""
from numba import njit

from .drag import drag_components, drag_jacobian_rows
from .layout import (DRAG_NONE, FRC, KAP, OMG, P_CE, P_CS, P_DRAG_N, P_DRAG_T, P_EI1, P_EI2,
                     P_FOLLOW, P_GJ, P_J1, P_J2, P_J3, P_M, ROW_AM, ROW_LM, ROW_OC, ROW_PC, S_DRAG,
                     S_EXTERNAL, S_FOLLOW, S_ROTARY, S_STRETCH, VEL)


@njit(cache=True)
def _cross_into(a, b, out, sign):
    """out += sign · a × b for 3-vectors."""
    out[0] += sign * (a[1] * b[2] - a[2] * b[1])
    out[1] += sign * (a[2] * b[0] - a[0] * b[2])
    out[2] += sign * (a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _cross3_into(a, b0, b1, b2, out, sign):
    """out += sign · a × b for a 3-vector ``a`` and b = (b0, b1, b2) (as _cross_into)."""
    out[0] += sign * (a[1] * b2 - a[2] * b1)
    out[1] += sign * (a[2] * b0 - a[0] * b2)
    out[2] += sign * (a[0] * b1 - a[1] * b0)


@njit(cache=True)
def _skew_into(a, J, r0, c0, sign):
    """J[r0:r0+3, c0:c0+3] += sign · [a]×, where [a]× b = a × b."""
    J[r0 + 0, c0 + 1] -= sign * a[2]
    J[r0 + 0, c0 + 2] += sign * a[1]
    J[r0 + 1, c0 + 0] += sign * a[2]
    J[r0 + 1, c0 + 2] -= sign * a[0]
    J[r0 + 2, c0 + 0] -= sign * a[1]
    J[r0 + 2, c0 + 1] += sign * a[0]


@njit(cache=True)
def _skew3_into(a0, a1, a2, J, r0, c0, sign):
    """J[r0:r0+3, c0:c0+3] += sign · [a]× for a = (a0, a1, a2) (as _skew_into)."""
    J[r0 + 0, c0 + 1] -= sign * a2
    J[r0 + 0, c0 + 2] += sign * a1
    J[r0 + 1, c0 + 0] += sign * a2
    J[r0 + 1, c0 + 2] -= sign * a0
    J[r0 + 2, c0 + 0] -= sign * a1
    J[r0 + 2, c0 + 1] += sign * a0


@njit(cache=True)
def _skew_diag_into(a, d, J, r0, c0, sign):
    """J[r0:r0+3, c0:c0+3] += sign · [a]× diag(d), column by column (d a 3-tuple)."""
    for j in range(3):
        J[r0 + 0, c0 + j] += sign * ((-a[2] * (j == 1) + a[1] * (j == 2)) * d[j])
        J[r0 + 1, c0 + j] += sign * ((a[2] * (j == 0) - a[0] * (j == 2)) * d[j])
        J[r0 + 2, c0 + j] += sign * ((-a[1] * (j == 0) + a[0] * (j == 1)) * d[j])


@njit(cache=True)
def mass_times(z, par, flags, out):
    """out = M z (12,): m on v (LM rows), I_m on ω (AM rows, if rotary inertia), I on κ (OC rows)."""
    out[:] = 0.0
    m = par[P_M]
    for i in range(3):
        out[ROW_LM + i] = m * z[VEL + i]
        out[ROW_OC + i] = z[KAP + i]
    if flags[S_ROTARY]:
        out[ROW_AM] = par[P_J1] * z[OMG]
        out[ROW_AM + 1] = par[P_J2] * z[OMG + 1]
        out[ROW_AM + 2] = par[P_J3] * z[OMG + 2]
    if flags[S_STRETCH]:                   # ṙ = C ḟ in the PC rows
        out[ROW_PC] = par[P_CS] * z[FRC]
        out[ROW_PC + 1] = par[P_CS] * z[FRC + 1]
        out[ROW_PC + 2] = par[P_CE] * z[FRC + 2]


@njit(cache=True)
def stiffness_times(z, par, out):
    """out = K z (12,): −f' (LM), −Bκ' (AM), −v' (PC), −ω' (OC) for z = y'."""
    out[ROW_AM] = -par[P_EI1] * z[KAP]
    out[ROW_AM + 1] = -par[P_EI2] * z[KAP + 1]
    out[ROW_AM + 2] = -par[P_GJ] * z[KAP + 2]
    for i in range(3):
        out[ROW_LM + i] = -z[FRC + i]
        out[ROW_PC + i] = -z[VEL + i]
        out[ROW_OC + i] = -z[OMG + i]


@njit(cache=True)
def balance(y, par, flags, fext, out):
    """out = G(y) (12,) for one node state ``y`` (12,); ``fext`` (3,) is an applied force density."""
    kap = y[KAP:KAP + 3]
    v = y[VEL:VEL + 3]
    w = y[OMG:OMG + 3]
    f = y[FRC:FRC + 3]
    out[:] = 0.0
    lm = out[ROW_LM:ROW_LM + 3]
    am = out[ROW_AM:ROW_AM + 3]
    pc = out[ROW_PC:ROW_PC + 3]
    oc = out[ROW_OC:ROW_OC + 3]
    # eq. (1): m ω×v − κ×f − f_e
    m = par[P_M]
    _cross_into(w, v, lm, m)
    _cross_into(kap, f, lm, -1.0)
    if flags[S_FOLLOW]:
        lm[2] += par[P_FOLLOW]            # f_e = −F a3
    if flags[S_DRAG] != DRAG_NONE:
        fd0, fd1, fd2 = drag_components(v, flags[S_DRAG], par[P_DRAG_N], par[P_DRAG_T])
        lm[0] -= fd0
        lm[1] -= fd1
        lm[2] -= fd2
    if flags[S_EXTERNAL]:
        for i in range(3):
            lm[i] -= fext[i]
    # eq. (2): ω×(I_m ω) − κ×(Bκ) + f×r; the products are numbers, not arrays: this runs once
    # per cell and residual, and an array allocation per call was half its time
    _cross3_into(kap, par[P_EI1] * kap[0], par[P_EI2] * kap[1], par[P_GJ] * kap[2], am, -1.0)
    am[0] += f[1]                          # f × (0, 0, 1) = (f2, −f1, 0)
    am[1] -= f[0]
    if flags[S_ROTARY]:
        _cross3_into(w, par[P_J1] * w[0], par[P_J2] * w[1], par[P_J3] * w[2], am, 1.0)
    # eq. (3): ω×r − κ×v ;  ω × (0,0,1) = (ω2, −ω1, 0)
    pc[0] += w[1]
    pc[1] -= w[0]
    _cross_into(kap, v, pc, -1.0)
    if flags[S_STRETCH]:                   # r = a3 + C f: f × C f (AM), ω × C f (PC)
        c0, c1, c2 = par[P_CS] * f[0], par[P_CS] * f[1], par[P_CE] * f[2]
        _cross3_into(f, c0, c1, c2, am, 1.0)
        _cross3_into(w, c0, c1, c2, pc, 1.0)
    # eq. (4): −κ×ω
    _cross_into(kap, w, oc, -1.0)


@njit(cache=True)
def balance_jacobian(y, par, flags, out):
    """out = ∂G/∂y (12, 12) at node state ``y`` (overwritten)."""
    kap = y[KAP:KAP + 3]
    v = y[VEL:VEL + 3]
    w = y[OMG:OMG + 3]
    f = y[FRC:FRC + 3]
    out[:, :] = 0.0
    m = par[P_M]
    # LM: m ω×v − κ×f − f_drag(v)
    _skew_into(v, out, ROW_LM, OMG, -m)        # ∂(ω×v)/∂ω = −[v]×
    _skew_into(w, out, ROW_LM, VEL, m)         # ∂(ω×v)/∂v = [ω]×
    _skew_into(f, out, ROW_LM, KAP, 1.0)       # ∂(−κ×f)/∂κ = [f]×
    _skew_into(kap, out, ROW_LM, FRC, -1.0)    # ∂(−κ×f)/∂f = −[κ]×
    if flags[S_DRAG] != DRAG_NONE:
        jd = drag_jacobian_rows(v, flags[S_DRAG], par[P_DRAG_N], par[P_DRAG_T])
        for i in range(3):
            for j in range(3):
                out[ROW_LM + i, VEL + j] -= jd[i][j]
    # AM: −κ×(Bκ) + f×r (+ ω×(I_m ω)); tuples, not arrays (no allocation per cell)
    b = (par[P_EI1], par[P_EI2], par[P_GJ])
    _skew3_into(b[0] * kap[0], b[1] * kap[1], b[2] * kap[2], out, ROW_AM, KAP, 1.0)
    _skew_diag_into(kap, b, out, ROW_AM, KAP, -1.0)   # ∂(−κ×Bκ)/∂κ = [Bκ]× − [κ]× B
    out[ROW_AM, FRC + 1] += 1.0
    out[ROW_AM + 1, FRC + 0] -= 1.0
    if flags[S_ROTARY]:
        jm = (par[P_J1], par[P_J2], par[P_J3])
        _skew3_into(jm[0] * w[0], jm[1] * w[1], jm[2] * w[2], out, ROW_AM, OMG, -1.0)
        _skew_diag_into(w, jm, out, ROW_AM, OMG, 1.0)  # ∂(ω×Jω)/∂ω = [ω]× J − [Jω]×
    # PC: ω×r − κ×v
    out[ROW_PC, OMG + 1] += 1.0
    out[ROW_PC + 1, OMG + 0] -= 1.0
    _skew_into(v, out, ROW_PC, KAP, 1.0)       # ∂(−κ×v)/∂κ = [v]×
    _skew_into(kap, out, ROW_PC, VEL, -1.0)
    if flags[S_STRETCH]:
        c = (par[P_CS], par[P_CS], par[P_CE])
        # ∂(f×Cf)/∂f = [f]× C − [Cf]×,  ∂(ω×Cf)/∂ω = −[Cf]×,  ∂(ω×Cf)/∂f = [ω]× C
        _skew3_into(c[0] * f[0], c[1] * f[1], c[2] * f[2], out, ROW_AM, FRC, -1.0)
        _skew3_into(c[0] * f[0], c[1] * f[1], c[2] * f[2], out, ROW_PC, OMG, -1.0)
        _skew_diag_into(f, c, out, ROW_AM, FRC, 1.0)
        _skew_diag_into(w, c, out, ROW_PC, FRC, 1.0)
    # OC: −κ×ω
    _skew_into(w, out, ROW_OC, KAP, 1.0)
    _skew_into(kap, out, ROW_OC, OMG, -1.0)
