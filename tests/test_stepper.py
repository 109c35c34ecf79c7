"""The stepper's time discretisation on model problems with exact solutions.

:class:`rodfmu.stepper.TimeScheme` (the generalized-α coefficients, the predictor, the rate
update and the backward-Euler start rule) is run here on linear systems ``M ẏ + K y = 0``
whose residual is written in the test from the method's definition (Jansen, Whiting &
Hulbert 2000):

    M [α_m ẏ_{n+1} + (1 − α_m) ẏ_n] + K [α_f y_{n+1} + (1 − α_f) y_n] = 0,

with α_m = 1 − a_m, α_f = 1 − a_k from the scheme's coefficients and ẏ_{n+1} from its rate
update. Oracles: the exact solutions of an undamped oscillator and of a stiff linear system
(observed order 2), and the limit ρ∞ of the spectral radius of the amplification matrix.
Then the rod's :class:`rodfmu.stepper.Stepper` itself: a step it refuses leaves the state
alone, and a failed error test is reported as such.
"""
import math

import numpy as np
import pytest

from rodfmu import Loads, Numerics, Perturbation, Scene, Simulation, SolverError
from rodfmu.stepper import TimeScheme

OMEGA = 2.0 * math.pi            # [rad/s] the oscillator: ẍ = −ω² x, x(0) = 1, ẋ(0) = 0
RHOS = (0.0, 0.3, 0.5, 0.8, 1.0)


def linear_step(scheme, M, K, y, yd, dt):
    """One step of ``M ẏ + K y = 0`` with the scheme's coefficients, predictor and rate update:
    Newton from the predictor, its Jacobian from residual differences (exact: linear)."""
    coef = scheme.coefficients(dt)
    alpha_m, alpha_f = 1.0 - coef[2], 1.0 - coef[3]

    def residual(y1):
        yd1 = np.empty_like(y)
        scheme.rates(y1, y, yd, coef, yd1)
        return (M @ (alpha_m * yd1[0] + (1.0 - alpha_m) * yd[0])
                + K @ (alpha_f * y1[0] + (1.0 - alpha_f) * y[0]))

    y1 = np.empty_like(y)
    scheme.predict(y, yd, dt, y1)
    r0 = residual(y1)
    J = np.empty((y.shape[1], y.shape[1]))
    for j in range(y.shape[1]):
        e = y1.copy()
        e[0, j] += 1.0
        J[:, j] = residual(e) - r0
    y1[0] -= np.linalg.solve(J, r0)
    yd1 = np.empty_like(y)
    scheme.rates(y1, y, yd, coef, yd1)
    scheme.started()
    return y1, yd1


def oscillator(omega=OMEGA):
    """(M, K) of y = (x, v): ẋ − v = 0, v̇ + ω² x = 0."""
    return np.eye(2), np.array([[0.0, -1.0], [omega ** 2, 0.0]])


def integrate(rho_inf, n, M, K, y0, exact, T=1.0, euler=False):
    """Max error at T [s] after n steps; the initial rates exact, or unknown (zero) with a
    backward-Euler start."""
    scheme = TimeScheme(rho_inf, start_with_euler=euler)
    y = np.array([y0], dtype=float)
    yd = np.zeros_like(y) if euler else np.array([np.linalg.solve(M, -K @ y0)])
    for _ in range(n):
        y, yd = linear_step(scheme, M, K, y, yd, T / n)
    return float(np.abs(y[0] - exact(T)).max())


def observed_orders(errors):
    e = np.array(errors)
    return np.log2(e[:-1] / e[1:])


@pytest.mark.parametrize("rho_inf", RHOS)
@pytest.mark.parametrize("euler", [False, True], ids=["exact rates", "backward-Euler start"])
def test_oscillator_is_second_order(rho_inf, euler):
    """Also with unknown initial rates: one backward-Euler step keeps global order 2."""
    M, K = oscillator()
    exact = lambda t: np.array([math.cos(OMEGA * t), -OMEGA * math.sin(OMEGA * t)])
    errors = [integrate(rho_inf, n, M, K, [1.0, 0.0], exact, euler=euler)
              for n in (100, 200, 400)]
    assert np.all(np.abs(observed_orders(errors) - 2.0) < 0.05), errors


@pytest.mark.parametrize("rho_inf", RHOS)
def test_stiff_linear_system_is_second_order_on_its_slow_solution(rho_inf):
    """ẏ = A y, A = V diag(−1, −1e6) V⁻¹ (non-normal, coupled), started on the slow mode:
    y = e^{−t} V[:, 0]; dt ≫ 1e-6 s, far outside the stiff mode's resolution."""
    V = np.array([[1.0, 1.0], [0.3, 1.0]])
    A = V @ np.diag([-1.0, -1e6]) @ np.linalg.inv(V)
    slow = V[:, 0]
    exact = lambda t: math.exp(-t) * slow
    errors = [integrate(rho_inf, n, np.eye(2), -A, slow, exact) for n in (100, 200, 400)]
    assert np.all(np.abs(observed_orders(errors) - 2.0) < 0.05), errors


