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

Φ is solved from k̃ = κ̄ (3 × 3: a chord iteration, Newton where it is slow); its derivatives
K_κ = ∂k̃/∂κ̄ = Φ_k⁻¹ B and K_f = ∂k̃/∂f̄ = −Φ_k⁻¹ Φ_f follow by the implicit function theorem.
"""
import numpy as np
from numba import njit

from .layout import (COMPAT_CONJUGATE, FRC, KAP, P_CE, P_CS, P_DS, P_EI1, P_EI2, P_GJ, S_COMPAT,
                     S_STRETCH)

COMPLEX_STEP = 1e-30
CELL_LAW_TOL = 1e-14          # relative Newton update at which k̃ is taken as converged
CELL_LAW_MAX_ITER = 30
CHORD_RATE = 0.05             # slowest contraction of the chord iteration kept
# the first-order Jacobian's smallest pivot, as a fraction of the smallest stiffness, above
# which the root is taken as the stable one without the exact (complex-step) Jacobian: its
# error, O(c² |k|² ...), is far below this for any cell that the cell law can be solved on
SPD_SURE = 0.1


@njit(cache=True)
def _phi(k0, k1, k2, f0, f1, f2, b0, b1, b2, c):
    """Φ(k̃, f̄) [N m] component by component (scalars of any float or complex type: no arrays,
    so that it costs what its arithmetic costs)."""
    s = 1.0 + c * (k0 * k0 + k1 * k1 + k2 * k2)
    kf = k0 * f0 + k1 * f1 + k2 * f2
    e = 2.0 * c * c * k2 * kf / (s * s)
    # w = B k − Dᵀ f,  Dᵀ f = −(c/s) k3 f − (c/s)(k·f) e3 + e k
    w0 = b0 * k0 + (c / s) * k2 * f0 - e * k0
    w1 = b1 * k1 + (c / s) * k2 * f1 - e * k1
    w2 = b2 * k2 + (c / s) * k2 * f2 + (c / s) * kf - e * k2
    kw = k0 * w0 + k1 * w1 + k2 * w2
    # d = e3 − (c k3/s) k, and p = f × k
    a = c * k2 / s
    d0, d1, d2 = -a * k0, -a * k1, 1.0 - a * k2
    p0 = f1 * k2 - f2 * k1
    p1 = f2 * k0 - f0 * k2
    p2 = f0 * k1 - f1 * k0
    return (w0 + c * kw * k0 - c * (d1 * p2 - d2 * p1),
            w1 + c * kw * k1 - c * (d2 * p0 - d0 * p2),
            w2 + c * kw * k2 - c * (d0 * p1 - d1 * p0))


@njit(cache=True)
def cell_moment(k, f, b, c, out):
    """out (3,) = Φ(k̃ = k, f̄ = f) [N m] for stiffnesses ``b`` (3,) [N m²]."""
    out[0], out[1], out[2] = _phi(k[0], k[1], k[2], f[0], f[1], f[2], b[0], b[1], b[2], c)


@njit(cache=True)
def _moment_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c):
    """∂Φ/∂k̃ (9 values, row by row) at (k̃, f̄), by the complex step (Φ is rational in k̃)."""
    h = 1j * COMPLEX_STEP
    a0, a1, a2 = _phi(k0 + h, k1, k2, f0, f1, f2, b0, b1, b2, c)
    e0, e1, e2 = _phi(k0, k1 + h, k2, f0, f1, f2, b0, b1, b2, c)
    g0, g1, g2 = _phi(k0, k1, k2 + h, f0, f1, f2, b0, b1, b2, c)
    s = 1.0 / COMPLEX_STEP
    return (a0.imag * s, e0.imag * s, g0.imag * s,
            a1.imag * s, e1.imag * s, g1.imag * s,
            a2.imag * s, e2.imag * s, g2.imag * s)


@njit(cache=True)
def _first_order_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c):
    """∂Φ/∂k̃ to first order in c (9 values, row by row): B + c e3 f̄ᵀ + c f̄3 I
    + c ((k·Bk) I + 2 k (Bk)ᵀ); off by O(c² |k|² (|f̄|, EI |k|²))."""
    q0, q1, q2 = b0 * k0, b1 * k1, b2 * k2
    kq = c * (k0 * q0 + k1 * q1 + k2 * q2)
    return (b0 + c * f2 + kq + 2.0 * c * k0 * q0, 2.0 * c * k0 * q1, 2.0 * c * k0 * q2,
            2.0 * c * k1 * q0, b1 + c * f2 + kq + 2.0 * c * k1 * q1, 2.0 * c * k1 * q2,
            c * f0 + 2.0 * c * k2 * q0, c * f1 + 2.0 * c * k2 * q1,
            b2 + 2.0 * c * f2 + kq + 2.0 * c * k2 * q2)


@njit(cache=True)
def _spd_margin(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """The smallest pivot of the LDLᵀ of the symmetric part of a 3 × 3 matrix [its units]:
    > 0 exactly when that part is positive definite (Sylvester)."""
    s01, s02, s12 = 0.5 * (m01 + m10), 0.5 * (m02 + m20), 0.5 * (m12 + m21)
    p0 = m00
    if not p0 > 0.0:
        return p0 if p0 == p0 else -1.0
    p1 = m11 - s01 * s01 / p0
    if not p1 > 0.0:
        return p1 if p1 == p1 else -1.0
    t = s12 - s01 * s02 / p0
    p2 = m22 - s02 * s02 / p0 - t * t / p1
    if not p2 == p2:
        return -1.0
    return min(p0, p1, p2)


@njit(cache=True)
def _stable(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """Whether every eigenvalue of a 3 × 3 matrix has a positive real part (Routh–Hurwitz on
    its characteristic polynomial λ³ − t λ² + s λ − d: t, s, d > 0 and t s > d)."""
    t = m00 + m11 + m22
    s = (m00 * m11 - m01 * m10) + (m00 * m22 - m02 * m20) + (m11 * m22 - m12 * m21)
    d = (m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20)
         + m02 * (m10 * m21 - m11 * m20))
    return t > 0.0 and s > 0.0 and d > 0.0 and t * s > d


@njit(cache=True)
def _inverse3(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """(determinant, m⁻¹ row by row) of a 3 × 3 matrix, by cofactors."""
    c00 = m11 * m22 - m12 * m21
    c01 = m12 * m20 - m10 * m22
    c02 = m10 * m21 - m11 * m20
    det = m00 * c00 + m01 * c01 + m02 * c02
    r = 1.0 / det if det != 0.0 else 0.0
    return (det, c00 * r, (m02 * m21 - m01 * m22) * r, (m01 * m12 - m02 * m11) * r,
            c01 * r, (m00 * m22 - m02 * m20) * r, (m02 * m10 - m00 * m12) * r,
            c02 * r, (m01 * m20 - m00 * m21) * r, (m00 * m11 - m01 * m10) * r)


@njit(cache=True)
def solve_cell_law(kb, fb, b, c, kt, Kk, Kf, stable=False):
    """k̃ (``kt`` (3,)) [1/m] with Φ(k̃, f̄ = ``fb``) = B κ̄ (``kb``), and, if ``Kk`` has rows,
    K_κ = ∂k̃/∂κ̄ and K_f = ∂k̃/∂f̄ (3, 3) [1, 1/(N m)]. Returns False if the iteration did
    not converge (a cell past its buckling load) or, with ``stable``, if the root it found is
    not the stable one."""
    b0, b1, b2 = b[0], b[1], b[2]
    f0, f1, f2 = fb[0], fb[1], fb[2]
    t0, t1, t2 = b0 * kb[0], b1 * kb[1], b2 * kb[2]
    k0, k1, k2 = kb[0], kb[1], kb[2]
    # a chord iteration on Φ's Jacobian to first order in c at k̃ = κ̄,
    # B + c e3 f̄ᵀ + c f̄3 I + c ((k·Bk) I + 2 k (Bk)ᵀ), which needs no complex steps (off by
    # O(c² |k|² (|f̄|, EI |k|²)): about 3 digits a step for the rods here); where it contracts
    # slower than CHORD_RATE (near a cell's buckling load) Newton on the exact, complex-step
    # Jacobian takes over
    det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inverse3(
        *_first_order_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c))
    if det == 0.0 or not np.isfinite(det):
        return False
    converged = False
    newton = False
    last = np.inf
    for it in range(CELL_LAW_MAX_ITER):
        r0, r1, r2 = _phi(k0, k1, k2, f0, f1, f2, b0, b1, b2, c)
        if newton:
            det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inverse3(
                *_moment_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c))
            if det == 0.0 or not np.isfinite(det):
                return False
        r0, r1, r2 = r0 - t0, r1 - t1, r2 - t2
        d0 = i00 * r0 + i01 * r1 + i02 * r2
        d1 = i10 * r0 + i11 * r1 + i12 * r2
        d2 = i20 * r0 + i21 * r1 + i22 * r2
        k0, k1, k2 = k0 - d0, k1 - d1, k2 - d2
        size = max(abs(d0), abs(d1), abs(d2))
        if not size <= 1e300:
            return False
        newton = newton or size > CHORD_RATE * last
        last = size
        if size <= CELL_LAW_TOL * max(abs(k0), abs(k1), abs(k2)) or size == 0.0:
            converged = True
            break
    if not converged:
        return False
    kt[0], kt[1], kt[2] = k0, k1, k2
    # past its buckling load a cell's law can have other roots, where Φ_k is regular again but
    # has eigenvalues of negative real part (the cell bends against its moment): only the
    # stable root, the one continued from B at f̄ = 0, is the cell's. A positive definite
    # symmetric part of the first-order Φ_k with a margin settles it cheaply; else the exact
    # Φ_k's eigenvalues decide
    # (Newton's iterates may pass through such roots: it is its answer that is checked)
    if stable and not _spd_margin(*_first_order_jacobian(
            k0, k1, k2, f0, f1, f2, b0, b1, b2, c)) > SPD_SURE * min(b0, b1, b2):
        if not _stable(*_moment_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c)):
            return False
    if Kk.shape[0] == 0:
        return True
    det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inverse3(
        *_moment_jacobian(k0, k1, k2, f0, f1, f2, b0, b1, b2, c))
    if det == 0.0 or not np.isfinite(det):
        return False
    inv = ((i00, i01, i02), (i10, i11, i12), (i20, i21, i22))
    q = _phi(k0, k1, k2, 0.0, 0.0, 0.0, b0, b1, b2, c)
    for col in range(3):          # Φ is linear in f̄: its columns by differences, exactly
        p = _phi(k0, k1, k2, 1.0 if col == 0 else 0.0, 1.0 if col == 1 else 0.0,
                 1.0 if col == 2 else 0.0, b0, b1, b2, c)
        for i in range(3):
            Kf[i, col] = -(inv[i][0] * (p[0] - q[0]) + inv[i][1] * (p[1] - q[1])
                           + inv[i][2] * (p[2] - q[2]))
    for i in range(3):
        for a in range(3):
            Kk[i, a] = inv[i][a] * b[a]
    return True


@njit(cache=True)
def stiffnesses(par, out):
    """out (3,) = (EI1, EI2, GJ) [N m²]."""
    out[0] = par[P_EI1]
    out[1] = par[P_EI2]
    out[2] = par[P_GJ]


@njit(cache=True)
def _solve_cells(y, par, flags, out, Kk, Kf, jacobians, stable):
    """out (N, 3) = every cell's k̃ and, with ``jacobians``, Kk, Kf (N, 3, 3) its derivatives."""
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
        if jacobians:
            Kk[j, :, :] = 0.0
            Kf[j, :, :] = 0.0
            for i in range(3):
                Kk[j, i, i] = 1.0
        if not conjugate:
            continue
        if solve_cell_law(kb, fb, b, 0.25 * ds * ds, kt, Kk[j] if jacobians else none,
                          Kf[j] if jacobians else none, stable):
            out[j, 0:3] = kt
        else:
            ok = False
    return ok


