"""The cell strain k̃ of the conjugate rows: the strain that every cell's frame step, chord and
strain energy are made of (docs/supports.md, "Conjugate rows").

With the box rows (``compatibility`` 'box' or 'geometric') a cell's strain is the mean of its
nodal curvatures, k̃ = κ̄. With the conjugate rows the nodal κ is read as the nodal moment over
the stiffness (M = Bκ, whose cell mean and difference the angular-momentum row uses) and the
cell strain solves the **cell law**

    Φ(k̃, f̄) = A (B k̃ − Dᵀ f̄) − c d × (f̄ × k̃) = B κ̄,

A = I + c k̃k̃ᵀ, s = 1 + c|k̃|², d = e3 − c k̃3 k̃/s (the cell's chord direction, per unit of
ds), D = ∂d/∂k̃, c = ds²/4. It is what makes the geometric compatibility rows written in k̃
power-conjugate to the box momentum rows: the tension does work on the chord, which shortens
with bending and twist, so the strain energy ½ k̃·Bk̃ changes exactly by the rows' power. k̃ − κ̄
is O(ds²). The law is regular while each cell is below its own buckling load, EI + c f̄3 > 0
and GJ + 2c f̄3 > 0 (f̄3 < 0 is compression): N > L √(|f̄3| / (2 GJ)).

Φ is solved by Newton from k̃ = κ̄ (3 × 3, complex-step Jacobian); its derivatives
K_κ = ∂k̃/∂κ̄ = Φ_k⁻¹ B and K_f = ∂k̃/∂f̄ = −Φ_k⁻¹ Φ_f follow by the implicit function theorem.
"""
import numpy as np
from numba import njit

from .layout import COMPAT_CONJUGATE, FRC, KAP, P_DS, P_EI1, P_EI2, P_GJ, S_COMPAT

COMPLEX_STEP = 1e-30
CELL_LAW_TOL = 1e-14          # relative Newton update at which k̃ is taken as converged
CELL_LAW_MAX_ITER = 30


@njit(cache=True)
def cell_moment(k, f, b, c, out):
    """out (3,) = Φ(k̃ = k, f̄ = f) [N m] for stiffnesses ``b`` (3,) [N m²] (any float or complex
    dtype in ``k``, ``out``)."""
    s = 1.0 + c * (k[0] * k[0] + k[1] * k[1] + k[2] * k[2])
    kf = k[0] * f[0] + k[1] * f[1] + k[2] * f[2]
    e = 2.0 * c * c * k[2] * kf / (s * s)
    # w = B k − Dᵀ f,  Dᵀ f = −(c/s) k3 f − (c/s)(k·f) e3 + e k
    w0 = b[0] * k[0] + (c / s) * k[2] * f[0] - e * k[0]
    w1 = b[1] * k[1] + (c / s) * k[2] * f[1] - e * k[1]
    w2 = b[2] * k[2] + (c / s) * k[2] * f[2] + (c / s) * kf - e * k[2]
    kw = k[0] * w0 + k[1] * w1 + k[2] * w2
    # d = e3 − (c k3/s) k, and f × k
    a = c * k[2] / s
    d0, d1, d2 = -a * k[0], -a * k[1], 1.0 - a * k[2]
    p0 = f[1] * k[2] - f[2] * k[1]
    p1 = f[2] * k[0] - f[0] * k[2]
    p2 = f[0] * k[1] - f[1] * k[0]
    out[0] = w0 + c * kw * k[0] - c * (d1 * p2 - d2 * p1)
    out[1] = w1 + c * kw * k[1] - c * (d2 * p0 - d0 * p2)
    out[2] = w2 + c * kw * k[2] - c * (d0 * p1 - d1 * p0)


@njit(cache=True)
def _moment_jacobian(k, f, b, c, jac):
    """jac (3, 3) = ∂Φ/∂k̃ at (k, f), by the complex step (Φ is rational in k̃)."""
    z = np.empty(3, dtype=np.complex128)
    out = np.empty(3, dtype=np.complex128)
    fz = np.empty(3, dtype=np.complex128)
    for i in range(3):
        fz[i] = f[i]
    for col in range(3):
        for i in range(3):
            z[i] = k[i]
        z[col] += 1j * COMPLEX_STEP
        cell_moment(z, fz, b, c, out)
        for i in range(3):
            jac[i, col] = out[i].imag / COMPLEX_STEP


