"""The implicit midpoint scheme, ``Numerics(scheme="midpoint")``.

The rod's energy E = ½ Σ ds (κ̄·B κ̄ + m v̄·v̄ + ω̄·I_m ω̄) is a quadratic form of the cell means,
and with the box rows the semi-discrete system satisfies dE/dt = P exactly (P: the power of
the loads, the drag and the ends). The midpoint rule keeps both facts over a step:
E(y₁) − E(y₀) = ½ (y₁ − y₀)·∇E(y₀) + ½ (y₁ − y₀)·∇E(y₁) = dt P(y_m) for a quadratic E, with
every row held at y_m = (y₀ + y₁)/2. The oracles:

1. conservation law: no drag, no loads, a clamped–free rod bent, twisted and moving in 3D
   with twist waves far faster than the step: E stays constant to the Newton tolerance over
   hundreds of steps of 5 torsional periods each, where the trapezoidal rule (generalized-α,
   ρ∞ = 1) gains or loses energy by orders of magnitude at the same step;
2. balance law: with Morison drag, a follower force and a kick, E − E0 − ΣW = 0 to the Newton
   tolerance (the work is integrated with the powers at the midpoint, as the scheme sees them);
3. order: the observed order in dt of the outputs users read is 2;
4. linear vibration: the first cantilever frequency is the Euler–Bernoulli value times the
   midpoint rule's dispersion factor 2 atan(ω dt/2)/(ω dt);
5. a held far end: the twisted swirl stays a rotating wave (constant kinetic energy).
"""
import math

import numpy as np
import pytest

from rodfmu import (Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation,
                    SolverError)
from rodfmu.errors import ParameterError

ROD = Rod()
OMEGA_T = math.pi / (2 * ROD.L) * math.sqrt(ROD.GJ / ROD.rotary_inertia[2])   # [rad/s]
FIRST_STEP = 1e-6      # [s] a tiny first step finds the internal force f the state leaves open


def _bent_twisted_moving(N, K=0.3, W=300.0, V=1.0):
    """Clamped–free rod at t = 0: bending κ1, κ2 and twist κ3 vanishing at the free end
    (amplitude K [1/m]), a twist-rate wave ω3 = W sin(qs) [rad/s] (torsional energy about the
    bending energy), a 3D bending rate (ω1, ω2 ∝ V [m/s]), q = π/(2L). The velocity is
    integrated from ω through the box rows of eq. (3), (v_{k+1} − v_k)/ds + κ̄ × v̄ = ω̄ × e3,
    so that the constraint holds exactly at t = 0."""
    L = ROD.L
    s = np.linspace(0.0, L, N + 1)
    ds, q = L / N, math.pi / (2 * L)
    y = np.zeros((N + 1, 12))
    y[:, 0] = K * np.cos(q * s)
    y[:, 1] = 0.5 * K * np.cos(3 * q * s)
    y[:, 2] = 0.2 * K * np.cos(q * s)
    y[:, 6] = -V * q * np.sin(3 * q * s)
    y[:, 7] = V * q * np.sin(q * s)
    y[:, 8] = W * np.sin(q * s)
    e3 = np.array([0.0, 0.0, 1.0])

    def hat(a):
        return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])

    for k in range(N):
        kb = 0.5 * (y[k, 0:3] + y[k + 1, 0:3])
        wb = 0.5 * (y[k, 6:9] + y[k + 1, 6:9])
        rhs = (np.eye(3) / ds - 0.5 * hat(kb)) @ y[k, 3:6] + np.cross(wb, e3)
        y[k + 1, 3:6] = np.linalg.solve(np.eye(3) / ds + 0.5 * hat(kb), rhs)
    return y


def _energies(scheme, dt, t_end, N=16):
    """E_strain + E_kin [J] after each step of the conservative scene; stops at a SolverError."""
    scene = Scene.with_ends("CF", fluid=Fluid(drag="none"), rotary_inertia=True,
                            numerics=Numerics(N=N, dt=dt, rho_inf=1.0, scheme=scheme),
                            outputs=Outputs(end_loads=False, omega3_mid=False))
    sim = Simulation(scene, state=_bent_twisted_moving(N))
    sim.step(FIRST_STEP)
    e = [sim.outputs()["E_strain"] + sim.outputs()["E_kin"]]
    try:
        while sim.t < t_end - 1e-9:
            sim.step(dt)
            out = sim.outputs()
            e.append(out["E_strain"] + out["E_kin"])
    except SolverError:
        pass
    return np.array(e), sim


def test_energy_is_conserved_with_steps_of_five_torsional_periods():
    dt = 0.05                                           # ω_t dt = 31: 5 torsional periods
    assert OMEGA_T * dt > 30.0
    e, sim = _energies("midpoint", dt, 10.0)
    assert sim.t == pytest.approx(10.0) and len(e) >= 200
    drift = np.abs(e / e[0] - 1.0).max()
    assert drift < sim.scene.numerics.newton_tol, drift        # measured 4e-16
    # the trapezoidal rule at the same step: the energy jumps by far more than 10 % within 1 s
    # (measured −34 % at 0.5 s, ×15 at 1 s, Newton fails at 1.76 s)
    e_ga, _ = _energies("generalized-alpha", dt, 1.0)
    assert np.abs(e_ga / e_ga[0] - 1.0).max() > 0.1


def _kicked(dt, scheme="midpoint", t_end=2.0):
    """Cantilever with Morison drag and a follower force, kicked out of plane by a 2 N/m
    pulse (tip rotation ≈ 20°): the scene of tests/test_convergence_order.py."""
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            numerics=Numerics(N=16, dt=dt, scheme=scheme),
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5),
                            t_end=t_end)
    sim = Simulation(scene)
    res = sim.run()
    return sim, res


