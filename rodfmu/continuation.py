"""Pseudo-arclength continuation of the solutions of G(z, p) = 0 in a parameter p.

Generic: G is any smooth map R^n × R → R^n with a dense Jacobian [∂G/∂z | ∂G/∂p]. The
branch is followed by Keller's pseudo-arclength method: from a point w = (z, p) with unit
tangent t (the null vector of the Jacobian, oriented along the branch), the predictor
w + ds t is corrected by Newton on the bordered system

    G(z, p) = 0,        t · (w − w_pred) = 0,

whose Jacobian [[G_z, G_p], [t]] stays regular at simple folds, where G_z alone is singular:
the branch is passed through its folds and comes back on the other side. Every quantity is
measured in the scaled variables w / scale, so that unknowns of different units count alike
in the arclength.

A sign change of an event function between two consecutive points (and, always, of the
p-component of the tangent: a fold) is located by secant iteration (Illinois) on the
arclength from the first point, each trial point corrected onto the branch.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from scipy.sparse.linalg import LinearOperator

EASY_NEWTON = 3          # corrections done in at most this many iterations let the step grow
GROW = 1.3               # step growth after an easy correction
MAX_TURN = 0.8           # least cos(angle) between consecutive tangents: more is a jump, not a step
EVENT_ITERATIONS = 40    # secant iterations to locate an event
EVENT_RTOL = 1e-10       # ... until |fn| ≤ EVENT_RTOL · max |fn| at the bracket, or
EVENT_STOL = 1e-9        # ... the bracket in arclength is below EVENT_STOL · ds
PLANE_TOL = 1e-12        # |t · (w − w_target)| of a converged pseudo-arclength correction
KRYLOV_RTOL = 1e-7       # a matrix-free problem's GMRES: relative residual of each solve (the
                         # orbits' products are accurate to ~1e-8)
KRYLOV_MAX = 400         # ... and its iterations (no restart)


@dataclass
class ContinuationPoint:
    """One solution on the branch: unknowns z (n,), parameter p, unit tangent (n + 1,) in the
    scaled (z, p) space, and what the monitor returned there."""
    z: np.ndarray
    p: float
    tangent: np.ndarray
    data: dict = field(default_factory=dict)


@dataclass
class Branch:
    """The points in order along the branch, the events located between them (fold and named
    ones: kind, p, z, index of the point before, data) and why the continuation stopped."""
    points: list
    events: list
    stopped: str

    def p(self) -> np.ndarray:
        """Parameters of the points."""
        return np.array([pt.p for pt in self.points])

    def values(self, key) -> np.ndarray:
        """data[key] of every point."""
        return np.array([pt.data[key] for pt in self.points])


class _Problem:
    """G and its Jacobian in the scaled variables w = (z, p) / scale."""

    def __init__(self, residual, jacobian, scale, tol, max_newton):
        self.residual, self.jacobian = residual, jacobian
        self.scale, self.tol, self.max_newton = scale, tol, max_newton

    def split(self, w):
        x = w * self.scale
        return x[:-1], float(x[-1])

    def jac(self, w):
        z, p = self.split(w)
        J = self.jacobian(z, p)
        if isinstance(J, LinearOperator):
            return _ScaledOperator(J, self.scale)
        return np.asarray(J, float) * self.scale[None, :]

    def tangent(self, w, previous=None, direction=1):
        """Unit null vector of the scaled Jacobian, oriented like ``previous`` (or with the
        sign of ``direction`` in its p-component)."""
        J = self.jac(w)
        if isinstance(J, _ScaledOperator):
            # matrix-free: the bordered solve with the previous tangent, or at the start with
            # the p direction (a start at a fold is not supported)
            row = previous if previous is not None else np.eye(J.shape[1])[-1]
            try:
                t = J.bordered_solve(row, np.r_[np.zeros(J.shape[0]), 1.0])
            except np.linalg.LinAlgError:
                return np.full(J.shape[1], np.nan)       # the step is cut (continue_branch)
            t /= np.linalg.norm(t)
            return t if previous is not None else t * np.sign(t[-1]) * direction
        if previous is None:
            t = np.linalg.svd(J)[2][-1]
            sign = np.sign(t[-1]) if abs(t[-1]) > 1e-12 else 1.0
            return t * sign * direction
        try:
            t = np.linalg.solve(np.vstack([J, previous]), np.r_[np.zeros(J.shape[0]), 1.0])
        except np.linalg.LinAlgError:
            t = None
        if t is None or not np.all(np.isfinite(t)):
            # exactly at a branch point the null space is wider than one: keep the direction
            # of travel, projected on it
            _, sv, vt = np.linalg.svd(J)
            sv = np.r_[sv, np.zeros(vt.shape[0] - sv.size)]
            null = vt[sv <= 1e-12 * max(sv.max(), 1.0)]
            t = null.T @ (null @ previous)
        return t / np.linalg.norm(t)

    def correct(self, w, t=None, target=None):
        """Newton from w onto G = 0: along the hyperplane t·(w − target) = 0 (pseudo-arclength),
        or at fixed p (t None). Returns (w, iterations) or (None, reason)."""
        w = w.copy()
        for it in range(self.max_newton + 1):
            z, p = self.split(w)
            g = np.asarray(self.residual(z, p), float)
            if not np.all(np.isfinite(g)):
                return None, "non-finite residual"
            on_plane = t is None or abs(t @ (w - target)) <= PLANE_TOL
            if np.abs(g).max() <= self.tol and on_plane:
                return w, it
            if it == self.max_newton:
                break
            J = self.jac(w)
            try:
                if isinstance(J, _ScaledOperator):     # an inexact Newton step (GMRES)
                    dw = J.bordered_solve(t, -np.r_[g, t @ (w - target)]) if t is not None \
                        else np.r_[J.square_solve(-g), 0.0]
                elif t is None:
                    dw = np.r_[np.linalg.solve(J[:, :-1], -g), 0.0]
                else:
                    M = np.vstack([J, t])
                    dw = np.linalg.solve(M, -np.r_[g, t @ (w - target)])
            except np.linalg.LinAlgError:
                return None, "singular Jacobian"
            w = w + dw
        return None, f"residual {np.abs(g).max():.3g} after {self.max_newton} iterations"


class _ScaledOperator:
    """A matrix-free Jacobian [∂G/∂z | ∂G/∂p] (n, n + 1) times diag(scale), and the two
    square systems continuation solves with it, by GMRES (no restart) to ``KRYLOV_RTOL``."""

    def __init__(self, J, scale):
        self.J, self.scale = J, scale
        self.shape = J.shape

    def matvec(self, v):
        return self.J.matvec(v * self.scale)

    def bordered_solve(self, row, rhs):
        """[J; row] x = rhs."""
        n = self.shape[1]
        op = LinearOperator((n, n), matvec=lambda v: np.r_[self.matvec(v), row @ v])
        return _gmres(op, rhs)

    def square_solve(self, rhs):
        """J[:, :-1] x = rhs (at fixed p)."""
        n = self.shape[0]
        op = LinearOperator((n, n), matvec=lambda v: self.matvec(np.r_[v, 0.0]))
        return _gmres(op, rhs)


def _gmres(op, rhs):
    """GMRES's best x: a corrector step need not be exact (Newton's residual test decides),
    nor a tangent (a direction); one that is not finite is a failure."""
    from scipy.sparse.linalg import gmres
    x, _ = gmres(op, rhs, rtol=KRYLOV_RTOL, restart=KRYLOV_MAX, maxiter=1)
    if not np.all(np.isfinite(x)):
        raise np.linalg.LinAlgError("GMRES: not finite")
    return x


def continue_branch(residual: Callable, jacobian: Callable, z0, p0: float, *, p_end: float,
                    ds: float, ds_min: float, ds_max: float, tol: float = 1e-10,
                    max_points: int = 200, max_newton: int = 8, scale=None,
                    monitor: Optional[Callable] = None, events: Optional[dict] = None,
                    direction: int = +1, progress: bool = False, stop_at=()) -> Branch:
    """Follow G(z, p) = 0 from (z0, p0) by pseudo-arclength continuation.

    residual(z, p) -> (n,); jacobian(z, p) -> (n, n + 1) [∂G/∂z | ∂G/∂p], dense, or a
    ``scipy.sparse.linalg.LinearOperator`` for a matrix-free problem (its systems are then
    solved by GMRES, and the first tangent is found along p, not by an SVD). z0 need not
    be converged (it is corrected first at fixed p0). scale: (n + 1,) typical sizes of
    (z, p) for the arclength norm (default ones); ds, ds_min, ds_max are arclengths in that
    scaled space. monitor(z, p) -> dict stored on each point. events: {name: fn(point) ->
    float}; a sign change between consecutive points is located by secant iteration on the
    arclength (re-corrected points) and recorded; folds (sign change of the p-component of
    the tangent) are always detected and located the same way. direction: sign of dp at the
    start. Step control: halve on Newton failure (down to ds_min), grow by 1.3 up to ds_max
    after easy corrections. Stops at p_end (lands on it exactly), max_points, or ds < ds_min.
    tol: max |G| of a converged point (G as the caller scales it). stop_at: event kinds
    (e.g. ("fold",)) after whose first occurrence the continuation stops, one point past it
    (stopped = "event <kind>").
    """
    z0 = np.asarray(z0, float)
    scale = np.ones(z0.size + 1) if scale is None else np.asarray(scale, float)
    prob = _Problem(residual, jacobian, scale, tol, max_newton)
    monitor = monitor or (lambda z, p: {})
    events = dict(events or {})
    w, info = prob.correct(np.r_[z0, p0] / scale)
    if w is None:
        return Branch([], [], f"newton failed at p0 = {p0}: {info}")
    t = prob.tangent(w, direction=direction)
    points = [_point(prob, w, t, monitor)]
    found = []
    ds = float(ds)
    while True:
        if len(points) >= max_points:
            return Branch(points, found, "max_points")
        if ds < ds_min:
            return Branch(points, found, f"step too small: ds = {ds:.3g} < ds_min = {ds_min:.3g} "
                                         f"at p = {points[-1].p:.6g}")
        last = points[-1]
        wl = _w(last, scale)
        w_new, it = prob.correct(wl + ds * last.tangent, last.tangent, wl + ds * last.tangent)
        t_new = None if w_new is None else prob.tangent(w_new, last.tangent)
        if w_new is None or not t_new @ last.tangent >= MAX_TURN:     # NaN: a failed tangent
            ds *= 0.5
            continue
        p_new = prob.split(w_new)[1]
        if (last.p - p_end) * (p_new - p_end) <= 0.0 and last.p != p_end:
            return _land(prob, points, found, w_new, p_end, monitor, events)
        new = _point(prob, w_new, t_new, monitor)
        found += _events_between(prob, last, new, monitor, events, len(points) - 1)
        points.append(new)
        if progress:
            print(f"  point {len(points) - 1}: p = {new.p:.6g}, ds = {ds:.3g}, {it} Newton")
        hit = [e["kind"] for e in found if e["kind"] in stop_at]
        if hit:
            return Branch(points, found, f"event {hit[0]}")
        if it <= EASY_NEWTON:
            ds = min(GROW * ds, ds_max)


def _w(point, scale):
    return np.r_[point.z, point.p] / scale


def _point(prob, w, t, monitor):
    z, p = prob.split(w)
    return ContinuationPoint(z=z, p=p, tangent=t, data=dict(monitor(z, p)))


def _land(prob, points, found, w_new, p_end, monitor, events):
    """The point at p = p_end exactly, between the last point and w_new (which passed it)."""
    last = points[-1]
    wl = _w(last, prob.scale)
    a = (p_end - last.p) / (prob.split(w_new)[1] - last.p)
    guess = wl + a * (w_new - wl)
    guess[-1] = p_end / prob.scale[-1]
    w, info = prob.correct(guess)
    if w is None:
        return Branch(points, found, f"newton failed landing on p_end = {p_end}: {info}")
    new = _point(prob, w, prob.tangent(w, last.tangent), monitor)
    new.p = float(p_end)                  # not p_end / scale * scale, which may differ by an ulp
    found += _events_between(prob, last, new, monitor, events, len(points) - 1)
    points.append(new)
    return Branch(points, found, "reached p_end")


def _fold(point):
    return float(point.tangent[-1])


def _events_between(prob, a, b, monitor, events, index):
    """Events (folds first) whose function changes sign from point a (number ``index``) to
    point b, located."""
    out = []
    for name, fn in [("fold", _fold)] + list(events.items()):
        fa, fb = fn(a), fn(b)
        if np.sign(fa) * np.sign(fb) < 0:
            located = _locate(prob, a, b, fn, fa, fb, monitor)
            if located is not None:
                out.append({"kind": name, "p": located.p, "z": located.z, "data": located.data,
                            "index": index})
    return out


def _locate(prob, a, b, fn, fa, fb, monitor):
    """Illinois iteration on the arclength s from a (its tangent's hyperplane t_a·(w − w_a) = s)
    for the root of fn between a (s = 0) and b (s = t_a·(w_b − w_a))."""
    wa, wb = _w(a, prob.scale), _w(b, prob.scale)
    t = a.tangent
    lo, hi = 0.0, float(t @ (wb - wa))
    span = hi
    flo, fhi = fa, fb
    ftol = EVENT_RTOL * max(abs(fa), abs(fb))
    best, side = None, 0
    for _ in range(EVENT_ITERATIONS):
        s = hi - fhi * (hi - lo) / (fhi - flo)
        guess = wa + s * t + (s / span) * (wb - wa - span * t)   # on the chord's curve
        w, _ = prob.correct(guess, t, wa + s * t)
        if w is None:
            return best
        best = _point(prob, w, prob.tangent(w, t), monitor)
        f = fn(best)
        if abs(f) <= ftol:
            return best
        if np.sign(f) == np.sign(fhi):
            hi, fhi = s, f
            if side == +1:
                flo *= 0.5
            side = +1
        else:
            lo, flo = s, f
            if side == -1:
                fhi *= 0.5
            side = -1
        if abs(hi - lo) <= EVENT_STOL * abs(span):
            return best
    return best
