"""Step-size controllers: a constant step, and an adaptive one on a local error estimate.

Both laws have the interface :class:`StepController` uses (it adds the estimator's state,
the last accepted states): ``initial()`` → first step [s]; ``adaptive`` → whether an error
estimate is needed; ``adapt_step_size(h, err)`` → (accept, next step) for a step ``h``
whose scaled error norm is ``err`` (None when Newton failed).

The estimate (docs/accuracy.md, "The adaptive controller"): a Milne device on the states
alone. The third divided difference of the accepted y_{n+1}, y_n, y_{n−1}, y_{n−2} gives
y‴; a step of h adds C₃/σ(1) h³ y‴ to the global error (generalized-α's y-sequence is a
two-step method, :func:`rodfmu.core.generalized_alpha.error_constant`: −1/9 at ρ∞ = 0.5).
It reads no rates, so inconsistent initial rates cannot poison it; the start is two
backward-Euler steps (Simulation), after which the rates are derivatives. The step's error
is held to tol·(h/T)^θ, T the rod's time scale, θ = 1/3: between error per step (θ = 0,
global error ∝ tol^(2/3)) and error per unit step (θ = 1, ∝ tol), which was measured to
take 10–100× the steps where a sudden load leaves a lightly damped kHz ringing and to
ask per step for less than the Newton tolerance resolves; θ = 1/3 gives ∝ tol^(3/4).
Only κ and v are read: f is algebraic and ω nearly so (a tiny rotary inertia), index-2-like
components whose errors follow κ and v (index-2 DAE codes leave them out of the norm too).

The law is Söderlind's H211b digital filter (a PI controller; Söderlind, ACM TOMS 29, 2003)
with his smooth limiter 1 + atan(u − 1), and no increase right after a rejection.
"""
from __future__ import annotations

import math

import numpy as np

from .core.generalized_alpha import error_constant, history_error_norm

THETA = 1.0 / 3.0           # a step's error is held to tol·(h/T)^θ (docs/accuracy.md)
K = 3.0 - THETA             # so the error norm ∝ h^K
B = 4.0                     # H211b: β₁ = β₂ = 1/(b k), α₂ = 1/b
FACTOR_MIN = 0.2            # on a rejection, the step shrinks at most 5×
FACTOR_MAX = 2.0            # and grows at most 2× per accepted step
SAFETY = 0.9                # of the rejection's step
TARGET = 0.8                # the law aims at err = TARGET, not at the edge of acceptance
NOISE = 10.0                # the estimate's floor, in Newton tolerances (of varscale): what
                            # the third difference of four Newton answers may hold
CALIBRATION = 8.0           # error norm multiplier: error/rtol in [0.2, 6] (docs/accuracy.md)
START_FRACTION = 0.01       # first step ≤ START_FRACTION · √atol · T [s]: the backward-Euler
                            # start damps what a load switched on makes ring; with 0.1 that
                            # damping was the error (flapping start, rtol 1e-6: error/rtol 183
                            # at 0.5 s, 16 with 0.01; docs/accuracy.md)
SETTLE = 4                  # unchecked generalized-α steps after a start, while the spurious
                            # root's transient (×(α_m − 1)/α_m = −0.2 per step) decays


class ConstantStep:
    """Every step is ``dt``; the Newton-failure halving is the only change."""
    adaptive = False

    def __init__(self, dt: float):
        self.dt = dt

    def initial(self) -> float:
        return self.dt

    def adapt_step_size(self, h, err):
        return err is not None, (self.dt if err is not None else 0.5 * h)


class PIController:
    """Accept a step when its scaled error norm ``err ≤ 1``; choose the next by H211b.

    rtol, atol [1]: per component the tolerance is ``atol · scale + rtol · |y|``,
    with the characteristic scales of (κ, v) of the rod (simulation.characteristic_scales).
    dt0 [s]: the first step at most, smaller for a fine atol (the start's six unchecked
    steps take it: two backward-Euler steps, O(h²) once, and four of generalized-α);
    dt_min [s]: the run's floor; dt_max [s]: upper bound on every step; time_scale [s]: T
    of the tolerance tol·(h/T)^θ (the rod's √(m L⁴/EI)).
    """
    adaptive = True

    def __init__(self, rtol: float, atol: float, dt0: float, dt_max: float = math.inf,
                 time_scale: float = 1.0, dt_min: float = 0.0):
        self.rtol, self.atol, self.dt0, self.dt_max = rtol, atol, dt0, dt_max
        self.dt_min = dt_min
        self.time_scale = time_scale
        self._err_prev = 1.0
        self._rho_prev = 1.0       # the last accepted step's factor h_{n+1}/h_n
        self._rejected = False     # the last attempt was rejected: no increase next

    def initial(self) -> float:
        self._err_prev, self._rho_prev, self._rejected = 1.0, 1.0, False
        # the start's six unchecked steps take it: their error (two backward-Euler steps,
        # O(h²) once) within the tolerance
        start = max(START_FRACTION * math.sqrt(self.atol) * self.time_scale, self.dt_min)
        return min(self.dt0, self.dt_max, start)

    def adapt_step_size(self, h, err):
        if err is None:                                  # Newton failed: halve
            self._rejected = True
            return False, 0.5 * h
        if err > 1.0:
            self._rejected = True
            return False, h * max(FACTOR_MIN, SAFETY * err ** (-1.0 / K))
        if err == 0.0:                                   # not estimated: keep the step
            self._rejected = False
            return True, min(h, self.dt_max)
        err = max(err, 1e-10)
        u = ((err / TARGET) * (self._err_prev / TARGET)) ** (-1.0 / (B * K)) \
            * self._rho_prev ** (-1.0 / B)
        rho = min(FACTOR_MAX, 1.0 + math.atan(u - 1.0))
        if self._rejected:
            rho = min(rho, 1.0)
        self._err_prev, self._rho_prev, self._rejected = err, rho, False
        return True, min(h * rho, self.dt_max)


