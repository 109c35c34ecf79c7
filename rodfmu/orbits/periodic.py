"""Periodic orbits by shooting on the stepper, and their Floquet multipliers.

A periodic orbit of period T is a fixed point of M steps of dt = T/M:
``Φ^M(x₀; T/M) = x₀``. Newton solves it for (x₀, T) with the monodromy
∂Φ^M/∂x₀ and ∂Φ^M/∂T from the exact step tangent (:mod:`.flow`), under two phase
conditions: x₀ − x_ref is orthogonal to the flow at x_ref (time shift), and, when
the rod has the rotation symmetry about e3 (:mod:`.symmetry`), to the rotation
generator at x_ref. The overdetermined but consistent system is solved in the
least-squares sense, so Newton converges quadratically.

The multipliers are the eigenvalues of the monodromy at the solution. Two are
1 in the exact problem: the time shift (the "trivial" one, eigenvector the flow
f₀) and, with the symmetry, the neutral rotation (eigenvector G x₀); they are
identified by their eigenvectors and set aside. For a planar orbit the
monodromy is block diagonal in in-plane and out-of-plane components, and the
two blocks' multipliers are reported separately (the neutral rotation is
out-of-plane). The generalized-α map has more multipliers than the rod has
modes (its rates and algebraic unknowns); those are damped by the scheme and
sit near 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from ..errors import ParameterError
from .flow import StepMap
from .newton_log import not_converged, round_off_level, stop_test
from .symmetry import generator, plane_split, rotate

SYMMETRY_TOL = 1e-8        # relative equivariance defect below which the rotation symmetry holds
MAX_PERIOD_CHANGE = 0.1    # largest relative change of T in one Newton step
MAX_STATE_CHANGE = 0.5     # largest scaled change of x₀ (relative to max |x₀|) in one step
DENSE_MAX_N = 32           # find_periodic_orbit's "auto": the dense monodromy up to this N


@dataclass
class PeriodicOrbit:
    """A periodic orbit of the stepper.

    x0: state on the orbit (2·12(N+1),); T: period [s]; steps: steps per period (dt = T/steps);
    multipliers: all nontrivial Floquet multipliers, by decreasing modulus; in_plane /
    out_of_plane: the same split by plane (None if the orbit is not planar); trivial: the
    multiplier of the time shift (1 in exact arithmetic); neutral: that of the rotation about
    e3 (None without the symmetry); residual: scaled ‖Φ^M(x0) − x0‖∞; iterations: Newton's.
    """
    x0: np.ndarray
    T: float
    steps: int
    multipliers: np.ndarray
    in_plane: Optional[np.ndarray]
    out_of_plane: Optional[np.ndarray]
    trivial: complex
    neutral: Optional[complex]
    residual: float
    iterations: int
    history: list = field(default_factory=list)

    @property
    def stable(self) -> bool:
        """All nontrivial multipliers inside the unit circle."""
        return bool(np.all(np.abs(self.multipliers) < 1.0))

    @property
    def leading(self) -> complex:
        """The nontrivial multiplier of largest modulus."""
        return complex(self.multipliers[0])


def symmetric(stepmap: StepMap, x: np.ndarray, dt: float) -> bool:
    """Whether Φ commutes with the rotation about e3 at ``x`` (checked, not assumed)."""
    n = stepmap.N + 1
    phi = 0.3
    a = rotate(stepmap.step(x, dt), phi, n)
    b = stepmap.step(rotate(x, phi, n), dt)
    s = stepmap.scales()
    return bool(np.abs((a - b) / s).max() <= SYMMETRY_TOL * max(1.0, np.abs(a / s).max()))


def monodromy(stepmap: StepMap, x0, T, steps, parameter=None):
    """(x(T), ∂x(T)/∂x₀, ∂x(T)/∂T[, ∂x(T)/∂p]) for ``steps`` steps of T/steps.

    Everything in the scaled variables x/s (s = :meth:`StepMap.scales`), so that the
    matrix is O(1) and its eigenvalues are the multipliers."""
    s = stepmap.scales()
    dt = T / steps
    n = stepmap.n
    # columns: ∂x/∂x̃₀ (n), ∂x/∂T, and ∂x/∂p if asked: one tangent solve per step for all
    W = np.zeros((n, n + (2 if parameter else 1)))
    W[:, :n] = np.diag(s)
    x = np.asarray(x0, float)
    for _ in range(steps):
        x, rec = stepmap.step(x, dt, keep=True)
        W = stepmap.tangent(rec, W)
        W[:, n] += stepmap.dstep(rec, dt, "dt") / steps
        if parameter:
            W[:, n + 1] += stepmap.dstep(rec, dt, parameter)
    W /= s[:, None]
    out = (x, W[:, :n], W[:, n])
    return out + (W[:, n + 1],) if parameter else out


def solver_method(stepmap: StepMap, method: str) -> str:
    """"dense" or "krylov" for a ``method`` of the orbit solvers ("auto": dense up to
    N = :data:`DENSE_MAX_N`); ParameterError for anything else."""
    if method not in ("auto", "dense", "krylov"):
        raise ParameterError("method", method, "one of 'auto', 'dense', 'krylov'",
                             choices=("auto", "dense", "krylov"))
    if method == "auto":
        return "krylov" if stepmap.N > DENSE_MAX_N else "dense"
    return method


def phase_rows(stepmap: StepMap, x_ref: np.ndarray, dt: float, sym: bool) -> list:
    """The unit phase rows of shooting at ``x_ref`` (scaled): along the flow of one step of
    ``dt`` [s] (time shift) and, with the rotation symmetry, along the generator G x_ref."""
    s = stepmap.scales()
    f_ref = (stepmap.step(x_ref, dt) - x_ref) / s
    rows = [f_ref / np.linalg.norm(f_ref)]
    if sym:
        g = generator(x_ref, stepmap.N + 1) / s
        rows.append(g / np.linalg.norm(g))
    return rows


def damped_update(delta: np.ndarray, n: int, T: float, size: float) -> tuple:
    """Newton's update (δx̃₀, δT, …) of shooting, damped so that it changes T by at most
    MAX_PERIOD_CHANGE and x̃₀ by at most MAX_STATE_CHANGE of ``size`` (max |x̃₀|), and its
    scaled size: (delta, update). A guess off by much (a wrong period from the crossings)
    must not send the map to steps it cannot take; full steps near the solution."""
    size_dx = np.abs(delta[:n]).max() / size
    limit = max(abs(delta[n]) / (MAX_PERIOD_CHANGE * T), size_dx / MAX_STATE_CHANGE, 1.0)
    delta = delta / limit
    return delta, max(np.abs(delta[:n]).max() / size, abs(delta[n]) / (T + delta[n]))


def find_periodic_orbit(stepmap: StepMap, x_guess: np.ndarray, T_guess: float, steps: int,
                        tol: float = 1e-10, max_iter: int = 15,
                        progress: bool = False, method: str = "auto") -> PeriodicOrbit:
    """Newton on Φ^M(x₀; T/M) = x₀ from a guess (e.g. :func:`guess_from_run`).

    ``tol`` bounds the scaled residual ‖Φ^M(x₀) − x₀‖∞/‖x₀‖∞ and the scaled update; when the
    residual is within ``tol`` and at its round-off level, Newton stops with the update above
    ``tol`` (:mod:`.newton_log`).

    ``method``: "dense" (the whole monodromy, all multipliers; O(N²) memory and more than
    O(N²) work per step), "krylov" (matrix-free Newton–Krylov and Arnoldi, the leading
    multipliers only: :mod:`.krylov`) or "auto" (dense up to N = :data:`DENSE_MAX_N`).
    """
    if solver_method(stepmap, method) == "krylov":
        from .krylov import find_periodic_orbit_krylov
        return find_periodic_orbit_krylov(stepmap, x_guess, T_guess, steps, tol, max_iter,
                                          progress)
    s = stepmap.scales()
    x = np.asarray(x_guess, float).copy()
    T = float(T_guess)
    dt = T / steps
    sym = symmetric(stepmap, x, dt)
    n = stepmap.n
    x_ref = x.copy()
    rows = phase_rows(stepmap, x_ref, dt, sym)
    history = []

    def scaled_residual(z, period):
        return (stepmap.flow(z, period / steps, steps) - z) / s

    for it in range(1, max_iter + 1):
        xT, M, dT = monodromy(stepmap, x, T, steps)
        r = (xT - x) / s
        size = np.abs(x / s).max()
        res = np.abs(r).max() / size
        A = np.zeros((n + len(rows), n + 1))
        A[:n, :n] = M - np.eye(n)
        A[:n, n] = dT
        b = np.concatenate([-r, [-(row @ ((x - x_ref) / s)) for row in rows]])
        for k, row in enumerate(rows):
            A[n + k, :n] = row
        delta, upd = damped_update(np.linalg.lstsq(A, b, rcond=None)[0], n, T, size)
        stop = stop_test(history, progress, it, res, upd, tol, "T", T, "s",
                         lambda: round_off_level(lambda z: scaled_residual(z, T), x, size))
        if stop == "round-off":          # x's residual is its round-off: the update is noise
            break
        x = x + delta[:n] * s
        T = T + delta[n]
        if stop == "converged":
            res = np.nan             # floquet measures the returned x0's residual
            break
    else:
        raise not_converged("periodic orbit", max_iter, history)
    return floquet(stepmap, x, T, steps, sym, res, it, history)


def floquet(stepmap: StepMap, x0, T, steps, sym=None, residual=np.nan, iterations=0,
            history=(), monodromy_matrix=None) -> PeriodicOrbit:
    """Multipliers of the orbit through ``x0`` with period ``T`` (see the module docstring);
    ``monodromy_matrix`` (scaled) if the caller has it already."""
    s = stepmap.scales()
    dt = T / steps
    if sym is None:
        sym = symmetric(stepmap, x0, dt)
    if monodromy_matrix is None:
        xT, M, _ = monodromy(stepmap, x0, T, steps)
    else:
        M = monodromy_matrix
        xT = stepmap.flow(x0, dt, steps) if np.isnan(residual) else None
    split = plane_split(x0 / s, stepmap.N + 1)
    in_plane = out_plane = None
    if split is not None:
        # planar: the blocks are exact, and each holds one of the special multipliers
        i, o = split
        in_plane, trivial = _without_nearest(np.linalg.eigvals(M[np.ix_(i, i)]), 1.0)
        out_plane, neutral = _without_nearest(np.linalg.eigvals(M[np.ix_(o, o)]), 1.0) \
            if sym else (_without_nearest(np.linalg.eigvals(M[np.ix_(o, o)]), np.inf)[0], None)
        rest = np.concatenate([in_plane, out_plane])
    else:
        mu, vec = np.linalg.eig(M)
        trivial, neutral, rest = _special_by_eigenvector(stepmap, mu, vec, x0, dt, sym)
    rest = rest[np.argsort(-np.abs(rest))]
    if np.isnan(residual) and xT is not None:
        residual = np.abs((xT - x0) / s).max() / np.abs(x0 / s).max()
    return PeriodicOrbit(np.asarray(x0), float(T), int(steps), rest, in_plane, out_plane, trivial,
                         neutral, residual, iterations, list(history))


def _without_nearest(mu, value):
    """(``mu`` without its entry nearest to ``value``, by decreasing modulus; that entry)."""
    mu = np.asarray(mu)
    if not np.isfinite(value):
        return mu[np.argsort(-np.abs(mu))], None
    k = int(np.argmin(np.abs(mu - value)))
    rest = np.delete(mu, k)
    return rest[np.argsort(-np.abs(rest))], complex(mu[k])


def _special_by_eigenvector(stepmap, mu, vec, x0, dt, sym):
    """(trivial, neutral, the others) of a non-planar orbit from the multipliers ``mu`` and
    eigenvectors ``vec`` (scaled) of its monodromy: the eigenvectors of the multipliers
    nearest 1 best aligned with the flow f₀ and with the rotation G x₀."""
    s = stepmap.scales()
    special = [(stepmap.step(x0, dt) - x0) / s]
    if sym:
        special.append(generator(x0, stepmap.N + 1) / s)
    taken = []
    for v in special:
        align = np.abs(vec.conj().T @ (v / np.linalg.norm(v)))
        align[np.abs(mu - 1.0) > 1e-2] = -1.0
        align[taken] = -1.0
        taken.append(int(np.argmax(align)) if align.max() > 0 else
                     int(np.argmin(np.abs(mu - 1.0) + np.isin(np.arange(mu.size), taken))))
    trivial = complex(mu[taken[0]])
    neutral = complex(mu[taken[1]]) if sym else None
    return trivial, neutral, np.delete(mu, taken)


def guess_from_run(stepmap: StepMap, x0: np.ndarray, dt: float, t_settle: float,
                   signal: Callable[[np.ndarray], float],
                   periods: int = 3) -> tuple[np.ndarray, float]:
    """(x on the orbit, period T [s]) from time stepping: settle for ``t_settle`` [s], then
    time ``periods`` upward zero crossings of ``signal(x)`` (interpolated linearly)."""
    x = stepmap.flow(x0, dt, int(round(t_settle / dt)))
    crossings, states = [], []
    prev = signal(x)
    t = 0.0
    limit = int(round(t_settle / dt)) + 10_000
    for _ in range(limit):
        x_new = stepmap.step(x, dt)
        cur = signal(x_new)
        if prev < 0.0 <= cur:
            frac = -prev / (cur - prev)
            crossings.append(t + frac * dt)
            states.append(x_new)
            if len(crossings) > periods:
                break
        x, prev, t = x_new, cur, t + dt
    if len(crossings) <= periods:
        raise RuntimeError("no periodic motion found: the signal did not cross zero "
                           f"{periods + 1} times after settling")
    T = (crossings[-1] - crossings[0]) / periods
    return states[-1], T


def guess_by_recurrence(stepmap: StepMap, x0, dt, t_settle, t_window, min_period=None):
    """(x on the orbit, period T [s]) from time stepping: settle for ``t_settle`` [s], then take
    T as the first return of the state close to where the window starts (the deepest minimum
    of the scaled distance ‖x(t) − x(0)‖ over t in [min_period, t_window], the minimum refined by
    a parabola). Robust for motions with several zero crossings per period."""
    s = stepmap.scales()
    x = stepmap.flow(x0, dt, int(round(t_settle / dt)))
    start = x.copy()
    dist = [0.0]
    for _ in range(int(round(t_window / dt))):
        x = stepmap.step(x, dt)
        dist.append(np.linalg.norm(((x - start) / s)[:stepmap.ny]))   # y only: rates are noisier
    dist = np.array(dist)
    first = int(np.ceil((min_period or 0.0) / dt))
    # skip the start's own neighbourhood: until the distance has risen to half its maximum
    rise = max(first, int(np.argmax(dist > 0.5 * dist.max())))
    best = rise + int(np.argmin(dist[rise:]))
    # the first return, not a multiple of it: the earliest local minimum nearly as deep
    close = max(2.0 * dist[best], 0.05 * dist.max())
    k = next(j for j in range(rise, best + 1)
             if dist[j] <= close and dist[j] <= dist[j - 1] and dist[j] <= dist[min(j + 1, best)])
    if 0 < k < dist.size - 1:
        a, b, c = dist[k - 1], dist[k], dist[k + 1]
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c > 0 else 0.0
    else:
        shift = 0.0
    return start, (k + shift) * dt
