"""Rotating waves: swirls and whirls as steady states of the stepper in a turning frame.

A swirl whose shape turns rigidly about e3 at the rate Ω, while each section
untwists so that the clamps stay clamped, is in body components a rigid turn of
every (κ, v, ω, f) by Ω t about the third body axis (:mod:`.symmetry`). For the
stepper that is a relative fixed point,

    Φ(x; dt) = rotate(x, Ω dt),

a steady state of the map in the co-rotating description. Newton solves it for
(x, Ω) with one phase condition (x − x_ref ⟂ G x_ref) — one step of the map per
iteration instead of the thousands of steps time stepping needs to settle. Its
stability is the spectrum of rotate(·, −Ω dt) ∘ DΦ: multipliers μ of one step,
exponents λ = log(μ)/dt [1/s]; the rotation's own multiplier is 1 and is set
aside. The same solver finds the whirl of a cantilever under a tip follower
force (no far support).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..core import layout as lay
from .flow import StepMap
from .newton_log import not_converged, round_off_level, stop_test
from .symmetry import generator, rotate


@dataclass
class RotatingWave:
    """A rotating wave of the stepper.

    x: state (2·12(N+1),); Omega: rotation rate of the shape about e3 [rad/s], positive
    counterclockwise seen from +e3 (a twisted swirl turns in the sense of its twist ∫κ3 ds;
    Ω = 0: a static state, which solves the same equations); dt: the step it is a relative fixed point of [s]; exponents: the
    nontrivial Floquet exponents log(μ)/dt [1/s] by decreasing real part; neutral: the
    multiplier of the rotation itself (1 in exact arithmetic); residual, iterations: Newton's.
    """
    x: np.ndarray
    Omega: float
    dt: float
    exponents: np.ndarray
    neutral: complex
    residual: float
    iterations: int
    history: list = field(default_factory=list)

    @property
    def stable(self) -> bool:
        """All nontrivial exponents in the left half plane."""
        return bool(np.all(self.exponents.real < 0.0))

    @property
    def leading(self) -> complex:
        return complex(self.exponents[0])


def omega_guess(stepmap: StepMap, x_start: np.ndarray, dt: float, t_settle: float,
                t_measure: Optional[float] = None) -> tuple[np.ndarray, float]:
    """(x, Ω [rad/s]) from time stepping: settle for ``t_settle`` [s], then fit the turning
    rate of the mid-span curvature (κ1, κ2) over ``t_measure`` [s] (default 10 % of
    ``t_settle``)."""
    t_measure = 0.1 * t_settle if t_measure is None else t_measure
    x = stepmap.flow(x_start, dt, int(round(t_settle / dt)))
    mid = stepmap.N // 2
    angles = []
    steps = max(2, int(round(t_measure / dt)))
    for _ in range(steps):
        y, _ = stepmap.unpack(x)
        angles.append(np.arctan2(y[mid, lay.KAP + 1], y[mid, lay.KAP]))
        x = stepmap.step(x, dt)
    phi = np.unwrap(angles)
    Omega = np.polyfit(np.arange(steps) * dt, phi, 1)[0]
    return x, float(Omega)


def tangent_matrix(stepmap: StepMap, x, dt):
    """(Φ(x), DΦ in the scaled variables x/s)."""
    s = stepmap.scales()
    x1, rec = stepmap.step(x, dt, keep=True)
    return x1, stepmap.tangent(rec, np.diag(s)) / s[:, None], rec


def find_rotating_wave(stepmap: StepMap, x_guess: np.ndarray, Omega_guess: float, dt: float,
                       tol: float = 1e-11, max_iter: int = 20,
                       progress: bool = False) -> RotatingWave:
    """Newton on rotate(Φ(x; dt), −Ω dt) = x, phase x − x_ref ⟂ G x_ref.

    ``tol`` bounds the scaled residual (relative to ‖x‖∞) and the scaled update; when the
    residual is within ``tol`` and at its round-off level, Newton stops with the update above
    ``tol`` (:mod:`.newton_log`).
    """
    s = stepmap.scales()
    nodes = stepmap.N + 1
    x = np.asarray(x_guess, float).copy()
    Omega = float(Omega_guess)
    x_ref = x.copy()
    g_ref = generator(x_ref, nodes) / s
    g_ref /= np.linalg.norm(g_ref)
    n = stepmap.n
    history = []

    def scaled_residual(z, Om):
        return (rotate(stepmap.step(z, dt), -Om * dt, nodes) - z) / s

    for it in range(1, max_iter + 1):
        x1, D, _ = tangent_matrix(stepmap, x, dt)
        back = rotate(x1, -Omega * dt, nodes)
        r = (back - x) / s
        size = np.abs(x / s).max()
        res = np.abs(r).max() / size
        A = np.zeros((n + 1, n + 1))
        # rotate mixes only components of equal scale: it commutes with the scaling of D
        A[:n, :n] = rotate(D, -Omega * dt, nodes) - np.eye(n)
        A[:n, n] = -dt * generator(back, nodes) / s
        A[n, :n] = g_ref
        b = np.concatenate([-r, [-(g_ref @ ((x - x_ref) / s))]])
        delta = np.linalg.solve(A, b)
        upd = max(np.abs(delta[:n]).max() / size, abs(delta[n]) * dt)
        stop = stop_test(history, progress, it, res, upd, tol, "Omega", Omega, "rad/s",
                         lambda: round_off_level(lambda z: scaled_residual(z, Omega), x, size))
        if stop == "round-off":          # x's residual is its round-off: the update is noise
            break
        x = x + delta[:n] * s
        Omega += delta[n]
        if stop == "converged":
            break
    else:
        raise not_converged("rotating wave", max_iter, history)
    return spectrum(stepmap, x, Omega, dt, res, it, history)


def spectrum(stepmap: StepMap, x, Omega, dt, residual=np.nan, iterations=0, history=(),
             tangent=None):
    """The rotating wave through ``x`` with its exponents (see the module docstring);
    ``tangent`` = (Φ(x), scaled DΦ) if the caller has them."""
    s = stepmap.scales()
    nodes = stepmap.N + 1
    x1, D = tangent if tangent is not None else tangent_matrix(stepmap, x, dt)[:2]
    mu = np.linalg.eigvals(rotate(D, -Omega * dt, nodes))
    k = int(np.argmin(np.abs(mu - 1.0)))
    neutral = complex(mu[k])
    mu = np.delete(mu, k)
    mu = mu[np.abs(mu) > 1e-300]
    lam = np.log(mu.astype(complex)) / dt
    lam = lam[np.argsort(-lam.real)]
    if np.isnan(residual):
        residual = np.abs((rotate(x1, -Omega * dt, nodes) - x) / s).max() / np.abs(x / s).max()
    return RotatingWave(np.asarray(x), float(Omega), float(dt), lam, neutral, float(residual),
                        int(iterations), list(history))
