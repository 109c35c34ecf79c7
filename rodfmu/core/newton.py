"""Newton's method on one implicit step, inside numba (scipy's ``solve_bdf_system`` shape).

Two solvers of the same residual, with the same status codes and diagnostics:

:func:`newton_solve` (full Newton) re-assembles the exact Jacobian and factors it
(banded LU, O(N)) in every iteration. Converged when the largest scaled update
is below ``tol``, or when the scaled residual is below ``RESIDUAL_FLOOR · tol``
before an update: near a gauge mode (the indeterminate tension of a taut rod,
the neutral rotation of clamped–clamped equilibria) the Jacobian is nearly
singular and updates along that mode are round-off, not progress (likewise
updates that stop shrinking within ``STALL · tol``). Stops early when the
updates stop contracting (rate ≥ 1 from the third iteration on), so that the
caller can cut the step instead of iterating in vain.

:func:`simplified_newton_solve` (what the stepper uses) keeps one factorization
for as long as it contracts, inside a step and across steps (Hairer & Wanner,
*Solving ODEs II*, §IV.8, as in RADAU5): the iterations assemble only the
residual and solve with the kept factors. The factor's state travels in a small
array (``NS_*`` below) that its owner keeps with the factors ``ab``, ``ipiv``,
``ext`` and the point ``y_jac`` where that Jacobian was taken:

* contraction rate θ_k = ‖Δ_k‖/‖Δ_{k−1}‖ (from the third update on the geometric
  mean of the last two ratios, which damps the alternating ratios seen on the rod);
* converged when η_k ‖Δ_k‖ ≤ KAPPA · tol with η_k = θ_k/(1 − θ_k) (the estimated
  distance to the solution) **and** ‖Δ_k‖ ≤ tol, the test full Newton passes.
  The second condition is not redundant: the ratio of max-norms can miss a small,
  slowly contracting error component behind a fast one; it then bounds what is
  left by θ/(1 − θ) · tol for any true rate θ ≤ 1/2 (measured: without it the answer
  was off by up to 2.7 tol, with it by at most 0.15 tol, docs/performance.md);
* the first update of a fresh factor is a full Newton step and uses full Newton's
  test (‖Δ‖ ≤ tol); the first update of a kept factor uses the last rate of the
  previous step, η = max(θ/(1 − θ), 1e-16)^0.8 (RADAU5's ``FACCON``);
* a new Jacobian and factorization — at the predictor when taken at the start,
  else at the current iterate — when there is none, when the step's coefficients
  changed (a, c_hist, ρ∞ or the start rule: any change; c_rate = 1/(γ dt) by more
  than ``MAX_RATE_CHANGE``), when θ > ``THETA_REFACTOR``, when the iterations the
  current rate still needs exceed ``REFACTOR_ITERATIONS`` or the iteration limit,
  and at the next step when a rate above ``THETA_KEEP`` was seen;
* a kept factor whose iteration diverges (θ ≥ ``THETA_DIVERGE``) or produces NaN is
  dropped and the step restarts from the predictor with a fresh one; if the
  iteration fails with a factor taken at the predictor, the step is solved again
  from the predictor by :func:`newton_solve`, so a step never fails (or returns a
  worse answer) where full Newton would have succeeded.

The owner drops the factor after a rejected step (:func:`forget_factor`) and marks
it for a rebuild after a restore (:func:`restored_factor`): the factor is a
function of (``y_jac``, its coefficients) only — the Jacobian does not depend on
the loads F, the kick or the end values — so a snapshot that carries ``y_jac`` and
the state array replays bit for bit.
"""
import math

import numpy as np
from numba import njit

from .banded import band_lu, band_solve
from .dead_loads import dead_load_jacobian, dead_loads
from .discretization import KL, KU, NBC, assemble_keeping_strains
from .held import (B_KC, B_KF, B_KK, border_factor, border_solve, keep_multipliers,
                   restart_multipliers, support_residual)
from .layout import NVAR

