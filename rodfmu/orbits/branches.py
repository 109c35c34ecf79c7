"""Continuation of periodic orbits and rotating waves in a load (F or P_tip).

Both problems are written as square systems G(z, p) = 0 for
:func:`rodfmu.continuation.continue_branch` (pseudo-arclength, folds passed and
located), in the scaled variables x̃ = x/s:

* periodic orbit, z = (x̃₀, T[, ε]): (Φ^M(x₀; T/M, p) − x₀)/s + ε G x̃₀ = 0, with the
  phase rows f̃_ref·(x̃₀ − x̃_ref) = 0 and, with the rotation symmetry,
  G̃x_ref·(x̃₀ − x̃_ref) = 0. ε unfolds the symmetry (it is 0 on every solution and
  makes the system square);
* rotating wave, z = (x̃, Ω): (rotate(Φ(x; dt, p), −Ω dt) − x)/s = 0 and
  G̃x_ref·(x̃ − x̃_ref) = 0.

Each point carries its stability (multipliers or exponents) from the same
Jacobian, and the events between points are located on the branch: a multiplier
leaving the unit circle (classified at the located point as fold/branch point
μ = +1, period doubling μ = −1, Neimark–Sacker μ = e^{±iθ}) or an exponent
crossing Re λ = 0 (real: fold/branch point; complex pair: torus bifurcation).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import LinearOperator

from ..continuation import Branch, continue_branch
from .flow import StepFailed, StepMap
from .krylov import Period, floquet_arnoldi
from .periodic import PeriodicOrbit, floquet, monodromy, phase_rows, solver_method
from .rotating import RotatingWave, spectrum, tangent_matrix
from .symmetry import generator, rotate

CLASSIFY_TOL = 1e-2         # |arg μ| (or |π − arg μ|) below this at a crossing: a real multiplier


class _Cache:
    """The last Jacobian by point, so that the monitor reuses the corrector's work."""

    def __init__(self):
        self.key = None
        self.value = None

    def get(self, z, p, make):
        key = (z.tobytes(), p)
        if key != self.key:
            self.key = self.value = None      # a recorded period goes before the next is made
            self.value = make()
            self.key = key
        return self.value


class _OrbitRows:
    """What both continuations of an orbit share: the scales, the phase rows at the first
    orbit, the residual (orbit rows, ε G x̃₀, phase rows) and the data of a point."""

    def __init__(self, stepmap, orbit):
        self.map, self.s = stepmap, stepmap.scales()
        self.n, self.M, self.nodes = stepmap.n, orbit.steps, stepmap.N + 1
        self.sym = orbit.neutral is not None
        self.extra = 2 if self.sym else 1             # T[, ε]
        self.x_ref = orbit.x0.copy()
        self.f_ref, self.g_ref = phase_rows(stepmap, self.x_ref, orbit.T / self.M, True)
        self.cache = _Cache()

    def parts(self, z, p, parameter, build):
        """``build(x₀, T)`` at the point (z, p), kept for the next call at the same point (the
        monitor reuses the corrector's work); None where the stepper cannot take a step (the
        corrector then sees NaN and halves its step)."""
        def make():
            self.map.set(parameter, p)
            try:
                return build(z[:self.n] * self.s, z[self.n])
            except StepFailed:
                return None
        return self.cache.get(z, p, make)

    def residual(self, z, xT):
        """G(z) for the end state ``xT`` of the period from z's x₀ (None: a failed step)."""
        n, s = self.n, self.s
        if xT is None:
            return np.full(n + self.extra, np.nan)
        r = (xT - z[:n] * s) / s
        if self.sym:
            r = r + z[n + 1] * generator(z[:n], self.nodes)
        rows = [self.f_ref @ (z[:n] - self.x_ref / s)]
        if self.sym:
            rows.append(self.g_ref @ (z[:n] - self.x_ref / s))
        return np.concatenate([r, rows])

    def data(self, z, po):
        """A point's data from its orbit with multipliers ``po``."""
        out = {"T": float(z[self.n]), "amplitude": velocity_amplitude(self.map, po),
               "leading": po.leading, "modulus": abs(po.leading), "orbit": po}
        if po.in_plane is not None:
            out["in_plane"] = complex(po.in_plane[0])
            out["out_of_plane"] = complex(po.out_of_plane[0])
        return out