@njit(cache=True)
def cell_strains(y, par, flags, out):
    """out (N, 3) = every cell's strain k̃ [1/m]: κ̄ for the box and geometric rows, the cell
    law's for the conjugate rows. Returns False if a cell law has no solution (out then holds
    κ̄ there). An ``out`` of six columns also gets the stretch and shear strain
    r̄_j = a3 + C f̄_j [1] in 3:6 (the special Cosserat rod's six strains; a3 where the rod
    neither stretches nor shears): kinematics.reconstruct reads the chords from it."""
    none = np.empty((0, 3, 3))
    ok = _solve_cells(y, par, flags, out, none, none, False, False)
    if out.shape[1] == 6:
        stretch_strains(y, par, flags, out)
    return ok


@njit(cache=True)
def stretch_strains(y, par, flags, out):
    """out[:, 3:6] = r̄_j = a3 + C f̄_j, C = diag(c_s, c_s, c_e) (layout.P_CS, P_CE), per cell."""
    on = flags[S_STRETCH] != 0
    for j in range(y.shape[0] - 1):
        for i in range(3):
            out[j, 3 + i] = 1.0 if i == 2 else 0.0
        if on:
            for i in range(3):
                c = par[P_CE] if i == 2 else par[P_CS]
                out[j, 3 + i] += c * 0.5 * (y[j, FRC + i] + y[j + 1, FRC + i])


@njit(cache=True)
def strain_columns(flags):
    """Columns of a cell-strain array for :func:`cell_strains`: 6 for a rod that stretches or
    shears (its chords depend on f), else 3."""
    return 6 if flags[S_STRETCH] else 3


@njit(cache=True)
def stable_cell_strains(y, par, flags, out):
    """:func:`cell_strains`, False also where a cell law's root is not the stable one (a cell
    past its buckling load): the test of a state that is to be accepted."""
    none = np.empty((0, 3, 3))
    return _solve_cells(y, par, flags, out, none, none, False, True)


@njit(cache=True)
def cell_strain_jacobians(y, par, flags, Kk, Kf):
    """Kk, Kf (N, 3, 3) = ∂k̃_j/∂κ̄_j [1] and ∂k̃_j/∂f̄_j [1/(N m)] of every cell (I and 0 for
    the box and geometric rows). Returns False if a cell law has no solution."""
    out = np.empty((y.shape[0] - 1, 3))
    return _solve_cells(y, par, flags, out, Kk, Kf, True, False)
