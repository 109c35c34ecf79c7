"""Step-size controllers: a constant step, and a PI controller on a local error estimate.

Both laws have the interface :class:`StepController` uses (it adds the estimator's
state: the rates one step back):
``initial()`` → first step [s]; ``adaptive`` → whether an error estimate is needed;
``adapt_step_size(h, err)`` → (accept, next step) for a step ``h`` whose scaled
error norm is ``err`` (None when Newton failed).

The error estimate (:func:`rodfmu.core.generalized_alpha.local_error_norm`) is the
trapezoidal rule's leading term ``dt³ y'''/12`` with ``y'''`` from divided
differences of the rates of the last two steps; generalized-α's error constant
differs from 1/12 by an O(1) factor that depends on ρ∞, which a tolerance
absorbs. Second-order method, so the exponents use k = p + 1 = 3
(Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.4; Gustafsson's PI gains).
"""
from __future__ import annotations

import math

import numpy as np

from .core.generalized_alpha import local_error_norm

SAFETY = 0.9
FACTOR_MIN = 0.2
FACTOR_MAX = 5.0
K = 3                      # error exponent: local error ∝ dt³
BETA_I = 0.7 / K           # integral gain
BETA_P = 0.4 / K           # proportional gain (on the previous error)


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
    """Accept a step when its scaled error norm ``err ≤ 1``; choose the next by a PI law.

    rtol, atol [1]: per component the tolerance is ``atol · scale + rtol · |y|``,
    with the characteristic scales of (κ, v, ω) of the rod (simulation.characteristic_scales).
    dt0 [s]: first step; dt_max [s]: upper bound on every step.
    """
    adaptive = True

    def __init__(self, rtol: float, atol: float, dt0: float, dt_max: float = math.inf):
        self.rtol, self.atol, self.dt0, self.dt_max = rtol, atol, dt0, dt_max
        self._err_prev = 1.0

    def initial(self) -> float:
        self._err_prev = 1.0
        return min(self.dt0, self.dt_max)

    def adapt_step_size(self, h, err):
        if err is None:                                  # Newton failed: halve
            return False, 0.5 * h
        if err <= 1.0:
            err = max(err, 1e-10)
            factor = SAFETY * err ** -BETA_I * self._err_prev ** BETA_P
            self._err_prev = err
            return True, min(h * min(FACTOR_MAX, max(FACTOR_MIN, factor)), self.dt_max)
        return False, h * max(FACTOR_MIN, SAFETY * err ** (-1.0 / K))


class StepController:
    """The step-size control of one simulation: a law (:class:`ConstantStep` or
    :class:`PIController`) and the state of its error estimator.

    Estimator state: ``yd_prev`` (N+1, 12) the rates one step back, ``dt_prev`` [s] the step
    before (None until two steps of rates are the integrator's own), ``rates_trusted``
    whether the current rates are, and ``dt_next`` [s] the step proposed next.
    """

    def __init__(self, numerics, shape, varscale, error_columns: int):
        if numerics.controller == "pi":
            self.law = PIController(numerics.rtol, numerics.atol, numerics.dt,
                                    numerics.dt_max if numerics.dt_max > 0 else math.inf)
        else:
            self.law = ConstantStep(numerics.dt)
        self.adaptive = self.law.adaptive
        self.varscale = varscale
        self.error_columns = error_columns          # κ, v (, ω): the differential unknowns
        self.yd_prev = np.zeros(shape)
        self.dt_prev = None
        self.rates_trusted = False                  # given or zero initial rates may not fit
        self.dt_next = self.law.initial()

    def error_norm(self, yd_n, yd_new, y_new, dt) -> float:
        """Scaled local error norm of a step of ``dt`` [s] from rates ``yd_n`` to ``yd_new``
        (0 when the law needs none or the estimator has no history yet)."""
        if not self.adaptive or self.dt_prev is None:
            return 0.0
        return local_error_norm(self.yd_prev, yd_n, yd_new, self.dt_prev, dt, y_new,
                                self.varscale, self.law.rtol, self.law.atol, self.error_columns)

    def adapt_step_size(self, h, err):
        """(accept, next step [s]) for a step ``h`` [s] of scaled error ``err`` (None: Newton
        failed)."""
        return self.law.adapt_step_size(h, err)

    def accepted(self, yd_n, dt, from_backward_euler: bool) -> None:
        """Book an accepted step of ``dt`` [s] that started from rates ``yd_n``."""
        if not self.adaptive:
            return
        self.yd_prev[:] = yd_n
        # the error estimate needs ẏ at both ends of the previous step from generalized-α
        # itself: initial rates (given, or zero while a load is switched on) and the rates of
        # a backward-Euler start are not, and would make the estimate refuse every step
        self.dt_prev = dt if self.rates_trusted else None
        self.rates_trusted = not from_backward_euler

    def propose(self, h_next, clipped: bool) -> None:
        """Take ``h_next`` [s] as the next step, unless the step was shortened to land on a
        time (``clipped``) and the law proposes more than before."""
        if not clipped or h_next < self.dt_next:
            self.dt_next = h_next

    def state(self) -> dict:
        return {"yd_prev": self.yd_prev.copy(), "dt_prev": self.dt_prev,
                "rates_trusted": self.rates_trusted, "dt_next": self.dt_next,
                "err_prev": getattr(self.law, "_err_prev", 1.0)}

    def restore(self, st: dict) -> None:
        self.yd_prev[:] = st["yd_prev"]
        self.dt_prev, self.rates_trusted = st["dt_prev"], st["rates_trusted"]
        self.dt_next = st["dt_next"]
        if hasattr(self.law, "_err_prev"):
            self.law._err_prev = st["err_prev"]
