"""Banded LU with partial pivoting, in place, O(n·kl·(kl+ku)).

Storage follows LAPACK's ``dgbtrf`` transposed to C order, so that a matrix
column is contiguous: ``ab[j, kl + ku + i − j] = A[i, j]`` for
``max(0, j − ku) ≤ i ≤ min(n − 1, j + kl)``. ``ab`` has ``2·kl + ku + 1``
columns: the first ``kl`` hold the fill-in that row interchanges create.
"""
from numba import njit


def band_width(kl, ku):
    """Number of stored diagonals for ``kl`` sub- and ``ku`` super-diagonals."""
    return 2 * kl + ku + 1


@njit(cache=True)
def band_add(ab, kl, ku, i, j, value):
    """A[i, j] += value."""
    ab[j, kl + ku + i - j] += value


@njit(cache=True)
def band_lu(ab, kl, ku, ipiv):
    """Factor A = P L U in place. Returns 0, or k + 1 if the pivot of column k is zero."""
    n = ab.shape[0]
    d = kl + ku
    ju = 0
    for k in range(n):
        km = min(kl, n - 1 - k)
        p = 0
        big = abs(ab[k, d])
        for i in range(1, km + 1):
            a = abs(ab[k, d + i])
            if a > big:
                big = a
                p = i
        ipiv[k] = k + p
        if big == 0.0:
            return k + 1
        ju = max(ju, min(n - 1, k + ku + p))
        if p != 0:
            for c in range(k, ju + 1):
                t = ab[c, d + k - c]
                ab[c, d + k - c] = ab[c, d + k + p - c]
                ab[c, d + k + p - c] = t
        inv = 1.0 / ab[k, d]
        for i in range(1, km + 1):
            ab[k, d + i] *= inv
        for c in range(k + 1, ju + 1):
            akc = ab[c, d + k - c]
            if akc != 0.0:
                base = d + k - c
                for i in range(1, km + 1):
                    ab[c, base + i] -= ab[k, d + i] * akc
    return 0


@njit(cache=True)
def band_solve(ab, kl, ku, ipiv, b):
    """Solve A x = b in place with the factors of :func:`band_lu`."""
    n = ab.shape[0]
    d = kl + ku
    for k in range(n):
        p = ipiv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
        bk = b[k]
        if bk != 0.0:
            for i in range(1, min(kl, n - 1 - k) + 1):
                b[k + i] -= ab[k, d + i] * bk
    for k in range(n - 1, -1, -1):
        b[k] /= ab[k, d]
        bk = b[k]
        if bk != 0.0:
            for i in range(1, min(d, k) + 1):
                b[k - i] -= ab[k, d - i] * bk
