"""The bookkeeping both orbit solvers share: one Newton iteration's record and the stop test.

Newton stops when the scaled residual and the scaled update are both at most ``tol``, or,
when only the update is above ``tol``, when the residual is at its own round-off level
(:func:`round_off_level`): then the update is that round-off amplified by the Jacobian's
condition (a branch near a bifurcation has an almost singular one), and no further
iteration can reduce either. A residual that stagnates far above its round-off is no such
case: Newton goes on and fails with the residual, the update and the round-off level.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

ROUND_OFF_ULPS = 4.0      # each state component moves by up to this many ulps per sample
ROUND_OFF_SAMPLES = 3     # perturbed re-evaluations per estimate
ROUND_OFF_FACTOR = 10.0   # a residual within this factor of the spread is round-off (the spread
                          # of 3 samples is a lower estimate of the noise's range)


def round_off_level(residual_of: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                    size: float, seed: int = 0) -> float:
    """The round-off level of a scaled residual at ``x`` (same scaling as the solver's:
    max |r| / ``size``): the largest change of ``residual_of(x)`` when every nonzero
    component of ``x`` moves by up to :data:`ROUND_OFF_ULPS` ulps (:data:`ROUND_OFF_SAMPLES`
    draws, fixed ``seed``). Exact zeros stay zero, so a planar state stays planar.
    Dimensionless, like the residual."""
    rng = np.random.default_rng(seed)
    r0 = np.asarray(residual_of(x))
    spread = 0.0
    for _ in range(ROUND_OFF_SAMPLES):
        u = rng.uniform(-1.0, 1.0, np.shape(x))
        xk = x * (1.0 + ROUND_OFF_ULPS * np.finfo(float).eps * u)
        spread = max(spread, float(np.abs(np.asarray(residual_of(xk)) - r0).max()))
    return spread / size


def stop_test(history: list, progress: bool, iteration: int, residual: float, update: float,
              tol: float, unknown: str, value: float, unit: str,
              round_off: Callable[[], float]) -> Optional[str]:
    """Append one iteration to ``history`` (and print it with ``progress``) and say whether
    Newton stops: "converged" (residual and update ≤ ``tol``: take the update), "round-off"
    (residual ≤ ``tol`` and ≤ :data:`ROUND_OFF_FACTOR` × ``round_off()``, the update is
    noise: keep the iterate whose residual this is), or None (iterate on). ``round_off`` is
    called only when the update alone is above ``tol``; its value goes into the record."""
    entry = {"iteration": iteration, "residual": residual, "update": update, unknown: value}
    history.append(entry)
    outcome = None
    if residual <= tol and update <= tol:
        outcome = "converged"
    elif residual <= tol:
        entry["round_off"] = level = round_off()
        if residual <= ROUND_OFF_FACTOR * level:
            outcome = "round-off"
    if progress:
        extra = f", round-off {entry['round_off']:.3e}" if "round_off" in entry else ""
        print(f"  Newton {iteration}: residual {residual:.3e}, update {update:.3e}{extra}, "
              f"{unknown} = {value:.10g} {unit}" + (f" ({outcome})" if outcome else ""))
    return outcome


def not_converged(what: str, max_iter: int, history: list) -> RuntimeError:
    """The failure of a Newton run whose last record is ``history[-1]``: residual, update and,
    if it was measured, the residual's round-off level."""
    last = history[-1]
    level = (f"; the residual's round-off level is {last['round_off']:.3g}, so this is not "
             "stagnation at round-off") if "round_off" in last else ""
    return RuntimeError(f"{what}: Newton did not converge in {max_iter} iterations "
                        f"(residual {last['residual']:.3g}, update {last['update']:.3g}{level})")