def test_energy_balance_with_drag_follower_force_and_kick_is_exact():
    sim, res = _kicked(0.02, t_end=3.0)
    assert abs(res["W_drag"][-1]) > 1.0 and abs(res["W_applied"][-1]) > 1.0
    scale = abs(res["W_drag"][-1]) + abs(res["W_applied"][-1]) + abs(res["W_follower"][-1])
    worst = np.abs(res["E_balance"]).max() / scale
    assert worst < sim.scene.numerics.newton_tol, worst           # measured 1e-15


def test_order_two_in_time():
    values = []
    for dt in (0.02, 0.01, 0.005):
        out = _kicked(dt)[0].outputs()
        values.append([out["r_mid"][1], out["r_mid"][2], out["E_strain"], out["E_kin"]])
    d = np.abs(np.diff(np.array(values), axis=0))
    orders = np.log2(d[0] / d[1])
    assert np.all((orders > 1.8) & (orders < 2.3)), orders


def _cantilever_mode(beta_L, s):
    """First Euler–Bernoulli cantilever mode φ(s) and φ'(s)."""
    b = beta_L / ROD.L
    x = b * s
    sig = (np.cosh(beta_L) + np.cos(beta_L)) / (np.sinh(beta_L) + np.sin(beta_L))
    return (np.cosh(x) - np.cos(x) - sig * (np.sinh(x) - np.sin(x)),
            b * (np.sinh(x) + np.sin(x) - sig * (np.cosh(x) - np.cos(x))))


def test_cantilever_frequency_has_the_midpoint_dispersion():
    """Ten steps per period: the frequency is 3.1 % low, as the midpoint rule predicts for an
    oscillator, ω_h = (2/dt) atan(ω dt/2); what is left is the space error at N = 64 (8e-5,
    measured with 400 steps per period) and the zero-crossing interpolation."""
    N, beta_L = 64, 1.8751
    omega = beta_L ** 2 * math.sqrt(ROD.EI / (ROD.m * ROD.L ** 4))
    dt = 2 * math.pi / omega / 10
    scene = Scene.with_ends("CF", fluid=Fluid(drag="none"), rotary_inertia=False,
                            numerics=Numerics(N=N, dt=dt, scheme="midpoint"),
                            outputs=Outputs(energies=False, end_loads=False, omega3_mid=False))
    s = np.linspace(0.0, ROD.L, N + 1)
    phi, dphi = _cantilever_mode(beta_L, s)
    y0 = np.zeros((N + 1, 12))
    y0[:, 3], y0[:, 7] = 1e-4 * phi, 1e-4 * dphi     # v1 = ε φ, ω2 = v1' (eq. 3)
    sim = Simulation(scene, state=y0)
    node = int(0.37 * N)
    ts, xs = [0.0], [y0[node, 3]]
    while sim.t < 5 * 2 * math.pi / omega:
        sim.step()
        ts.append(sim.t)
        xs.append(sim.y[node, 3])
    ts, xs = np.array(ts), np.array(xs)
    i = np.nonzero(np.sign(xs[:-1]) != np.sign(xs[1:]))[0]
    crossings = ts[i] - xs[i] * (ts[i + 1] - ts[i]) / (xs[i + 1] - xs[i])
    measured = 2 * math.pi / (2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1))
    predicted = 2 * math.atan(omega * dt / 2) / dt
    assert predicted / omega - 1 < -0.03
    assert abs(measured / predicted - 1) < 1e-3, (measured / omega - 1, predicted / omega - 1)


def test_scheme_is_a_checked_choice():
    assert Numerics().scheme == "generalized-alpha"
    assert Scene.from_dict({"numerics": {"scheme": "midpoint"}}).numerics.scheme == "midpoint"
    with pytest.raises(ParameterError) as err:
        Numerics(scheme="leapfrog")
    assert err.value.field == "numerics.scheme"
    # the 'pi' controller's error estimate is generalized-alpha's: refused, not guessed
    with pytest.raises(ParameterError) as err:
        Numerics(scheme="midpoint", controller="pi")
    assert err.value.field == "numerics.scheme" and "numerics.controller" in str(err.value)


def test_held_far_end_keeps_the_swirl_a_rotating_wave():
    """The twisted FF state under a follower force swirls as a rigidly rotating shape (a
    rotating wave, docs/paper.md row 17): its kinetic energy is constant once the start-up
    is over. Held in the step (the default), the box rows keep it so; held by projecting
    their O(ds²) drift back after each step (κ moved, rates kept), they feed energy into
    torsional waves that the midpoint rule does not damp (docs/supports.md)."""
    from rodfmu.base_state import base_state
    bs = base_state("FF", 0.62, N=32)          # the state of hard case ff-swirl-flips

    def kinetic(supports):
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                         numerics=Numerics(N=32, dt=0.0125, scheme="midpoint", compatibility="box",
                                           supports=supports),
                         outputs=Outputs(end_loads=False, every=8), t_end=40.0)
        res = Simulation(scene, state=bs.state, rates=None).run()
        late = res["t"] >= 10.0
        return res["E_kin"][late], res["E_kin_rot"][late]

    e, e_rot = kinetic("step")
    assert np.ptp(e) / e.mean() < 1e-3, np.ptp(e) / e.mean()     # measured 6e-6
    _, e_rot_projected = kinetic("projection")
    assert e_rot_projected.max() > 1e3 * e_rot.max()             # measured: 5.3 J vs 1.3e-6 J
