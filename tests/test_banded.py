"""Banded LU (rodfmu.core.banded) against numpy.linalg.solve on dense copies of the matrix.

The oracle is LAPACK's dense ``gesv`` through numpy, on the same matrix built
independently as a dense array; the band storage is written by this file, not
by the module. Tolerances come from the standard error bounds of Gaussian
elimination with partial pivoting: the normwise backward error
``‖Ax − b‖ / (‖A‖ ‖x‖ + ‖b‖)`` is a modest multiple of n·ε (ε = 2.2e-16, so
n·ε < 1e-13 for n ≤ 400), and the forward error is at most cond(A) times it.
"""
import numpy as np
import pytest

from rodfmu.core.banded import band_lu, band_solve, band_width
from rodfmu.core.discretization import KL, KU

NBLOCK = 12          # unknowns per node / rows per cell of the rod's Jacobian
NBC = 6              # end conditions per end
BACKWARD = 1e-12     # relative residual bound (see module docstring)


def to_band(A, kl, ku):
    """LAPACK-style band storage, transposed to C order: ab[j, kl + ku + i − j] = A[i, j]."""
    n = A.shape[0]
    ab = np.zeros((n, band_width(kl, ku)))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            ab[j, kl + ku + i - j] = A[i, j]
    return ab


def random_band(rng, n, kl, ku, density=1.0, diag_scale=1.0):
    """Dense n×n matrix, zero outside the band, random inside (a fraction ``density`` kept)."""
    A = np.zeros((n, n))
    for i in range(n):
        lo, hi = max(0, i - kl), min(n, i + ku + 1)
        A[i, lo:hi] = rng.normal(size=hi - lo) * (rng.random(hi - lo) < density)
    A[np.diag_indices(n)] *= diag_scale
    return A


def staircase(rng, ncell, density=0.6, diag_scale=1e-8):
    """The rod Jacobian's pattern: 6 rows on node 0, 12 rows per cell on its two nodes
    (24 columns), 6 rows on the last node; random entries, a tiny diagonal so that
    partial pivoting must interchange rows."""
    n = NBLOCK * (ncell + 1)
    A = np.zeros((n, n))
    A[:NBC, :NBLOCK] = rng.normal(size=(NBC, NBLOCK))
    for j in range(ncell):
        rows = slice(NBC + NBLOCK * j, NBC + NBLOCK * (j + 1))
        cols = slice(NBLOCK * j, NBLOCK * (j + 2))
        shape = (NBLOCK, 2 * NBLOCK)
        A[rows, cols] = rng.normal(size=shape) * (rng.random(shape) < density)
    A[n - NBC:, n - NBLOCK:] = rng.normal(size=(NBC, NBLOCK))
    A[np.diag_indices(n)] *= diag_scale
    return A


def factor_and_solve(A, b, kl, ku):
    ab = to_band(A, kl, ku)
    ipiv = np.empty(A.shape[0], dtype=np.int64)
    info = band_lu(ab, kl, ku, ipiv)
    x = b.copy()
    if info == 0:
        band_solve(ab, kl, ku, ipiv, x)
    return info, x, ipiv, ab


def backward_error(A, x, b):
    r = A @ x - b
    return np.linalg.norm(r, np.inf) / (np.linalg.norm(A, np.inf) * np.linalg.norm(x, np.inf)
                                        + np.linalg.norm(b, np.inf))


def assert_solves(A, b, kl, ku):
    info, x, ipiv, _ = factor_and_solve(A, b, kl, ku)
    assert info == 0
    x_ref = np.linalg.solve(A, b)
    assert backward_error(A, x, b) < BACKWARD
    forward = np.linalg.norm(x - x_ref, np.inf) / np.linalg.norm(x_ref, np.inf)
    assert forward < BACKWARD * np.linalg.cond(A, np.inf)
    return ipiv


@pytest.mark.parametrize("ncell", [4, 16, 30])
@pytest.mark.parametrize("density", [1.0, 0.6, 0.4])
def test_rod_pattern_with_forced_pivoting(ncell, density):
    rng = np.random.default_rng(1000 * ncell + int(100 * density))
    A = staircase(rng, ncell, density)
    n = A.shape[0]
    ipiv = assert_solves(A, rng.normal(size=n), KL, KU)
    assert np.count_nonzero(ipiv != np.arange(n)) > n // 4   # pivoting really happened


BANDS = [(17, 17), (1, 1), (3, 1), (1, 4), (6, 11)]