def orbit_branch(stepmap: StepMap, orbit: PeriodicOrbit, parameter: str, p_end: float, *,
                 ds: float = 0.05, ds_min: float = 1e-4, ds_max: float = 0.3,
                 max_points: int = 40, tol: float = 1e-9, progress: bool = False,
                 method: str = "auto", stop_at: tuple = ()) -> Branch:
    """Follow ``orbit`` (found at the stepmap's current ``parameter``) to ``p_end``.

    Returns the :class:`rodfmu.continuation.Branch`; each point's data: T [s], amplitude
    (the largest speed over the orbit, :func:`velocity_amplitude` [m/s]), the leading
    nontrivial multiplier and its modulus, and for planar orbits the leading in-plane and
    out-of-plane ones. ``method`` as :func:`~.periodic.find_periodic_orbit`'s: "krylov"
    (the default above N = 32) solves the continuation's systems by GMRES on monodromy
    products and takes the multipliers from Arnoldi (the leading ones only). ``stop_at``:
    event kinds after whose first occurrence it stops (:func:`~rodfmu.continuation.
    continue_branch`), e.g. ("fold",). The matrix-free continuation finds its first tangent
    along the load: ``orbit`` must not sit at a fold.
    """
    if solver_method(stepmap, method) == "krylov":
        return _orbit_branch_krylov(stepmap, orbit, parameter, p_end, ds=ds, ds_min=ds_min,
                                    ds_max=ds_max, max_points=max_points, tol=tol,
                                    progress=progress, stop_at=stop_at)
    rows = _OrbitRows(stepmap, orbit)
    s, n, M, nodes, sym = rows.s, rows.n, rows.M, rows.nodes, rows.sym

    def solve_parts(z, p):
        return rows.parts(z, p, parameter, lambda x, T: monodromy(stepmap, x, T, M, parameter))

    def residual(z, p):
        parts = solve_parts(z, p)
        return rows.residual(z, None if parts is None else parts[0])

    def jacobian(z, p):
        _, Mo, dT, dp = solve_parts(z, p)
        m = n + rows.extra
        J = np.zeros((m, m + 1))
        J[:n, :n] = Mo - np.eye(n)
        J[:n, n] = dT
        if sym:
            G = _generator_matrix(n, nodes)
            J[:n, :n] += z[n + 1] * G
            J[:n, n + 1] = generator(z[:n], nodes)
            J[n + 1, :n] = rows.g_ref
        J[n, :n] = rows.f_ref
        J[:n, m] = dp
        return J

    def monitor(z, p):
        _, Mo, _, _ = solve_parts(z, p)
        return rows.data(z, floquet(stepmap, z[:n] * s, z[n], M, sym, residual=0.0,
                                    monodromy_matrix=Mo))

    return _follow_orbit(rows, orbit, parameter, p_end, residual, jacobian, monitor, ds=ds,
                         ds_min=ds_min, ds_max=ds_max, max_points=max_points, tol=tol,
                         progress=progress, stop_at=stop_at)


def _follow_orbit(rows, orbit, parameter, p_end, residual, jacobian, monitor, *, ds, ds_min,
                  ds_max, max_points, tol, progress, stop_at):
    """The continuation of an orbit's system (scales, events, their classification)."""
    stepmap, s, n, sym = rows.map, rows.s, rows.n, rows.sym
    z0 = np.concatenate([orbit.x0 / s, [orbit.T], [0.0] if sym else []])
    # the state counts by its RMS change, so that the load moves along the branch
    size = np.sqrt(n) * np.abs(orbit.x0 / s).max()
    scale = np.concatenate([np.full(n, size), [orbit.T], [1.0] if sym else [],
                            [max(abs(p_end), 1.0)]])
    events = {"multiplier": lambda pt: np.log(abs(pt.data["leading"]))}
    if orbit.in_plane is not None:
        events["in_plane"] = lambda pt: np.log(abs(pt.data["in_plane"]))
        events["out_of_plane"] = lambda pt: np.log(abs(pt.data["out_of_plane"]))
    p0 = stepmap.get(parameter)
    branch = continue_branch(residual, jacobian, z0, p0, p_end=p_end, ds=ds, ds_min=ds_min,
                             ds_max=ds_max, tol=tol, max_points=max_points, scale=scale,
                             monitor=monitor, events=events, stop_at=stop_at,
                             direction=1 if p_end > p0 else -1, progress=progress)
    for ev in branch.events:
        if ev["kind"] != "fold":
            ev["type"] = classify_multiplier(ev["data"]["leading"] if ev["kind"] == "multiplier"
                                             else ev["data"][ev["kind"]])
    return branch


def _orbit_branch_krylov(stepmap, orbit, parameter, p_end, *, ds, ds_min, ds_max, max_points,
                         tol, progress, stop_at):
    """:func:`orbit_branch` on monodromy products (:mod:`.krylov`): the same system, its
    Jacobian a LinearOperator."""
    rows = _OrbitRows(stepmap, orbit)
    s, n, M, nodes, sym = rows.s, rows.n, rows.M, rows.nodes, rows.sym

    def products(x, T):
        period = Period(stepmap, x, T, M)
        return period, period.period_derivative(), period.period_derivative(parameter)

    def solve_parts(z, p):
        return rows.parts(z, p, parameter, products)

    def residual(z, p):
        parts = solve_parts(z, p)
        return rows.residual(z, None if parts is None else parts[0].xT)

    def jacobian(z, p):
        period, dT, dp = solve_parts(z, p)
        m = n + rows.extra
        gz = generator(z[:n], nodes)

        def matvec(v):
            dx = v[:n]
            top = period.apply(dx) - dx + dT * v[n] + dp * v[m]
            phase = [rows.f_ref @ dx]
            if sym:
                top += z[n + 1] * generator(dx, nodes) + gz * v[n + 1]
                phase.append(rows.g_ref @ dx)
            return np.concatenate([top, phase])
        return LinearOperator((m, m + 1), matvec=matvec, dtype=float)

    def monitor(z, p):
        period = solve_parts(z, p)[0]
        return rows.data(z, floquet_arnoldi(stepmap, z[:n] * s, z[n], M, sym, residual=0.0,
                                            period=period))

    return _follow_orbit(rows, orbit, parameter, p_end, residual, jacobian, monitor, ds=ds,
                         ds_min=ds_min, ds_max=ds_max, max_points=max_points, tol=tol,
                         progress=progress, stop_at=stop_at)