RESIDUAL_FLOOR = 1e-3
STALL = 100.0
CONVERGED, MAX_ITERATIONS, DIVERGED, SINGULAR, NOT_FINITE = 0, 1, 2, 3, 4
STATUS_TEXT = {
    CONVERGED: "converged",
    MAX_ITERATIONS: "Newton did not converge within the iteration limit",
    DIVERGED: "Newton diverged (updates stopped contracting)",
    SINGULAR: "the Jacobian is singular",
    NOT_FINITE: "the solution became NaN or infinite",
}

# --- simplified Newton: the rules (module docstring) and why these values ------------------------
# KAPPA: the estimated error left, as a fraction of tol. 0.1 keeps every per-step answer
# within 0.15 tol of full Newton's on the benchmark and hard scenes (κ = 1 saved a few % and
# let differences of 5 tol build up over 100 steps).
KAPPA = 0.1
# A factor whose rate exceeded THETA_KEEP is not carried into the next step. One chord
# iteration (residual + solve) costs about 1/5 of a Jacobian + factorization at every N; the
# cost per step was flat for THETA_KEEP in [0.01, 0.1] (docs/performance.md).
THETA_KEEP = 0.03
# Inside a step: a fresh factor at the current iterate when θ > THETA_REFACTOR (each
# iteration would gain less than half a decade), or when the current rate still needs more
# than REFACTOR_ITERATIONS iterations (a factorization costs about 5, then ~2 are needed).
THETA_REFACTOR = 0.3
REFACTOR_ITERATIONS = 6.0
THETA_DIVERGE = 0.99          # RADAU5's bound: no contraction
MAX_RATE_CHANGE = 0.1         # relative change of c_rate = 1/(γ dt) a kept factor tolerates

# --- the state array of a kept factor ---------------------------------------------------------------
NS_FACTOR = 0          # 0: none; 1: ab, ipiv, ext hold the LU of J(y_jac); 2: rebuild it first
NS_COEF = 1            # 1 … 4: the coefficients (c_rate, c_hist, a_m, a_k) of that Jacobian
NS_THETA = 5           # last contraction rate measured (0 before any)
NS_FACTORIZATIONS = 6  # Jacobians assembled and factored, cumulative (a rebuild not counted)
NS_FALLBACKS = 7       # attempts finished by full Newton, cumulative
NEWTON_STATE_SIZE = 8


def newton_state() -> np.ndarray:
    """A fresh state array for :func:`simplified_newton_solve`: no factor yet."""
    return np.zeros(NEWTON_STATE_SIZE)


def forget_factor(state) -> None:
    """The kept factor must not be used again (a rejected step: the next is a new problem)."""
    state[NS_FACTOR] = 0.0


def restored_factor(state) -> None:
    """``state`` and ``y_jac`` were restored from a snapshot: rebuild the factor they describe
    before its next use (the factors in ``ab`` belong to another history)."""
    if state[NS_FACTOR] != 0.0:
        state[NS_FACTOR] = 2.0


@njit(cache=True)
def _residual(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val, rowscale, varscale,
              res, ab, want_jacobian, sup, dead):
    """The step's rows at ``y`` and the far support's (with their Jacobian and border if
    asked); returns the largest scaled residual. The support rows read the cell strains that
    the assembly of the conjugate rows has just solved for at this ``y``: the two calls belong
    together, here only. The dead loads (``dead``, core/dead_loads.py) are rebuilt from
    ``y`` first: they are part of ``fext`` and of the end values."""
    if not dead_loads(y, y_n, par, flags, dead, fext, bc_idx, bc_val, True):
        return np.inf
    assemble_keeping_strains(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                             rowscale, varscale, res, ab, want_jacobian, sup[B_KC], sup[B_KK],
                             sup[B_KF])
    if want_jacobian:
        dead_load_jacobian(dead, coef, bc_idx, rowscale, varscale, ab, KL, KU, NBC)
    return support_residual(y, y_n, par, flags, coef, sup, res, want_jacobian, True)


