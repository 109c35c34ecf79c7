"""The adaptive ('pi') step-size controller: its error constant, tolerance proportionality,
a start from inconsistent rates, step bounds, and its settings.

Oracles, none of them the controller's own numbers:

* generalized-α's error constant C₃/σ(1) against the trapezoidal rule's −1/12 (ρ∞ = 1) and
  against the global error a fixed step measures on ẏ = −y (exact solution e^−t);
* a linear oscillator ẍ = −x run by the controller itself (:class:`TimeScheme` steps, the
  residual written here, the controller's estimate and law) against its exact solution:
  the global error against rtol, its observed order (theory: tol^(2/(3 − θ)) = tol^(3/4));
* a mode switched on (ż = v, v̇ = −ω² z from rest, ωT = 50) after the start's six unchecked
  steps against its exact solution −cos ωt: within the tolerance;
* the kicked cantilever of the rod against a fixed step of dt = 5e-4 s (its own error
  ≈ 2e-7 in the same norm, below every tolerance tested).
"""
import math

import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Scene, Simulation
from rodfmu import controllers
from rodfmu.controllers import StepController
from rodfmu.core.generalized_alpha import error_constant
from rodfmu.stepper import TimeScheme


# --- the error constant -------------------------------------------------------------------------
def test_error_constant_of_the_trapezoidal_member_is_minus_one_twelfth():
    assert error_constant(1.0) == pytest.approx(-1.0 / 12.0, rel=1e-12)


def _linear_step(scheme, A, y, yd, h):
    """One step of ẏ = A y (columns 0, 1 of a (1, 12) state) with the scheme's coefficients
    and rate update, solved exactly: (1 − a_m) ẏ₁ + a_m ẏ₀ = A [(1 − a_k) y₁ + a_k y₀]."""
    c_rate, c_hist, a_m, a_k = scheme.coefficients(h)
    n = A.shape[0]
    lhs = (1.0 - a_m) * c_rate * np.eye(n) - (1.0 - a_k) * A
    rhs = ((1.0 - a_m) * c_rate * y[0, :n] + ((1.0 - a_m) * c_hist - a_m) * yd[0, :n]
           + a_k * A @ y[0, :n])
    y1 = y.copy()
    y1[0, :n] = np.linalg.solve(lhs, rhs)
    yd1 = np.empty_like(y)
    scheme.rates(y1, y, yd, (c_rate, c_hist, a_m, a_k), yd1)
    return y1, yd1


@pytest.mark.parametrize("rho_inf", [0.0, 0.5, 1.0])
def test_error_constant_is_the_growth_of_a_fixed_steps_global_error(rho_inf):
    """On ẏ = −y, y(0) = 1 (exact rates), the global error of a two-step method with
    normalised constant C grows as y(t) − y_n ≈ (a + C h² λ³ t) e^{λt} (e' = λ e + C h² y‴):
    a from the start (generalized-α's rates lag ẏ by O(h)), C h² λ³ per unit time after
    it. With λ = −1 the growth between t = 1 and 3 s, over h², must be −C."""
    A = np.array([[-1.0]])
    h = 1e-3
    scheme = TimeScheme(rho_inf)
    y = np.zeros((1, 12))
    y[0, 0] = 1.0
    yd = np.zeros_like(y)
    yd[0, 0] = -1.0
    scaled = {}
    for n in range(1, 3001):
        y, yd = _linear_step(scheme, A, y, yd, h)
        if n in (1000, 3000):
            t = n * h
            scaled[n] = (math.exp(-t) - y[0, 0]) * math.exp(t) / h ** 2
    growth = (scaled[3000] - scaled[1000]) / 2.0
    assert growth == pytest.approx(-error_constant(rho_inf), rel=0.01)