def wave_branch(stepmap: StepMap, wave: RotatingWave, parameter: str, p_end: float, *,
                ds: float = 0.05, ds_min: float = 1e-4, ds_max: float = 0.3,
                max_points: int = 40, tol: float = 1e-10, progress: bool = False) -> Branch:
    """Follow the rotating wave ``wave`` in ``parameter`` to ``p_end``; each point's data:
    Omega [rad/s], amplitude [1/m], the leading exponent [1/s] and its real part."""
    s = stepmap.scales()
    n, dt = stepmap.n, wave.dt
    nodes = stepmap.N + 1
    g_ref = generator(wave.x, nodes) / s
    g_ref /= np.linalg.norm(g_ref)
    x_ref = wave.x.copy()
    cache = _Cache()

    def parts(z, p):
        def make():
            stepmap.set(parameter, p)
            try:
                x1, D, rec = tangent_matrix(stepmap, z[:n] * s, dt)
            except StepFailed:          # the corrector sees NaN and halves its step
                return None
            return x1, D, stepmap.dstep(rec, dt, parameter) / s
        return cache.get(z, p, make)

    def residual(z, p):
        if parts(z, p) is None:
            return np.full(n + 1, np.nan)
        x1, _, _ = parts(z, p)
        r = (rotate(x1, -z[n] * dt, nodes) - z[:n] * s) / s
        return np.concatenate([r, [g_ref @ (z[:n] - x_ref / s)]])

    def jacobian(z, p):
        x1, D, dp = parts(z, p)
        phi = -z[n] * dt
        J = np.zeros((n + 1, n + 2))
        J[:n, :n] = rotate(D, phi, nodes) - np.eye(n)
        J[:n, n] = -dt * generator(rotate(x1, phi, nodes), nodes) / s
        J[:n, n + 1] = rotate(dp, phi, nodes)
        J[n, :n] = g_ref
        return J

    def monitor(z, p):
        x1, D, _ = parts(z, p)
        rw = spectrum(stepmap, z[:n] * s, z[n], dt, tangent=(x1, D))
        y, _ = stepmap.unpack(z[:n] * s)
        return {"Omega": float(z[n]), "amplitude": float(np.abs(y[:, :2]).max()),
                "leading": rw.leading, "growth": float(rw.leading.real), "wave": rw}

    z0 = np.concatenate([wave.x / s, [wave.Omega]])
    size = np.sqrt(n) * np.abs(wave.x / s).max()
    scale = np.concatenate([np.full(n, size), [max(abs(wave.Omega), 0.1)],
                            [max(abs(p_end), 1.0)]])
    p0 = stepmap.get(parameter)
    branch = continue_branch(residual, jacobian, z0, p0, p_end=p_end, ds=ds, ds_min=ds_min,
                             ds_max=ds_max, tol=tol, max_points=max_points, scale=scale,
                             monitor=monitor, events={"growth": lambda pt: pt.data["growth"]},
                             direction=1 if p_end > p0 else -1, progress=progress)
    for ev in branch.events:
        if ev["kind"] == "growth":
            lam = ev["data"]["leading"]
            ev["type"] = "fold or branch point" if abs(lam.imag) * dt < CLASSIFY_TOL else "torus"
    return branch


def velocity_amplitude(stepmap: StepMap, orbit: PeriodicOrbit) -> float:
    """Largest speed |v| [m/s] of any node over one period of ``orbit`` (0 at a static state)."""
    dt = orbit.T / orbit.steps
    x, top = orbit.x0, 0.0
    for _ in range(orbit.steps):
        y, _ = stepmap.unpack(x)
        top = max(top, float(np.linalg.norm(y[:, 3:6], axis=1).max()))
        x = stepmap.step(x, dt)
    return top


def classify_multiplier(mu: complex) -> str:
    """The bifurcation a multiplier on the unit circle signals."""
    theta = abs(np.angle(mu))
    if theta < CLASSIFY_TOL:
        return "fold of cycles or branch point (μ = +1)"
    if abs(theta - np.pi) < CLASSIFY_TOL:
        return "period doubling (μ = −1)"
    return f"Neimark–Sacker (μ = e^±{theta:.3f}i)"


def _generator_matrix(n, nodes):
    """G as an (n, n) matrix (it is linear)."""
    return generator(np.eye(n), nodes)