@njit(cache=True)
def solve_cell_law(kb, fb, b, c, kt, Kk, Kf):
    """k̃ (``kt`` (3,)) [1/m] with Φ(k̃, f̄ = ``fb``) = B κ̄ (``kb``), and, if ``Kk`` has rows,
    K_κ = ∂k̃/∂κ̄ and K_f = ∂k̃/∂f̄ (3, 3) [1, 1/(N m)]. Returns False if Newton did not
    converge (a cell past its buckling load)."""
    target = np.empty(3)
    r = np.empty(3)
    jac = np.empty((3, 3))
    for i in range(3):
        target[i] = b[i] * kb[i]
        kt[i] = kb[i]
    converged = False
    for _ in range(CELL_LAW_MAX_ITER):
        cell_moment(kt, fb, b, c, r)
        _moment_jacobian(kt, fb, b, c, jac)
        for i in range(3):
            r[i] -= target[i]
        if not np.all(np.isfinite(jac)) or np.linalg.det(jac) == 0.0:
            return False
        dk = np.linalg.solve(jac, r)
        size, scale = 0.0, 0.0
        for i in range(3):
            kt[i] -= dk[i]
            size = max(size, abs(dk[i]))
            scale = max(scale, abs(kt[i]))
        if not size <= 1e300:
            return False
        if size <= CELL_LAW_TOL * scale or size == 0.0:
            converged = True
            break
    if not converged:
        return False
    if Kk.shape[0] == 0:
        return True
    _moment_jacobian(kt, fb, b, c, jac)
    inv = np.linalg.inv(jac)
    phi0 = np.empty(3)
    phi1 = np.empty(3)
    unit = np.zeros(3)
    zero = np.zeros(3)
    cell_moment(kt, zero, b, c, phi0)
    for col in range(3):          # Φ is linear in f̄: its columns by differences, exactly
        unit[:] = 0.0
        unit[col] = 1.0
        cell_moment(kt, unit, b, c, phi1)
        for i in range(3):
            r[i] = phi1[i] - phi0[i]
        for i in range(3):
            acc = 0.0
            for a in range(3):
                acc += inv[i, a] * r[a]
            Kf[i, col] = -acc
    for i in range(3):
        for a in range(3):
            Kk[i, a] = inv[i, a] * b[a]
    return True


@njit(cache=True)
def stiffnesses(par, out):
    """out (3,) = (EI1, EI2, GJ) [N m²]."""
    out[0] = par[P_EI1]
    out[1] = par[P_EI2]
    out[2] = par[P_GJ]


@njit(cache=True)
def cell_strains(y, par, flags, out):
    """out (N, 3) = every cell's strain k̃ [1/m]: κ̄ for the box and geometric rows, the cell
    law's for the conjugate rows. Returns False if a cell law has no solution (out then holds
    κ̄ there)."""
    ds = par[P_DS]
    conjugate = flags[S_COMPAT] == COMPAT_CONJUGATE
    b = np.empty(3)
    stiffnesses(par, b)
    kb = np.empty(3)
    fb = np.empty(3)
    kt = np.empty(3)
    none = np.empty((0, 3))
    ok = True
    for j in range(y.shape[0] - 1):
        for i in range(3):
            kb[i] = 0.5 * (y[j, KAP + i] + y[j + 1, KAP + i])
            fb[i] = 0.5 * (y[j, FRC + i] + y[j + 1, FRC + i])
            out[j, i] = kb[i]
        if conjugate:
            if solve_cell_law(kb, fb, b, 0.25 * ds * ds, kt, none, none):
                out[j, :] = kt
            else:
                ok = False
    return ok


@njit(cache=True)
def cell_strain_jacobians(y, par, flags, Kk, Kf):
    """Kk, Kf (N, 3, 3) = ∂k̃_j/∂κ̄_j [1] and ∂k̃_j/∂f̄_j [1/(N m)] of every cell (I and 0 for
    the box and geometric rows). Returns False if a cell law has no solution."""
    ds = par[P_DS]
    conjugate = flags[S_COMPAT] == COMPAT_CONJUGATE
    b = np.empty(3)
    stiffnesses(par, b)
    kb = np.empty(3)
    fb = np.empty(3)
    kt = np.empty(3)
    ok = True
    for j in range(y.shape[0] - 1):
        Kk[j, :, :] = 0.0
        Kf[j, :, :] = 0.0
        for i in range(3):
            Kk[j, i, i] = 1.0
            kb[i] = 0.5 * (y[j, KAP + i] + y[j + 1, KAP + i])
            fb[i] = 0.5 * (y[j, FRC + i] + y[j + 1, FRC + i])
        if conjugate:
            ok &= solve_cell_law(kb, fb, b, 0.25 * ds * ds, kt, Kk[j], Kf[j])
    return ok
