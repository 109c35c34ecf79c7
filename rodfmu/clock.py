"""The time of a simulation: the exact sum of its steps, and the times it cannot resolve.

A float ``t += dt`` rounds at every step, and within one binade of t it rounds the same
way each time: the error grows with the step count (10⁹ steps of 1 ms from t = 0 end at
t = 1000000.0185 s, 18.5 steps late; measured, docs/reliability.md). :class:`Clock` keeps the sum as two
floats (hi, lo) with an error-free addition (Knuth's TwoSum), so the sum of the accepted
steps is exact as long as it fits in 106 bits: for steps of dt from t0, ``hi`` is
``fl(t0 + n dt)``, t rounded once, and the step count, not the sum of rounded additions,
defines t. ``Clock.t`` (= hi) is the time every part of rodfmu reads.

:func:`check_time_resolution` refuses a time at which the step cannot be resolved: a float
at t has a spacing ulp(t); a time where ``ulp(t) > dt · TIME_RESOLUTION`` would round
every step's end time (and the kick's and a driven end's argument) by more than that
fraction of a step, and at t = 10¹² s a step of 0.01 s is less than 100 ulps.
"""
from __future__ import annotations

import math

TIME_RESOLUTION = 2.0 ** -20     # largest ulp(t) allowed, as a fraction of the step dt [1]


def check_time_resolution(name: str, t: float, dt: float) -> float:
    """``t`` [s] if steps of ``dt`` [s] are resolved there (ulp(t) ≤ dt · TIME_RESOLUTION),
    else a ValueError naming ``name``, the spacing of floats at ``t`` and the largest time
    that resolves ``dt``."""
    spacing = math.ulp(abs(t))
    if spacing > dt * TIME_RESOLUTION:
        # ulp(t) = 2^(e − 52) on [2^e, 2^(e+1)): the binades below 2^(e+1) resolve dt
        largest = 2.0 ** (math.floor(52 + math.log2(dt * TIME_RESOLUTION)) + 1)
        raise ValueError(
            f"{name} = {t!r} s cannot resolve steps of dt = {dt:.6g} s: floats at that time "
            f"are {spacing:.3g} s apart, more than dt × {TIME_RESOLUTION:.3g} (the rod would "
            f"not move, or move on a rounded clock); use |{name}| < {largest:.4g} s (shift "
            "the time origin) or a longer numerics.dt")
    return t


class Clock:
    """Time [s] as the exact sum of accepted steps: ``t`` (hi) and its remainder ``lo``
    (|lo| ≤ ulp(t)/2)."""

    def __init__(self, t0: float):
        self.t = float(t0)
        self.lo = 0.0

    def advance(self, dt: float) -> float:
        """Add a step of ``dt`` [s] exactly (TwoSum, then renormalise); returns the new t."""
        s = self.t + dt
        bb = s - self.t
        err = (self.t - (s - bb)) + (dt - bb)
        lo = self.lo + err
        self.t = s + lo                  # hi + lo renormalised: hi is the sum rounded once
        self.lo = lo - (self.t - s)
        return self.t

    def land(self, t: float) -> None:
        """The step just taken was aimed at ``t`` [s]: the time is ``t`` exactly."""
        self.t, self.lo = float(t), 0.0

    def remaining(self, t: float) -> float:
        """``t`` − (the exact time) [s], rounded once."""
        return (t - self.t) - self.lo

    def state(self) -> dict:
        return {"t_lo": self.lo}

    def restore(self, st: dict) -> None:
        """The remainder ``t_lo`` [s] of a state (its ``t`` is the snapshot's own field)."""
        self.lo = float(st["t_lo"])