# --- the controller on an oscillator with an exact solution ------------------------------------
def _oscillator_run(tol, t_end=1.0, rho_inf=0.5):
    """ẋ = v, v̇ = −x from x = 1, v = 0 with zero (inconsistent) initial rates, stepped by the
    controller as Simulation steps the rod (two backward-Euler steps first). Returns (max
    error at t_end against cos/sin, accepted steps, rejected steps)."""
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    # numerics.dt caps the first step (the six unchecked start steps): 1e-4 T, or
    # START_FRACTION √tol T where that is shorter (tol < 1e-4)
    num = Numerics(N=4, dt=1e-4, controller="pi", rtol=tol, atol=tol, rho_inf=rho_inf)
    ctl = StepController(num, (1, 12), np.ones(12), error_columns=2, time_scale=1.0)
    scheme = TimeScheme(rho_inf, start_with_euler=2)
    y, yd = np.zeros((1, 12)), np.zeros((1, 12))
    y[0, 0] = 1.0
    t, steps, rejected = 0.0, 0, 0
    while t < t_end - 1e-12:
        h = min(ctl.dt_next, t_end - t)
        clipped = h < ctl.dt_next
        y1, yd1 = _linear_step(scheme, A, y, yd, h)
        accept, h_next = ctl.adapt_step_size(h, ctl.error_norm(yd, yd1, y1, h))
        if not accept:
            rejected += 1
            ctl.dt_next = h_next
            continue
        ctl.accepted(y, y1, h, scheme.start_with_euler)
        scheme.started()
        y, yd, t, steps = y1, yd1, t + h, steps + 1
        ctl.propose(h_next, clipped)
    error = max(abs(y[0, 0] - math.cos(t_end)), abs(y[0, 1] + math.sin(t_end)))
    return error, steps, rejected


def test_oscillator_error_is_proportional_to_the_tolerance_as_theory_says():
    """Global error ∝ tol^(2/(3 − θ)) (θ = 1/3: 3/4) for a step error held to tol·(h/T)^θ;
    over one time scale T (here 1 s) error/rtol in [0.1, 10], the band issue 19 asks for,
    from 1e-3 to 1e-7 (measured 0.60, 1.25, 2.36, 4.41, 8.21: at 1e-7 within 1.2× of the
    band's edge; over one period 2π T error/rtol grows further, as for any local error
    control: the error a tolerance allows grows with the run's length in T)."""
    tols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]
    runs = [_oscillator_run(t) for t in tols]
    errors = [r[0] for r in runs]
    slope = np.polyfit(np.log10(tols), np.log10(errors), 1)[0]
    theory = 2.0 / (3.0 - controllers.THETA)
    assert abs(slope - theory) < 0.1, (errors, slope)
    assert all(0.1 <= e / t <= 10.0 for e, t in zip(errors, tols)), errors
    assert all(r[2] <= 0.05 * r[1] for r in runs), runs          # few rejections


def _start_error(omega, tol):
    """ż = v, v̇ = −ω² z from z = −1, v = 0 with zero (inconsistent) rates (a mode that a load
    switched on makes ring; T = 1 s), through the start's six unchecked steps: the error
    against the exact z = −cos ωt, v = ω sin ωt (v scaled by ω) after them."""
    A = np.array([[0.0, 1.0], [-omega ** 2, 0.0]])
    scale = np.ones(12)
    scale[1] = omega
    num = Numerics(N=4, dt=1e-2, controller="pi", rtol=tol, atol=tol)
    ctl = StepController(num, (1, 12), scale, error_columns=2, time_scale=1.0)
    scheme = TimeScheme(0.5, start_with_euler=2)
    y, yd = np.zeros((1, 12)), np.zeros((1, 12))
    y[0, 0] = -1.0
    t = 0.0
    for _ in range(2 + controllers.SETTLE):
        h = ctl.dt_next
        y1, yd1 = _linear_step(scheme, A, y, yd, h)
        accept, h_next = ctl.adapt_step_size(h, ctl.error_norm(yd, yd1, y1, h))
        assert accept                                   # unchecked
        ctl.accepted(y, y1, h, scheme.start_with_euler)
        scheme.started()
        y, yd, t = y1, yd1, t + h
        ctl.propose(h_next, False)
    return max(abs(y[0, 0] + math.cos(omega * t)),
               abs(y[0, 1] - omega * math.sin(omega * t)) / omega)


@pytest.mark.parametrize("omega", [25.0, 50.0, 100.0])
@pytest.mark.parametrize("tol", [1e-4, 1e-6])
def test_the_start_errs_on_a_mode_switched_on_as_backward_euler_does(omega, tol):
    """Each backward-Euler step damps a mode of frequency ω by ≈ (ωh)²/2, and the start's
    steps are h = START_FRACTION √atol T: after it the mode is off by
    ≈ 2 · (ωh)²/2 = (START_FRACTION ω T)² tol, whatever the tolerance. So the start leaves a
    mode within the tolerance up to ω T ≈ 1 / START_FRACTION (100); faster ringing starts
    above it and is left to generalized-α's damping (measured 0.064, 0.26, 1.03 tol at
    ω T = 25, 50, 100; with the previous START_FRACTION = 0.1, 26 tol at ω T = 50)."""
    predicted = (controllers.START_FRACTION * omega) ** 2
    assert 0.8 < _start_error(omega, tol) / tol / predicted < 1.25


