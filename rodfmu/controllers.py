"""Step-size controllers: a constant step, and a PI controller on a local error estimate.

Both have the interface the :class:`~rodfmu.Simulation` uses:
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