@njit(cache=True)
def newton_solve(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                 rowscale, varscale, tol, max_iter, ab, ipiv, res, out, sup, dead):
    """Solve the step's residual for ``y`` (N+1, 12) in place, starting from its content.

    ``sup``: the far support held in the step (:func:`rodfmu.core.held.support_block`; an
    empty block holds nothing); ``dead``: the dead loads
    (:func:`rodfmu.core.dead_loads.dead_block`; rebuilt into ``fext`` and ``bc_val`` at every
    residual, skipped when off). ``out`` (3,) receives (iterations, last scaled update, last
    scaled residual). Returns a status code (CONVERGED, ...).
    """
    nnode = y.shape[0]
    prev = np.inf
    for it in range(1, max_iter + 1):
        rnorm = _residual(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                          rowscale, varscale, res, ab, True, sup, dead)
        out[0] = it
        out[2] = rnorm
        if not math.isfinite(rnorm):
            return NOT_FINITE
        if rnorm <= RESIDUAL_FLOOR * tol:
            out[1] = 0.0
            return CONVERGED
        if band_lu(ab, KL, KU, ipiv) != 0 or not border_factor(ab, ipiv, None, sup):
            return SINGULAR
        band_solve(ab, KL, KU, ipiv, res)
        border_solve(res, sup)
        dnorm = 0.0
        for k in range(nnode):
            for c in range(NVAR):
                d = res[NVAR * k + c]
                y[k, c] -= d
                dnorm = max(dnorm, abs(d) / varscale[c])
        out[1] = dnorm
        if not math.isfinite(dnorm):
            return NOT_FINITE
        if dnorm <= tol:
            return CONVERGED
        if it >= 3 and dnorm >= prev:
            # updates that stall within STALL·tol are round-off of an ill-conditioned system
            return CONVERGED if dnorm <= STALL * tol else DIVERGED
        prev = dnorm
    return MAX_ITERATIONS


@njit(cache=True)
def _apply_update(y, res, varscale):
    """y −= res (as (N+1, 12)); returns the largest scaled update."""
    dnorm = 0.0
    for k in range(y.shape[0]):
        for c in range(NVAR):
            d = res[NVAR * k + c]
            y[k, c] -= d
            dnorm = max(dnorm, abs(d) / varscale[c])
    return dnorm


@njit(cache=True)
def _factor_fits(coef, state):
    """Whether the kept factor was made with coefficients close enough to ``coef``."""
    if state[NS_FACTOR] != 1.0:
        return False
    for i in range(1, 4):
        if coef[i] != state[NS_COEF + i]:
            return False
    return abs(state[NS_COEF] / coef[0] - 1.0) <= MAX_RATE_CHANGE