# --- the rod ------------------------------------------------------------------------------------
def _cantilever(numerics, t_end=4.0):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            numerics=numerics, t_end=t_end,
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5),
                            outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene)
    sim.run()
    return sim


def _state_error(sim, y_ref):
    """RMS over nodes and the κ, v columns of |y − y_ref| / (scale + |y_ref|)."""
    scale = sim.model.varscale[:6]
    return float(np.sqrt(np.mean(((sim.y - y_ref)[:, :6] / (scale + np.abs(y_ref[:, :6]))) ** 2)))


@pytest.fixture(scope="module")
def reference():
    return _cantilever(Numerics(N=16, dt=5e-4)).y.copy()


def test_rod_error_follows_the_tolerance(reference):
    """The kicked cantilever: error/rtol in [0.1, 10] and observed order within 0.15 of
    theory's 3/4 (measured: error/rtol 0.21, 0.44, 0.95, 1.8 for tol = 1e-2 … 1e-5)."""
    tols = [1e-2, 1e-3, 1e-4, 1e-5]
    errors = [_state_error(_cantilever(Numerics(N=16, dt=1e-2, controller="pi", rtol=t,
                                                atol=t)), reference) for t in tols]
    slope = np.polyfit(np.log10(tols), np.log10(errors), 1)[0]
    assert abs(slope - 2.0 / (3.0 - controllers.THETA)) < 0.15, (errors, slope)
    assert all(0.1 <= e / t <= 10.0 for e, t in zip(errors, tols)), errors


def test_given_rates_do_not_change_an_adaptive_run():
    """The start is two backward-Euler steps and the estimate reads states only: zero,
    absent or wrong initial rates give the same run, to the Newton tolerance (wrong rates
    only move the first predictor; the old estimate refused every step from zero rates
    under a load switched on)."""
    from rodfmu.base_state import base_state
    bs = base_state("FF", 0.3, N=8, cache=None)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0), t_end=0.05,
                     numerics=Numerics(N=8, dt=1e-3, controller="pi", rtol=1e-4, atol=1e-4))
    ends, steps = [], []
    for rates in (None, np.zeros_like(bs.state), np.full_like(bs.state, 3.0)):
        sim = Simulation(scene, state=bs.state, rates=rates)
        sim.run()
        ends.append(sim.y.copy())
        steps.append(sim.n_steps)
    assert np.array_equal(ends[0], ends[1])
    scale = sim.model.varscale
    assert np.abs((ends[2] - ends[0]) / scale).max() < 1e-8 and steps[2] == steps[0]


def test_completes_from_zero_rates_under_a_sudden_load():
    """rtol = atol = 1e-5 from a base state with zero rates and F = 25 N/m switched on (the
    old estimate refused every step at t = 1e-3 s from rtol 3e-5 on, N = 32). At 1e-6 and
    1e-7 the kHz ringing the sudden load excites must be resolved: over a budget of 1e5
    steps at N = 24 to 64 (docs/accuracy.md; N = 8 was refused at the step floor with the
    previous start, not measured with this one)."""
    from rodfmu.base_state import base_state
    bs = base_state("FF", 0.3, N=8, cache=None)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0), t_end=0.05,
                     numerics=Numerics(N=8, dt=1e-3, controller="pi", rtol=1e-5, atol=1e-5),
                     outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    sim.run()
    assert sim.t == pytest.approx(0.05)
    assert sim.support_error < 1e-8                  # the far clamp held all along


def test_dt_max_bounds_every_step():
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0), t_end=2.0,
                            numerics=Numerics(N=8, dt=1e-3, controller="pi", rtol=1e-2,
                                              atol=1e-2, dt_max=0.05),
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5))
    sim = Simulation(scene)
    sim.run()
    t = sim.results["t"]
    assert np.diff(t).max() <= 0.05 + 1e-12
    assert t[-1] == pytest.approx(2.0, abs=1e-12)      # lands on t_end exactly


@pytest.mark.parametrize("field, value", [("controller", "rk45"), ("rtol", -1.0), ("atol", 0.0),
                                          ("dt_max", -0.1), ("rtol", float("nan"))])
def test_bad_controller_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=f"numerics.{field}"):
        Numerics(**{field: value})
