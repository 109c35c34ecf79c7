"""Banded LU with partial pivoting, in place, O(n·kl·(kl+ku)) at worst.

Storage follows LAPACK's ``dgbtrf`` transposed to C order, so that a matrix
column is contiguous: ``ab[j, kl + ku + i − j] = A[i, j]`` for
``max(0, j − ku) ≤ i ≤ min(n − 1, j + kl)``. ``ab`` has ``2·kl + ku + 1``
columns: the first ``kl`` hold the fill-in that row interchanges create and
must be zero on entry (``assemble`` clears the whole array).

The rod's Jacobian has ``kl = ku = 17`` but is much sparser than its band: a
cell's twelve rows touch only the 24 columns of its two nodes, and about half
of the stored band stays zero through the elimination (docs/performance.md).
:func:`band_lu` therefore does only the work that the nonzeros need, with the
same pivots and the same arithmetic, operation for operation, as the textbook
band algorithm (LAPACK ``dgbtf2``):

* the true last nonzero column of every row is tracked (``rowend``; LAPACK's
  ``ju`` is only an upper bound, ``k + ku + p``), so row interchanges and
  updates stop where the pivot row ends;
* the nonzero multipliers of a column are gathered into a short list, and a
  column whose pivot-row entry is zero is skipped;
* offsets are unsigned, which spares numba's negative-index wraparound test in
  the inner loops (of :func:`band_solve` too).

Skipped operations are exactly those that would add ``0 · x``; NaN and inf in
the matrix still reach the factors (a NaN multiplier is nonzero, a NaN pivot
row entry is nonzero), so nothing is hidden from the caller's finiteness test.
"""
import numpy as np
from numba import njit, uint64


def band_width(kl, ku):
    """Number of stored diagonals for ``kl`` sub- and ``ku`` super-diagonals."""
    return 2 * kl + ku + 1


@njit(cache=True)
def band_add(ab, kl, ku, i, j, value):
    """A[i, j] += value."""
    ab[j, kl + ku + i - j] += value


@njit(cache=True)
def _row_end(ab, kl, ku, i):
    """Last column with a nonzero in row ``i`` of the unfactored band (its first if none)."""
    n = ab.shape[0]
    d = kl + ku
    c = min(n - 1, i + ku)
    lo = max(0, i - kl)
    while c > lo and ab[c, uint64(d + i - c)] == 0.0:
        c -= 1
    return c


@njit(cache=True)
def band_lu(ab, kl, ku, ipiv):
    """Factor A = P L U in place. Returns 0, or k + 1 if the pivot of column k is zero.

    ``ab`` (n, 2·kl + ku + 1) in the storage of the module docstring; on exit
    it holds U (diagonals ``0 … kl + ku``) and the multipliers of L (below),
    ``ipiv`` (n,) the row interchanges: row k was swapped with row ``ipiv[k]``
    before column k was eliminated (LAPACK's convention, 0-based).
    """
    n = ab.shape[0]
    d = kl + ku
    rowend = np.empty(n, dtype=np.int64)   # last nonzero column of each row, kept exact
    known = -1                             # rows 0 … known have their rowend
    ridx = np.empty(max(kl, 1), dtype=np.uint64)
    lval = np.empty(max(kl, 1))
    for k in range(n):
        colk = ab[k]
        km = min(kl, n - 1 - k)
        # rows enter the active window untouched, so their extent is read off the input
        while known < k + km:
            known += 1
            rowend[known] = _row_end(ab, kl, ku, known)
        below = colk[d + 1:d + 1 + km]
        p = 0
        big = abs(colk[d])
        for i in range(km):
            a = abs(below[i])
            if a > big:
                big = a
                p = i + 1
        ipiv[k] = k + p
        if big == 0.0:
            return k + 1
        if p != 0:
            ek, ep = rowend[k], rowend[k + p]
            rowend[k], rowend[k + p] = ep, ek
            up = uint64(p)
            for c in range(k, max(ek, ep) + 1):
                colc = ab[c]
                o = uint64(d + k - c)
                t = colc[o]
                colc[o] = colc[o + up]
                colc[o + up] = t
        inv = 1.0 / colk[d]
        m = 0
        for i in range(km):
            v = below[i]
            if v != 0.0:
                v *= inv
                below[i] = v
                ridx[m] = uint64(i + 1)
                lval[m] = v
                m += 1
        if m == 0:
            continue
        ju = rowend[k]
        for t in range(m):
            r = k + np.int64(ridx[t])
            if rowend[r] < ju:
                rowend[r] = ju                # fill: row r now reaches as far as the pivot row
        for c in range(k + 1, ju + 1):
            colc = ab[c]
            o = uint64(d + k - c)
            akc = colc[o]
            if akc != 0.0:
                for t in range(m):
                    colc[o + ridx[t]] -= lval[t] * akc
    return 0


@njit(cache=True)
def band_solve(ab, kl, ku, ipiv, b):
    """Solve A x = b in place with the factors of :func:`band_lu`; ``b`` (n,)."""
    n = ab.shape[0]
    d = kl + ku
    ud = uint64(d)
    for k in range(n):                     # L: interchanges and multipliers, in order
        p = ipiv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
        bk = b[k]
        if bk != 0.0:
            colk = ab[k]
            uk = uint64(k)
            for i in range(1, min(kl, n - 1 - k) + 1):
                ui = uint64(i)
                b[uk + ui] -= colk[ud + ui] * bk
    for k in range(n - 1, -1, -1):         # U, column by column from the last
        colk = ab[k]
        bk = b[k] / colk[d]
        b[k] = bk
        if bk != 0.0:
            m = min(d, k)
            top = uint64(k - m)
            off = uint64(d - m)
            for i in range(m):
                ui = uint64(i)
                b[top + ui] -= colk[off + ui] * bk