@pytest.mark.parametrize("kl,ku,diag_scale",
                         [(kl, ku, s) for kl, ku in BANDS for s in (1.0, 1e-10, 0.0)]
                         + [(0, 0, 1.0), (0, 3, 1.0)])     # no sub-diagonal: nothing to pivot with
def test_general_band(kl, ku, diag_scale):
    rng = np.random.default_rng(kl * 31 + ku + int(diag_scale * 7))
    n = 200
    A = random_band(rng, n, kl, ku, diag_scale=diag_scale)
    assert_solves(A, rng.normal(size=n), kl, ku)


@pytest.mark.parametrize("density", [0.3, 0.7])
def test_sparse_band_with_zero_diagonal(density):
    """Random zeros inside the band exercise the skipped work; a zero diagonal forces pivots."""
    rng = np.random.default_rng(int(density * 10))
    n, kl, ku = 400, 17, 17
    A = random_band(rng, n, kl, ku, density=density, diag_scale=0.0)
    A += np.diag(rng.normal(size=n - kl), -kl)   # keep it nonsingular whatever the pattern
    assert_solves(A, rng.normal(size=n), kl, ku)


def test_factors_reproduce_the_matrix():
    """P L U rebuilt from the stored factors equals A (LAPACK dgbtrf conventions)."""
    rng = np.random.default_rng(7)
    ncell = 6
    A = staircase(rng, ncell)
    n = A.shape[0]
    info, _, ipiv, ab = factor_and_solve(A, np.zeros(n), KL, KU)
    assert info == 0
    d = KL + KU
    U = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - d), j + 1):
            U[i, j] = ab[j, d + i - j]
    # apply the elimination steps to A one by one: M_k P_k ... M_0 P_0 A = U
    W = A.copy()
    for k in range(n):
        W[[k, ipiv[k]]] = W[[ipiv[k], k]]
        for i in range(1, min(KL, n - 1 - k) + 1):
            W[k + i] -= ab[k, d + i] * W[k]
    assert np.allclose(W, U, rtol=0, atol=1e-12 * np.abs(A).max())


def test_several_right_hand_sides_reuse_the_factors():
    rng = np.random.default_rng(3)
    A = staircase(rng, 10)
    n = A.shape[0]
    ab = to_band(A, KL, KU)
    ipiv = np.empty(n, dtype=np.int64)
    assert band_lu(ab, KL, KU, ipiv) == 0
    for _ in range(3):
        b = rng.normal(size=n)
        x = b.copy()
        band_solve(ab, KL, KU, ipiv, x)
        assert backward_error(A, x, b) < BACKWARD


def test_zero_column_is_reported():
    rng = np.random.default_rng(5)
    A = staircase(rng, 5)
    A[:, 40] = 0.0
    info, _, _, _ = factor_and_solve(A, np.ones(A.shape[0]), KL, KU)
    assert info == 41          # 1-based index of the column without a pivot


def test_nan_reaches_the_solution():
    """Skipping zero work must not hide a NaN: Newton's finiteness test relies on it."""
    rng = np.random.default_rng(11)
    A = staircase(rng, 5)
    A[30, 29] = np.nan
    info, x, _, _ = factor_and_solve(A, rng.normal(size=A.shape[0]), KL, KU)
    assert info != 0 or not np.all(np.isfinite(x))


def test_rod_jacobian_from_assemble():
    """The real thing: the Jacobian of a moving cantilever, solved by the band and by numpy."""
    from rodfmu import Fluid, Loads, Numerics, Perturbation, Scene, Simulation
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=4.0),
                            perturbation=Perturbation(amplitude=1.0, plane="out", duration=0.05),
                            numerics=Numerics(N=16, dt=1e-3))
    sim = Simulation(scene)
    for _ in range(20):
        sim.step()
    from rodfmu.core.discretization import assemble
    st, m = sim.stepper, sim.model
    coef, _ = st.prepare(sim.y, sim.yd, sim.t, 1e-3)     # history, kick, end values of a step
    n = st.res.shape[0]
    ab = np.empty((n, band_width(KL, KU)))
    res = np.empty(n)
    assemble(sim.y + 1e-3 * sim.yd, sim.y, sim.yd, st.hist, m.par, m.flags, st.fext_new,
             coef, m.bc_idx, m.bc_val, m.rowscale, m.varscale, res, ab, True)
    A = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - KU), min(n, j + KL + 1)):
            A[i, j] = ab[j, KL + KU + i - j]
    assert_solves(A, res, KL, KU)