def amplification_radius(rho_inf, M, K, dt=1.0):
    """Spectral radius of the map (y_n, ẏ_n) -> (y_{n+1}, ẏ_{n+1}) of one step."""
    n = M.shape[0]
    A = np.empty((2 * n, 2 * n))
    for j in range(2 * n):
        z = np.zeros(2 * n)
        z[j] = 1.0
        y1, yd1 = linear_step(TimeScheme(rho_inf), M, K, z[None, :n].copy(),
                              z[None, n:].copy(), dt)
        A[:, j] = np.concatenate([y1[0], yd1[0]])
    return float(np.abs(np.linalg.eigvals(A)).max())


@pytest.mark.parametrize("rho_inf", RHOS)
@pytest.mark.parametrize("problem", ["oscillator", "decay"])
def test_spectral_radius_at_infinite_step_is_rho_inf(rho_inf, problem):
    """The radius at z = ω dt (or λ dt for the decay ẏ = −λ y) → ∞ tends to ρ∞, at least as
    fast as z^(-1/2): the rate of a double eigenvalue (a Jordan block: ρ∞ = 0, and the
    oscillator's pair ±iω) moved by an O(1/z) perturbation; distinct eigenvalues move as 1/z.

    Oracle: that rate, and the bound |radius − ρ∞| ≤ z^(-1/2) (at ρ∞ = 0 the radius is
    ρ∞ + (2z)^(-1/2) to leading order). z stays ≤ 1e6: beyond it the amplification matrix,
    built from residual differences of K ~ z², carries round-off of the size being measured.
    """
    zs = (1e2, 1e4, 1e6)

    def deviation(z):
        if problem == "oscillator":
            return abs(amplification_radius(rho_inf, *oscillator(z)) - rho_inf)
        return abs(amplification_radius(rho_inf, np.eye(1), np.array([[z]])) - rho_inf)

    d = np.array([deviation(z) for z in zs])
    assert np.all(d <= np.array(zs) ** -0.5), d
    if rho_inf == 1.0:              # the trapezoidal member: no numerical damping at all
        assert np.all(d < 1e-13), d
        return
    rates = np.log(d[:-1] / d[1:]) / np.log(zs[1] / zs[0])
    assert np.all(rates > 0.45), (d, rates)      # 0.500-0.520 (Jordan) or 1.000 (distinct)


def test_backward_euler_start_is_the_first_step_only():
    """The start rule: α_m = α_f = γ = 1 for the first step (c_rate = 1/dt, no ẏ_n), the ρ∞
    member after it."""
    scheme = TimeScheme(0.5, start_with_euler=True)
    np.testing.assert_array_equal(scheme.coefficients(0.1), [10.0, 0.0, 0.0, 0.0])
    scheme.started()
    a = scheme.alpha
    np.testing.assert_allclose(scheme.coefficients(0.1),
                               [1.0 / (a.gamma * 0.1), (1 - a.gamma) / a.gamma,
                                1 - a.alpha_m, 1 - a.alpha_f])


# --- the rod's stepper ------------------------------------------------------------------------
def _cantilever(**numerics):
    return Scene.with_ends("CF", loads=Loads(F=5.0), numerics=Numerics(N=8, dt=0.01, **numerics),
                           perturbation=Perturbation(amplitude=1.0, plane="out", duration=0.2))


def test_an_attempt_commits_nothing():
    """Stepper.attempt returns the solution of a step without touching the state it is given."""
    sim = Simulation(_cantilever())
    sim.advance_to(0.05)
    y, yd, t = sim.y.copy(), sim.yd.copy(), sim.t
    result = sim.stepper.attempt(sim.y, sim.yd, sim.t, 0.01)
    assert result.accepted and result.status == "converged" and result.iterations >= 1
    assert np.array_equal(sim.y, y) and np.array_equal(sim.yd, yd) and sim.t == t
    assert not np.array_equal(result.y, y)


def test_a_failed_error_test_reports_the_error_not_a_newton_residual():
    """A tolerance no step can meet (atol = 1e-14 with a Newton tolerance as fine, below
    which the estimate cannot see; floor dt/2): the SolverError says the local error test
    failed, carries the error norm and no Newton residual."""
    sim = Simulation(_cantilever(controller="pi", rtol=0.0, atol=1e-14, newton_tol=1e-14,
                                 min_dt_ratio=0.5))
    with pytest.raises(SolverError) as err:
        sim.advance_to(1.0)
    e = err.value
    assert e.test == "error" and e.error > 1.0 and math.isnan(e.residual)
    assert "local error test failed" in str(e) and "residual" not in str(e)
