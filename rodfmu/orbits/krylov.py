"""Matrix-free shooting: periodic orbits by Newton–Krylov, Floquet multipliers by Arnoldi.

The dense monodromy of :func:`.periodic.monodromy` pushes all 2·12(N+1) directions
through every step of the period, and the support projection's whole Jacobian is
differenced at each step: O(N²) memory and more than O(N²) work per step. Here the
monodromy M is only ever applied to a vector, by one pass over the period's recorded
steps (:class:`Period`): per step a sparse product with the level-n Jacobians, one banded
solve with the step's factors and one directional difference of the support projection,
all O(N). Newton's bordered shooting system (the orbit's equations, the period's column,
the phase rows) is solved by GMRES with an inexact-Newton forcing term (Kelley, *Solving
Nonlinear Equations with Newton's Method*, SIAM 2003, ch. 3; the bordered system as in
Sánchez, Net, García-Archilla & Simó, *J. Comput. Phys.* 201, 2004), and the multipliers
of largest modulus by Arnoldi (ARPACK through ``scipy.sparse.linalg.eigs``) on the same
products.

Why it is fast: a damped rod, and generalized-α's rates and algebraic unknowns, have
most of their multipliers near 0, so M − I is −I plus a part of low rank and GMRES
converges in about as many iterations as there are multipliers away from 0, whatever N.

With the rotation symmetry about e3 the orbit is one of a circle of orbits; the square
system gets, beside the phase row along the generator, a column for a turn φ of the end
state, Φ^M(x₀) = R_φ x₀ (a relative periodic orbit; φ comes out at the Newton tolerance
for a periodic one).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs, gmres

from ..budget import BudgetError
from .flow import StepMap
from .newton_log import not_converged, round_off_level, stop_test
from .symmetry import generator, plane_split

if TYPE_CHECKING:
    from .periodic import PeriodicOrbit

MAX_RECORD_BYTES = 4 * 2 ** 30   # the recorded steps of one period (factors, Jacobians)
MAX_KRYLOV = 400                 # GMRES iterations (no restart) per Newton step
# GMRES relative tolerance: the Newton residual, clipped to this range. The floor is the
# products' own accuracy: the support projection's difference leaves 6e-9 … 4e-8 of a period's
# product (N = 8), so a tighter solve is noise
FORCING = (1e-2, 1e-7)
MULTIPLIERS = 12                 # leading multipliers Arnoldi finds (per plane for planar orbits)
ARNOLDI_TOL = 1e-8               # ARPACK's relative accuracy of the multipliers (products: ~1e-8)


class Period:
    """One period of ``steps`` steps of T/steps from ``x0``, recorded, and products with its
    monodromy in the scaled variables x/s (s = :meth:`StepMap.scales`).

    ``products`` counts the passes over the period (each one tangent solve per step).
    """

    def __init__(self, stepmap: StepMap, x0: np.ndarray, T: float, steps: int,
                 max_bytes: int = MAX_RECORD_BYTES) -> None:
        self.map, self.T, self.steps = stepmap, float(T), int(steps)
        self.dt = self.T / self.steps
        self.s = stepmap.scales()
        self.records = []
        held = 0
        x = np.asarray(x0, float)
        self.x0 = x.copy()
        for k in range(self.steps):
            x, rec = stepmap.step(x, self.dt, keep="products")
            self.records.append(rec)
            held += rec.nbytes
            if held > max_bytes:
                raise BudgetError(
                    f"the recorded steps of one period need more than {max_bytes / 2 ** 30:.1f} "
                    f"GiB at N = {stepmap.N} (step {k + 1} of {self.steps}): take fewer steps "
                    "per period (a larger numerics.dt) or a smaller N", t=k * self.dt)
        self.xT = x
        self.products = 0

    def apply(self, v: np.ndarray) -> np.ndarray:
        """M v for a scaled direction ``v`` (n,)."""
        w = (np.asarray(v, float) * self.s)[:, None]
        for rec in self.records:
            w = self.map.tangent(rec, w)
        self.products += 1
        return w[:, 0] / self.s

    def period_derivative(self, parameter: str = "T") -> np.ndarray:
        """∂x(T)/∂T, scaled [per s] (every step's dt = T/steps moves with T), or ∂x(T)/∂p
        for a parameter of :data:`~.flow.PARAMETERS` (``"F"`` [per N/m], ``"P_tip"``)."""
        name, weight = ("dt", 1.0 / self.steps) if parameter == "T" else (parameter, 1.0)
        w = np.zeros((self.s.size, 1))
        for rec in self.records:
            w = self.map.tangent(rec, w)
            w[:, 0] += weight * self.map.dstep(rec, self.dt, name)
        self.products += 1
        return w[:, 0] / self.s


def find_periodic_orbit_krylov(stepmap: StepMap, x_guess: np.ndarray, T_guess: float,
                               steps: int, tol: float = 1e-10, max_iter: int = 15,
                               progress: bool = False, multipliers: int = MULTIPLIERS):
    """Newton–Krylov on Φ^M(x₀; T/M) = x₀: :func:`.periodic.find_periodic_orbit` without a
    dense monodromy (same tolerance, damping, phase conditions and stop rule). The
    :class:`~.periodic.PeriodicOrbit` it returns carries the ``multipliers`` leading
    multipliers (per plane for a planar orbit) from :func:`floquet_arnoldi`, not all of them;
    its ``history`` rows also hold the GMRES iterations (``krylov``)."""
    from .periodic import damped_update, phase_rows, symmetric
    s = stepmap.scales()
    n = stepmap.n
    x = np.asarray(x_guess, float).copy()
    T = float(T_guess)
    sym = symmetric(stepmap, x, T / steps)
    x_ref = x.copy()
    rows = phase_rows(stepmap, x_ref, T / steps, sym)
    m = n + 1 + int(sym)
    history = []
    period = None
    for it in range(1, max_iter + 1):
        period = None                  # the last one's records go before the next is made
        period = Period(stepmap, x, T, steps)
        r = (period.xT - x) / s
        size = np.abs(x / s).max()
        res = np.abs(r).max() / size
        dT = period.period_derivative()
        turn = -generator(x, stepmap.N + 1) / s if sym else None

        def matvec(z, period=period, dT=dT, turn=turn):
            dx = z[:n]
            top = period.apply(dx) - dx + dT * z[n]
            if turn is not None:
                top += turn * z[n + 1]
            return np.concatenate([top, [row @ dx for row in rows]])

        b = np.concatenate([-r, [-(row @ ((x - x_ref) / s)) for row in rows]])
        forcing = float(np.clip(res, FORCING[1], FORCING[0]))
        counter = _Counter()
        delta, info = gmres(LinearOperator((m, m), matvec=matvec), b, rtol=forcing,
                            restart=MAX_KRYLOV, maxiter=1, callback=counter,
                            callback_type="pr_norm")
        delta, upd = damped_update(delta, n, T, size)
        stop = stop_test(history, progress, it, res, upd, tol, "T", T, "s",
                         lambda: round_off_level(
                             lambda z: (stepmap.flow(z, T / steps, steps) - z) / s, x, size))
        history[-1]["krylov"] = counter.calls
        history[-1]["gmres_converged"] = info == 0
        if sym:                        # the turn of the end state: 0 for a periodic orbit
            history[-1]["turn"] = abs(float(delta[n + 1]))
        if progress:
            print(f"    GMRES: {counter.calls} iterations to {forcing:.1e} relative"
                  + ("" if info == 0 else " (not reached)"))
        if stop == "round-off":
            break
        x = x + delta[:n] * s
        T = T + delta[n]
        if stop == "converged":
            period = None            # recorded before the last update: stale
            res = np.nan             # so the residual reported is the returned x0's
            break
    else:
        raise not_converged("periodic orbit (Newton–Krylov)", max_iter, history)
    if period is None:
        period = Period(stepmap, x, T, steps)
    return floquet_arnoldi(stepmap, x, T, steps, sym, res, it, history, period=period,
                           multipliers=multipliers)


class _Counter:
    """GMRES's callback: how many iterations it took."""

    def __init__(self):
        self.calls = 0

    def __call__(self, _):
        self.calls += 1


def floquet_arnoldi(stepmap: StepMap, x0: np.ndarray, T: float, steps: int,
                    sym: bool | None = None, residual: float = np.nan, iterations: int = 0,
                    history: tuple | list = (), period: Period | None = None,
                    multipliers: int = MULTIPLIERS) -> "PeriodicOrbit":
    """The leading Floquet multipliers of the orbit through ``x0`` (period ``T`` [s]) by
    Arnoldi on monodromy products: :func:`.periodic.floquet`'s result with only the
    ``multipliers`` of largest modulus (per plane for a planar orbit), the trivial and the
    neutral one identified as there."""
    from .periodic import PeriodicOrbit, _special_by_eigenvector, _without_nearest, symmetric
    s = stepmap.scales()
    dt = T / steps
    if sym is None:
        sym = symmetric(stepmap, x0, dt)
    if period is None:
        period = Period(stepmap, x0, T, steps)
    split = plane_split(x0 / s, stepmap.N + 1)
    in_plane = out_plane = None
    if split is not None:
        i, o = split
        in_plane, trivial = _without_nearest(_leading(period, i, multipliers)[0], 1.0)
        mu_o = _leading(period, o, multipliers)[0]
        out_plane, neutral = _without_nearest(mu_o, 1.0) if sym else \
            (_without_nearest(mu_o, np.inf)[0], None)
        rest = np.concatenate([in_plane, out_plane])
    else:
        mu, vec = _leading(period, None, multipliers + 2)
        trivial, neutral, rest = _special_by_eigenvector(stepmap, mu, vec, x0, dt, sym)
    rest = rest[np.argsort(-np.abs(rest))]
    if np.isnan(residual):
        residual = np.abs((period.xT - x0) / s).max() / np.abs(x0 / s).max()
    return PeriodicOrbit(np.asarray(x0), float(T), int(steps), rest, in_plane, out_plane,
                         trivial, neutral, residual, iterations, list(history))


def _leading(period: Period, idx, k: int):
    """(multipliers, eigenvectors) of largest modulus of M, or of its block on the indices
    ``idx`` (a planar orbit's monodromy is block diagonal in them)."""
    n = period.s.size
    if idx is None:
        dim, matvec = n, period.apply
    else:
        dim = idx.size

        def matvec(z):
            v = np.zeros(n)
            v[idx] = z
            return period.apply(v)[idx]
    k = min(k, dim - 2)
    start = np.random.default_rng(0).standard_normal(dim)   # ARPACK's own start is random
    try:
        mu, vec = eigs(LinearOperator((dim, dim), matvec=matvec, dtype=float), k=k,
                       which="LM", tol=ARNOLDI_TOL, v0=start)
    except ArpackNoConvergence as err:
        raise RuntimeError(f"Floquet multipliers: Arnoldi found {len(err.eigenvalues)} of the "
                           f"{k} leading multipliers to {ARNOLDI_TOL:g} after "
                           f"{period.products} monodromy products") from None
    order = np.argsort(-np.abs(mu))
    return mu[order], vec[:, order]
