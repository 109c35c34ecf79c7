"""How a run stops: the budgets of one call and the errors a simulation raises.

Budgets (in the spirit of CVODE's mxstep): every call of ``Simulation.advance_to``/``run``
is bounded in steps, node-steps and recorded bytes; :func:`work_estimate` is the one rule
for ``Simulation``, ``rodfmu run`` and ``rodfmu validate``. All names here are importable
from :mod:`rodfmu.simulation` too.
"""
from __future__ import annotations

import math
import numbers
from typing import Optional

import numpy as np

MAX_STEPS_PER_CALL = 1_000_000      # internal steps one advance_to/run may take (max_steps=)
MAX_WORK_PER_CALL = 1e10            # steps × (N + 1) nodes one call may take
MAX_RECORD_BYTES = 2 ** 30          # memory the recorded samples of one Simulation may hold
SAMPLE_OVERHEAD = 112               # bytes of a numpy array object around a recorded value


class SolverError(RuntimeError):
    """A step failed even at the smallest allowed step. The message says what to change.

    Attributes: ``t`` [s] the time the failed step would have reached; ``test`` which test
    failed: 'newton' (Newton did not converge), 'error' (Newton converged but the local
    error test of the 'pi' controller failed) or 'budget'; ``status`` Newton's status text
    (or 'error', 'budget'); ``residual``, ``update`` [1] Newton's last scaled residual and
    update (NaN unless ``test == 'newton'``); ``error`` [1] the scaled local error norm (NaN
    unless ``test == 'error'``); ``iterations`` Newton's iterations in that step.
    """

    def __init__(self, message, t, residual=math.nan, status="", *, test="newton",
                 update=math.nan, error=math.nan, iterations=0):
        super().__init__(message)
        self.t = t
        self.test = test
        self.status = status
        self.residual = residual
        self.update = update
        self.error = error
        self.iterations = iterations


class BudgetError(SolverError):
    """A call would exceed (or did exceed) its step, work or recording budget; the message
    gives the numbers and what to change. Raised before any step when the estimate is over
    budget, else at a step boundary: the state is that of the last accepted step."""

    def __init__(self, message, t):
        super().__init__(message, t=t, status="budget", test="budget")


class Interrupted(RuntimeError):
    """:meth:`Simulation.request_stop` was called (a signal, a timeout): the run stopped at
    a step boundary, so the state is that of the last accepted step at time ``t``."""

    def __init__(self, message, t):
        super().__init__(message)
        self.t = t


def sample_bytes(scene) -> int:
    """Bytes one recorded sample of ``scene`` holds, from the outputs it asks for (an
    estimate for :func:`work_estimate` before a Simulation exists)."""
    o, nodes = scene.outputs, scene.numerics.N + 1
    sizes = [1, 1, 1]                                    # t, newton_iterations, step_rejections
    # E_bend, E_twist, E_strain, E_kin, E_kin_rot, the five W_*, E_balance
    sizes += [1] * 11 if o.energies else []
    sizes += [1] if o.omega3_mid else []
    sizes += [3] if o.kinematics else []
    sizes += [3] * 4 if o.end_loads else []
    sizes += [3] if o.follower_moment else []
    sizes += [3 * nodes, 4 * nodes] if o.shape else []
    sizes += [12 * nodes] if o.state else []
    return sum(8 * n + SAMPLE_OVERHEAD for n in sizes)


def work_estimate(scene, t0: float, t1: float, dt: Optional[float] = None,
                  max_steps: Optional[int] = None,
                  bytes_per_sample: Optional[float] = None) -> dict:
    """Steps, node-steps and recording bytes to go from ``t0`` to ``t1`` [s] with steps of
    ``dt`` (default ``numerics.dt``); raises :class:`BudgetError` if over budget.

    The one rule for ``Simulation.advance_to``/``run``, ``rodfmu run`` and ``rodfmu validate``.
    """
    dt = scene.numerics.dt if dt is None else dt
    if bytes_per_sample is None:
        bytes_per_sample = sample_bytes(scene)
    limit = MAX_STEPS_PER_CALL if max_steps is None else max_steps
    span = max(0.0, t1 - t0)
    steps = span / dt if span > 0 else 0.0
    nodes = scene.numerics.N + 1
    work = steps * nodes
    samples = steps / scene.outputs.every
    est = {"steps": steps, "work": work, "record_bytes": samples * bytes_per_sample}
    where = (f"going from t = {t0:.6g} s to t = {t1:.6g} s with steps of {dt:.3g} s needs "
             f"{steps:.3g} steps")
    if steps > limit:
        raise BudgetError(f"{where}, more than the budget of one call, max_steps = {limit:.6g} "
                          "(rodfmu.simulation.MAX_STEPS_PER_CALL): shorten t_end, lengthen "
                          "numerics.dt, or pass max_steps= to advance_to/run", t=t0)
    if max_steps is None and work > MAX_WORK_PER_CALL:
        raise BudgetError(f"{where} × {nodes} nodes = {work:.3g} node-steps, more than the "
                          f"budget of one call, {MAX_WORK_PER_CALL:.3g} "
                          "(rodfmu.simulation.MAX_WORK_PER_CALL): shorten t_end, lower "
                          "numerics.N, or pass max_steps= to advance_to/run", t=t0)
    if est["record_bytes"] > MAX_RECORD_BYTES:
        raise BudgetError(f"{where}; recording every {scene.outputs.every} steps would hold "
                          f"{est['record_bytes'] / 2 ** 20:.4g} MiB of samples, more than "
                          f"{MAX_RECORD_BYTES / 2 ** 20:.4g} MiB "
                          "(rodfmu.simulation.MAX_RECORD_BYTES): raise outputs.every or turn "
                          "outputs off (outputs.shape is the large one)", t=t0)
    return est


def finite_time(name: str, value) -> float:
    """A time [s] argument as a finite float, or a ValueError naming it (a string or a bool
    is not a time: ``float('1')`` would accept what the caller did not mean)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.number)):
        raise ValueError(f"{name} must be a number [s], got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a number [s], got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite [s], got {value!r}")
    return value