@njit(cache=True)
def _chord(y, y0, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val, rowscale,
           varscale, tol, max_iter, ab, ipiv, ext, res, out, state, y_jac, sup, dead):
    """The simplified iteration from ``y`` = ``y0``. Returns True when converged; False
    when it failed with a factor taken at ``y0`` (then full Newton is the judge)."""
    need = not _factor_fits(coef, state)
    theta_prior = state[NS_THETA]
    fresh = False            # the factor in use was made in this call,
    from_start = False       # ... at y0
    at_start = True          # y is y0
    n_upd = 0                # updates with the factor in use
    prev = np.inf
    ratio_prev = 0.0
    theta = -1.0             # the last rate measured in this call (−1: none)
    theta_max = 0.0          # the largest rate of the factor in use
    it = 0
    converged = False
    while it < max_iter:
        it += 1
        rnorm = _residual(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                          rowscale, varscale, res, ab, need, sup, dead)
        out[0] = it
        out[2] = rnorm
        if not math.isfinite(rnorm):
            if at_start:
                return False
            y[:, :] = y0                     # a kept factor led astray: start again, fresh
            restart_multipliers(sup)
            at_start = True
            need = True
            continue
        if rnorm <= RESIDUAL_FLOOR * tol:
            out[1] = 0.0
            converged = True
            if need:                         # ab and the border now hold an unfactored
                state[NS_FACTOR] = 0.0       # Jacobian: no factor to keep
            break
        if need:                             # assemble wrote the Jacobian at y into ab
            y_jac[:, :] = y
            state[NS_COEF:NS_COEF + 4] = coef
            state[NS_FACTORIZATIONS] += 1.0
            if band_lu(ab, KL, KU, ipiv, ext) != 0 or not border_factor(ab, ipiv, ext, sup):
                state[NS_FACTOR] = 0.0
                return False
            state[NS_FACTOR] = 1.0
            need = False
            fresh = True
            from_start = at_start
            n_upd = 0
            prev = np.inf
            theta_max = 0.0
        band_solve(ab, KL, KU, ipiv, res, ext)
        border_solve(res, sup)
        dnorm = _apply_update(y, res, varscale)
        at_start = False
        out[1] = dnorm
        n_upd += 1
        if not math.isfinite(dnorm):
            if fresh and from_start:
                return False
            y[:, :] = y0
            restart_multipliers(sup)
            at_start = True
            need = True
            continue
        if n_upd == 1:
            if fresh:
                if dnorm <= tol:             # a full Newton step: full Newton's test
                    converged = True
                    break
            else:
                tp = max(theta_prior, 0.0)
                eta = max(tp / (1.0 - tp), 1e-16) ** 0.8
                if dnorm <= tol and eta * dnorm <= KAPPA * tol:
                    converged = True
                    break
        else:
            ratio = dnorm / prev
            if ratio >= 1.0 and dnorm <= STALL * tol:
                converged = True             # round-off of an ill-conditioned system
                break
            theta = ratio if n_upd == 2 else math.sqrt(ratio * ratio_prev)
            ratio_prev = ratio
            if theta >= THETA_DIVERGE:
                if fresh and from_start:
                    return False
                y[:, :] = y0                 # a kept factor that does not fit: start again
                restart_multipliers(sup)
                at_start = True
                need = True
                continue
            theta_max = max(theta_max, theta)
            if theta / (1.0 - theta) * dnorm <= KAPPA * tol and dnorm <= tol:
                converged = True
                break
            if theta > THETA_REFACTOR:
                need = True
            elif theta > 0.0:
                left = math.log(KAPPA * tol * (1.0 - theta) / (theta * dnorm)) / math.log(theta)
                if left > REFACTOR_ITERATIONS or it + left > max_iter:
                    need = True
        prev = dnorm
    if not converged:
        return False
    if theta >= 0.0:
        state[NS_THETA] = theta
    if theta_max > THETA_KEEP:
        state[NS_FACTOR] = 0.0               # contracted slowly: a fresh one next step
    return True


@njit(cache=True)
def simplified_newton_solve(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                            rowscale, varscale, tol, max_iter, ab, ipiv, ext, res, out,
                            state, y_jac, sup, dead):
    """Solve the step's residual for ``y`` (N+1, 12) in place from its content (the
    predictor), reusing the factor that ``state`` describes (module docstring).

    Arguments as :func:`newton_solve`, plus ``ext`` (12(N+1), 2) int64, the factors' loop
    extents (banded.py); ``state`` (NEWTON_STATE_SIZE,), see ``NS_*``; ``y_jac`` (N+1, 12)
    where the kept Jacobian was assembled; ``sup`` as :func:`newton_solve` (its G, Z and
    capacitance belong to the kept factor). ``ab``, ``ipiv``, ``ext``, ``state``, the
    block's border and ``y_jac`` belong together and must not be written by anybody else between calls.
    ``out`` (3,): (iterations of both phases, last scaled update, last scaled residual).
    Returns a status code (CONVERGED, ...); on failure the factor is dropped.
    """
    if state[NS_FACTOR] == 2.0:              # the factor a restored snapshot describes
        cj = state[NS_COEF:NS_COEF + 4].copy()
        _residual(y_jac, y_n, yd_n, hist, par, flags, fext, cj, bc_idx, bc_val, rowscale,
                  varscale, res, ab, True, sup, dead)
        ok = band_lu(ab, KL, KU, ipiv, ext) == 0 and border_factor(ab, ipiv, ext, sup)
        state[NS_FACTOR] = 1.0 if ok else 0.0
    y0 = y.copy()
    keep_multipliers(sup)
    if _chord(y, y0, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val, rowscale,
              varscale, tol, max_iter, ab, ipiv, ext, res, out, state, y_jac, sup, dead):
        return CONVERGED
    spent = out[0]
    y[:, :] = y0
    restart_multipliers(sup)
    state[NS_FACTOR] = 0.0
    state[NS_FALLBACKS] += 1.0
    status = newton_solve(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val,
                          rowscale, varscale, tol, max_iter, ab, ipiv, res, out, sup, dead)
    state[NS_FACTORIZATIONS] += out[0]
    out[0] += spent
    return status
