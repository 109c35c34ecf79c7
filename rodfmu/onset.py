"""Onset of flapping by static continuation in the follower force F (paper Fig. 3a).

The planar base state is followed in F by natural-parameter continuation (a
pseudo-arclength corrector is not needed because the branch is only followed
up to its first loss of stability; where it ends in a fold, the polish fails
and that is reported as such): at
each F the previous equilibrium is the starting point of the same static
polish that makes base states (long ρ∞ = 0 implicit steps, which converge to
unstable equilibria too), and the dynamics linearised there,
``(A + λ B) x = 0``, give the eigenvalues λ of the in-plane half of the
problem (the paper's onset is for planar disturbances; in- and out-of-plane
decouple exactly at a planar state, and the out-of-plane leading eigenvalue
is reported too). The follower force is not
conservative, so λ are complex in general: the static state is lost at a
**Hopf** point when a complex pair crosses Re λ = 0 (flapping is born, at the
frequency Im λ), and at a **fold** (divergence) when a real λ crosses zero,
or when the static branch ends and the polish fails.

Morison drag has a zero Jacobian at rest, so it does not damp the
linearisation: the onset computed here is that of the undamped rod, as it
must be for quadratic drag (an infinitesimal oscillation feels no drag). The
other method, bisection with the time stepper on whether a kick grows, is in
``rodfmu.analysis.bisect_onset``; the two must agree.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .base_state import far_support, linearized_eigenvalues, planar_equilibrium, polish as _polish
from .scene import Rod
from .simulation import SolverError

NEUTRAL_LAMBDA = 0.7      # |λ| T below this: the neutral rotation about e3 (base_state.NEUTRAL_OMEGA2)
EIG_PRECISION = 1e-8      # relative accuracy of a dense generalized eigenvalue (scipy's ggev)
GROWTH_TOL = 1e-6         # Re λ T above this counts as growth
JUMP = 0.2                # largest accepted |κ − κ_predicted| per step, relative to max |κ| + 1/L
TRACK_TOL = 1e-10          # static residual of each continuation point (base states: 1e-12)
MIN_STEP = 1e-6           # smallest continuation step, relative to max(1, |F|)


@dataclass(frozen=True)
class BranchPoint:
    """One planar static equilibrium on the branch: F [N/m], the leading in-plane eigenvalue
    λ [1/s] (largest real part), the slowest in-plane one (smallest |λ|: it goes to 0 at a
    fold), the leading out-of-plane one (neutral rotation excluded), the static residual."""
    F: float
    leading: complex
    slowest: complex
    leading_out_of_plane: complex
    residual: float
    eigenvalues: np.ndarray = field(repr=False)
    state: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class Onset:
    """F_cr [N/m], kind 'hopf' or 'fold', omega [rad/s] = Im λ at onset, and the branch computed."""
    F_cr: float
    kind: str
    omega: float
    branch: list


def branch_point(ends: str, rod: Rod, y: np.ndarray, F: float) -> BranchPoint:
    """Polish ``y`` to the equilibrium at follower force F and analyse its stability."""
    N = y.shape[0] - 1
    y, residual = _polish(ends, rod, N, y, F=F)
    return _analyse(ends, rod, y, F, residual)


def _credible_growth(lam):
    """Re λ less what the dense eigensolver cannot resolve (EIG_PRECISION · |λ|): a grid-scale
    mode at |λ| T ~ 1e4 with Re λ T ~ 1e-5 is round-off, not flutter."""
    return lam.real - EIG_PRECISION * np.abs(lam)


def _analyse(ends, rod, y, F, residual):
    lam, _ = linearized_eigenvalues(ends, rod, y, F=F, family="planar")
    out, _ = linearized_eigenvalues(ends, rod, y, F=F, family="out_of_plane")
    out = out[np.abs(out) * rod.time_scale > NEUTRAL_LAMBDA]
    return BranchPoint(F=float(F), leading=complex(lam[np.argmax(_credible_growth(lam))]),
                       slowest=complex(lam[np.argmin(np.where(np.abs(lam) * rod.time_scale > 1e-6,
                                                              np.abs(lam), np.inf))]),
                       leading_out_of_plane=complex(out[np.argmax(_credible_growth(out))]),
                       residual=residual, eigenvalues=lam, state=y)


class BranchLost(RuntimeError):
    """The continuation could not stay on the branch: it ends (a fold) or turns back."""


def _track(ends, rod, history, F_to, support=None):
    """Continue from the last equilibrium of ``history`` [(F, y), ...] to F_to with step control.

    Each step starts the polish from a secant predictor and is accepted only if the
    equilibrium found is within JUMP of the prediction (so the long implicit steps
    cannot hop to another equilibrium); otherwise the step in F is halved.
    """
    N = history[-1][1].shape[0] - 1
    F0, y0 = history[-1]
    dF = F_to - F0
    while F0 != F_to:
        F1 = F0 + dF if abs(F_to - F0) > abs(dF) else F_to
        if len(history) > 1:
            Fp, yp = history[-2]
            guess = y0 + (y0 - yp) * ((F1 - F0) / (F0 - Fp))
        else:
            guess = y0
        try:
            y1, res = _polish(ends, rod, N, guess, F=F1, support=support, tol=TRACK_TOL)
            scale = np.abs(y0[:, :3]).max() + 1.0 / rod.L
            ok = res < 100.0 * TRACK_TOL and np.abs(y1[:, :3] - guess[:, :3]).max() < JUMP * scale
        except SolverError:
            ok = False
        if not ok:
            dF *= 0.5
            if abs(dF) < MIN_STEP * max(1.0, abs(F_to)):
                raise BranchLost(f"the static branch ends near F = {F0:.6g} N/m")
            continue
        history.append((F1, y1))
        F0, y0 = F1, y1
        dF *= 1.5
    return history[-1][1], res


def follower_branch(ends: str, slack: float, F_values: Sequence[float], rod: Rod = Rod(),
                    N: int = 32) -> list:
    """Equilibria and leading eigenvalues at F_values (increasing) from the planar base state
    (CF: the straight cantilever). Stops early, with what it has, where the branch ends."""
    if ends == "CF":
        y = np.zeros((N + 1, 12))
    else:
        y, _ = planar_equilibrium(ends, slack, rod, N)
    # the predictor's guesses are off the supports: every polish holds the base state's own
    support = None if ends == "CF" else far_support(rod, slack)
    history = [(0.0, y)]
    points = []
    for F in F_values:
        try:
            y, res = _track(ends, rod, history, float(F), support) if F != history[-1][0] else (
                y, _polish(ends, rod, N, y, F=F, support=support)[1])
        except BranchLost:
            break
        points.append(_analyse(ends, rod, y, F, res))
    return points


def _grows(p: BranchPoint, rod: Rod) -> bool:
    return _credible_growth(np.array([p.leading]))[0] * rod.time_scale > GROWTH_TOL


def flapping_onset(ends: str, slack: float, rod: Rod = Rod(), N: int = 32, F_max: float = 40.0,
                   n_scan: int = 20, rtol: float = 1e-3) -> Onset:
    """Smallest F [N/m] at which the planar static state loses stability, and how.

    A scan of ``n_scan`` steps up to ``F_max`` brackets the first growth (or the end of
    the branch); bisection, each point continued from the last stable one, narrows it to
    ``rtol``.
    """
    scan = np.linspace(0.0, F_max, n_scan + 1)
    branch = follower_branch(ends, slack, scan, rod, N)
    stable = [p for p in branch if not _grows(p, rod)]
    lost = [p for p in branch if _grows(p, rod)]
    if not lost and len(branch) == len(scan):
        raise ValueError(f"no loss of stability of the {ends} static state up to F_max = {F_max} N/m "
                         f"(slack {slack}); try a larger F_max")
    lo = stable[-1] if stable else branch[0]
    hi_F = lost[0].F if lost else scan[len(branch)]
    kind_from = lost[0] if lost else None
    history = [(lo.F, lo.state)]
    support = None if ends == "CF" else far_support(rod, slack)
    while hi_F - lo.F > rtol * hi_F:
        mid = 0.5 * (lo.F + hi_F)
        try:
            y, res = _track(ends, rod, list(history), mid, support)
        except BranchLost:
            hi_F, kind_from = mid, None
            continue
        p = _analyse(ends, rod, y, mid, res)
        branch.append(p)
        if _grows(p, rod):
            hi_F, kind_from = mid, p
        else:
            lo = p
            history.append((p.F, p.state))
    branch = sorted(branch, key=lambda b: b.F)
    if kind_from is None:                    # the static branch ended: a fold
        return Onset(F_cr=hi_F, kind="fold", omega=0.0, branch=branch)
    omega = abs(kind_from.leading.imag)
    kind = "hopf" if omega * rod.time_scale > NEUTRAL_LAMBDA else "fold"
    return Onset(F_cr=0.5 * (lo.F + hi_F), kind=kind, omega=omega, branch=branch)