class StepController:
    """The step-size control of one simulation: a law (:class:`ConstantStep` or
    :class:`PIController`) and the state of its error estimator.

    Estimator state: ``y_hist`` (3, N+1, 12) the accepted states y_n, y_{n−1}, y_{n−2},
    ``h_hist`` (2,) [s] the steps between them, ``n_hist`` how many are filled (a
    backward-Euler start puts only its end in: its O(h²) error would show in the third
    difference as O(1/h)), ``dt_prev`` [s] the last accepted step (None before one),
    ``rates_trusted`` whether the estimate is active, ``dt_next`` [s] the step proposed next.
    """

    def __init__(self, numerics, shape, varscale, error_columns: int = 6,
                 time_scale: float = 1.0):
        if numerics.controller == "pi":
            self.law = PIController(numerics.rtol, numerics.atol, numerics.dt,
                                    numerics.dt_max if numerics.dt_max > 0 else math.inf,
                                    time_scale, numerics.dt * numerics.min_dt_ratio)
            self.c_err = CALIBRATION * error_constant(numerics.rho_inf)
            self.noise = NOISE * numerics.newton_tol
        else:
            self.law = ConstantStep(numerics.dt)
            self.c_err = self.noise = 0.0
        self.adaptive = self.law.adaptive
        self.varscale = varscale
        self.error_columns = error_columns          # κ, v: the differential unknowns
        self.y_hist = np.zeros((3,) + tuple(shape)) if self.adaptive else np.zeros((3, 0, 0))
        self.h_hist = np.zeros(2)
        self.n_hist = 0
        self.n_checked = 0                          # accepted steps that were estimated
        self.n_settle = 0                           # unchecked steps still to take
        self.dt_prev = None
        self.rates_trusted = False
        self.dt_next = self.law.initial()

    def error_norm(self, yd_n, yd_new, y_new, dt) -> float:
        """Scaled error-per-unit-step norm of a step of ``dt`` [s] to ``y_new`` (0 when the
        law needs none or the history has fewer than three states; the rates are not read)."""
        if not self.adaptive or self.n_hist < 3:
            return 0.0
        yh = self.y_hist
        return history_error_norm(y_new, yh[0], yh[1], yh[2], dt, self.h_hist[0],
                                  self.h_hist[1], self.c_err, self.law.time_scale, THETA,
                                  self.noise, self.varscale, self.law.rtol, self.law.atol,
                                  self.error_columns)

    def adapt_step_size(self, h, err):
        """(accept, next step [s]) for a step ``h`` [s] of scaled error ``err`` (None: Newton
        failed). A step refused by the first estimates after a start restarts the estimator
        at y_n: its older states, taken at the start's unchecked (too long) steps, would
        keep the third difference large at any new step."""
        accept, h_next = self.law.adapt_step_size(h, err)
        if not accept and err is not None and self.adaptive and self.n_checked == 0:
            self.n_hist = min(self.n_hist, 1)
            self.n_settle = SETTLE
            self.rates_trusted = False
        return accept, h_next

    def accepted(self, y_n, y_new, dt, from_backward_euler: bool) -> None:
        """Book an accepted step of ``dt`` [s] from ``y_n`` to ``y_new``."""
        if not self.adaptive:
            return
        if self.n_hist == 3:
            self.n_checked += 1
        if from_backward_euler:
            self.n_hist = self.n_checked = 0
            self.n_settle = SETTLE
        elif self.n_settle > 0:           # still settling: the history starts later
            self.n_settle -= 1
            self.n_hist = 0
        elif self.n_hist == 0:            # a history that starts here (given rates)
            self.y_hist[0] = y_n
            self.n_hist = 1
        if self.n_hist > 0:
            self.y_hist[2], self.y_hist[1] = self.y_hist[1], self.y_hist[0]
            self.h_hist[1], self.h_hist[0] = self.h_hist[0], dt
        self.y_hist[0] = y_new
        self.n_hist = min(self.n_hist + 1, 3)
        self.dt_prev = dt
        self.rates_trusted = self.n_hist == 3

    def propose(self, h_next, clipped: bool) -> None:
        """Take ``h_next`` [s] as the next step, unless the step was shortened to land on a
        time (``clipped``) and the law proposes more than before."""
        if not clipped or h_next < self.dt_next:
            self.dt_next = h_next

    def state(self) -> dict:
        law = self.law
        return {"y_hist": self.y_hist.copy(), "h_hist": self.h_hist.copy(),
                "n_hist": self.n_hist, "n_checked": self.n_checked,
                "n_settle": self.n_settle, "dt_prev": self.dt_prev,
                "rates_trusted": self.rates_trusted, "dt_next": self.dt_next,
                "err_prev": getattr(law, "_err_prev", 1.0),
                "rho_prev": getattr(law, "_rho_prev", 1.0),
                "rejected": getattr(law, "_rejected", False)}

    def restore(self, st: dict) -> None:
        self.y_hist[:], self.h_hist[:] = st["y_hist"], st["h_hist"]
        self.n_hist, self.n_checked = int(st["n_hist"]), int(st["n_checked"])
        self.n_settle = int(st["n_settle"])
        self.dt_prev, self.rates_trusted = st["dt_prev"], st["rates_trusted"]
        self.dt_next = st["dt_next"]
        if self.adaptive:
            self.law._err_prev, self.law._rho_prev = st["err_prev"], st["rho_prev"]
            self.law._rejected = st["rejected"]
