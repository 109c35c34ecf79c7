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

A simplified Newton iteration solves many right-hand sides with one set of
factors, so the solve is worth trimming too: given an ``ext`` array (n, 2),
:func:`band_lu` also records each column's *extents* (how many multipliers
below the pivot reach its last nonzero one; how many rows of U above the
diagonal start at its first possibly nonzero one), and :func:`band_solve` with
that array loops only over them (about half of the band at N = 64,
docs/performance.md). The skipped entries are exact zeros, so the solution is
bitwise that of the full-band loops for finite data.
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
def band_lu(ab, kl, ku, ipiv, ext=None):
    """Factor A = P L U in place. Returns 0, or k + 1 if the pivot of column k is zero.

    ``ab`` (n, 2·kl + ku + 1) in the storage of the module docstring; on exit
    it holds U (diagonals ``0 … kl + ku``) and the multipliers of L (below),
    ``ipiv`` (n,) the row interchanges: row k was swapped with row ``ipiv[k]``
    before column k was eliminated (LAPACK's convention, 0-based). With
    ``ext`` (n, 2) int64, also the extents for :func:`band_solve`: ``ext[k, 0]``
    multipliers of column k up to its last nonzero one, ``ext[k, 1]`` rows of U
    above the diagonal of column k from the first row whose U part reaches
    column k (valid only when 0 is returned).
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
    if ext is not None:
        _extents(ab, kl, ku, rowend, ext)
    return 0


@njit(cache=True)
def _extents(ab, kl, ku, rowend, ext):
    """The solve's loop extents of factors (see band_lu); ``rowend`` the final last nonzero
    column of every row of U. Kept out of the elimination loop, whose speed it would cost."""
    n = ab.shape[0]
    d = kl + ku
    for k in range(n):
        colk = ab[k]
        m = min(kl, n - 1 - k)
        while m > 0 and colk[d + m] == 0.0:
            m -= 1
        ext[k, 0] = m
    # the first U row reaching column c is the first row k whose rowend ≥ c: a running
    # maximum of rowend (an interior zero of that row is then looped over, harmlessly)
    ext[0, 1] = 0
    reach = 0
    for k in range(n):
        while reach < rowend[k]:
            reach += 1
            ext[reach, 1] = reach - k


@njit(cache=True)
def band_solve(ab, kl, ku, ipiv, b, ext=None):
    """Solve A x = b in place with the factors of :func:`band_lu`; ``b`` (n,). With the
    ``ext`` that band_lu filled, only the columns' nonzero extents are looped over."""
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
            m = min(kl, n - 1 - k) if ext is None else ext[k, 0]
            for i in range(1, m + 1):
                ui = uint64(i)
                b[uk + ui] -= colk[ud + ui] * bk
    for k in range(n - 1, -1, -1):         # U, column by column from the last
        colk = ab[k]
        bk = b[k] / colk[d]
        b[k] = bk
        if bk != 0.0:
            m = min(d, k) if ext is None else ext[k, 1]
            top = uint64(k - m)
            off = uint64(d - m)
            for i in range(m):
                ui = uint64(i)
                b[top + ui] -= colk[off + ui] * bk
