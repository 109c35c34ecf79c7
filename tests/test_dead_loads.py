"""Dead loads (gravity with buoyancy, world-fixed end forces; rodfmu/core/dead_loads.py)
against oracles of their own: the compound pendulum's period at large amplitude (an
elliptic integral), the large-deflection cantilever under a dead tip force and under its
own weight (elasticas solved here by scipy's collocation), and the weight reaching the
clamp in full at any N (a conservation law of the box rows)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp
from scipy.special import ellipk

from rodfmu import Scene, Simulation
from rodfmu.errors import ParameterError
from rodfmu.scene import End, Fluid, Loads, Numerics, Outputs, Rod

G = 9.81


def _run(scene):
    sim = Simulation(scene)
    sim.run()
    return sim, sim.results


# --- the compound pendulum ----------------------------------------------------------------
PENDULUM = Rod(EI=1e4, A=0.8, m=1.0, L=1.0, d=0.01)      # stiff: a rigid rod to 1e-5
THETA0 = 0.5                                            # [rad] released from rest


def _pendulum_period(N):
    """Period [s] of the rod pinned at s = 0, released at THETA0 from the vertical, and the
    extreme angles of its swing (mean interval between downward zero crossings)."""
    gravity = (-G * math.sin(THETA0), 0.0, G * math.cos(THETA0))   # the rod lies along e3
    scene = Scene(rod=PENDULUM, fluid=Fluid(drag="none"), start=End("pinned"), end=End("free"),
                  loads=Loads(gravity=gravity), numerics=Numerics(N=N, dt=2e-3),
                  outputs=Outputs(shape=True), t_end=3.5)
    _, r = _run(scene)
    tip = r["centerline"][:, -1] - r["centerline"][:, 0]
    angle = np.arctan2(tip[:, 0], tip[:, 2]) + THETA0       # from the downward vertical
    t = r["t"]
    k = np.where((angle[:-1] > 0) & (angle[1:] <= 0))[0]
    crossings = t[k] + (t[k + 1] - t[k]) * angle[k] / (angle[k] - angle[k + 1])
    return np.diff(crossings).mean(), angle.min(), angle.max(), r


def _compound_pendulum_period():
    """T = 4 √(I/(m g L/2)) K(sin²(θ0/2)): a rigid uniform rod about its end, with the
    sections' rotary inertia (J = m d²/16 per length about a2)."""
    rod = PENDULUM
    inertia = rod.m * rod.L ** 3 / 3.0 + rod.rotary_inertia[1] * rod.L
    return 4.0 * math.sqrt(inertia / (rod.m * G * rod.L / 2.0)) * ellipk(math.sin(THETA0 / 2) ** 2)


def test_compound_pendulum_period_converges_at_order_two_to_the_elliptic_integral():
    exact = _compound_pendulum_period()
    errors = []
    for N in (16, 32, 64):
        T, lo, hi, r = _pendulum_period(N)
        errors.append(T / exact - 1.0)
        # no damping but generalized-α's at ω dt = 0.008: the swing keeps its amplitude
        assert lo == pytest.approx(-THETA0, abs=1e-5) and hi == pytest.approx(THETA0, abs=1e-5)
        # energy: kinetic + strain − work of gravity is constant to the time error
        assert np.abs(r["E_balance"]).max() < 1e-4 * r["W_applied"].max()
    order = math.log2(errors[1] / errors[2])
    assert 1.7 < order < 2.6, errors
    richardson = errors[2] + (errors[2] - errors[1]) / 3.0
    assert abs(richardson) < 2e-5, errors
    assert abs(errors[0]) < 1e-3                       # 0.05 % at N = 16


# --- cantilevers: elasticas ----------------------------------------------------------------
CANTILEVER = Rod(EI=1.0, A=0.8, m=1.0, L=1.0, d=0.01)


def _settled(N, loads, fluid=None, t_end=8.0):
    """The cantilever clamped at s = 0, at rest under ``loads`` (damped by linear drag near
    critical for its first mode; 8 s = 28 periods)."""
    rod = CANTILEVER
    rate = 2.0 * 3.516 * math.sqrt(rod.EI / (rod.m * rod.L ** 4))
    fluid = fluid or Fluid(drag="linear", rho_f=0.0, c_n=rate * rod.m, c_t=rate * rod.m)
    scene = Scene(rod=rod, fluid=fluid, start=End("clamped"), end=End("free"), loads=loads,
                  numerics=Numerics(N=N, dt=1e-2), outputs=Outputs(shape=True, every=50),
                  t_end=t_end)
    _, r = _run(scene)
    cl = r["centerline"]
    assert np.abs(cl[-1] - cl[-2]).max() < 1e-10          # at rest
    return cl[-1, -1] - cl[-1, 0], r


def _elastica_tip(force_beyond):
    """Tip (x, z) of the inextensible elastica clamped along e3 at s = 0 and bent toward −e1
    by a force −P(s) e1 carried by the section at s (the load beyond it): with φ the angle of
    the tangent from e3, EI φ'' = −P(s) cos φ, φ(0) = 0, φ'(L) = 0."""
    rod = CANTILEVER

    def rhs(s, y):
        return np.vstack([y[1], -force_beyond(s) / rod.EI * np.cos(y[0])])

    s = np.linspace(0.0, rod.L, 201)
    sol = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1]]), s, np.zeros((2, s.size)),
                    tol=1e-10, max_nodes=200000)
    assert sol.success
    fine = np.linspace(0.0, rod.L, 40001)
    phi = sol.sol(fine)[0]
    return -np.trapezoid(np.sin(phi), fine), np.trapezoid(np.cos(phi), fine)


@pytest.mark.parametrize("case", ["tip force", "own weight"])
def test_large_deflection_cantilever_converges_at_order_two_to_the_elastica(case):
    P = 3.0                        # P L²/EI = 3: the tip turns by about 60°
    if case == "tip force":
        loads, beyond = Loads(end_force=(-P, 0.0, 0.0)), (lambda s: P + 0.0 * s)
    else:
        w = P / CANTILEVER.m       # weight per length P: g = P/m along −e1
        loads, beyond = Loads(gravity=(-w, 0.0, 0.0)), (lambda s: P * (CANTILEVER.L - s))
    x, z = _elastica_tip(beyond)
    errors = []
    for N in (16, 32):
        tip, _ = _settled(N, loads)
        assert abs(tip[1]) < 1e-12                      # in its plane
        errors.append(math.hypot(tip[0] - x, tip[2] - z) / CANTILEVER.L)
    assert 1.8 < math.log2(errors[0] / errors[1]) < 2.3, errors
    assert errors[1] < 3e-4, errors


def test_the_weight_less_buoyancy_reaches_the_clamp_in_full_at_any_n():
    rod = CANTILEVER
    fluid = Fluid(drag="linear", rho_f=3000.0, c_n=7.0, c_t=7.0)   # buoyancy: 2.4 % of m
    gravity = (-2.0, 0.0, -1.0)           # along the rod too: tension and bending at once
    _, r = _settled(6, Loads(gravity=gravity), fluid, t_end=16.0)
    displaced = fluid.rho_f * math.pi * rod.d ** 2 / 4.0
    weight = (rod.m - displaced) * rod.L * np.array(gravity)
    # F0: the force the rod exerts on its clamp, global frame: its whole weight
    assert np.abs(r["F0"][-1] - weight).max() < 1e-12 * np.abs(weight).max()


def test_dead_loads_are_checked_where_they_are_given():
    with pytest.raises(ParameterError, match="loads.end_force") as err:
        Scene.with_ends("FF", loads=Loads(end_force=(1.0, 0.0, 0.0)))
    assert "free" in str(err.value)
    with pytest.raises(ParameterError, match="loads.gravity"):
        Loads(gravity=(0.0, 9.81))
    with pytest.raises(ParameterError, match=r"loads.gravity\[2\]"):
        Loads(gravity=(0.0, 0.0, float("nan")))
    with pytest.raises(ParameterError, match="numerics.scheme"):
        Scene.with_ends("CF", loads=Loads(gravity=(0.0, 0.0, 9.81)),
                        numerics=Numerics(scheme="midpoint"))
    scene = Scene.from_dict({"ends": "CF", "loads": {"gravity": [0.0, -9.81, 0.0]}})
    assert scene.loads.gravity == (0.0, -9.81, 0.0) and scene.loads.dead


def test_a_dead_force_on_a_free_start_is_carried_to_the_clamp_and_bends_it_as_the_elastica():
    """The cantilever the other way round: clamped at s = L, free at s = 0, the dead force on
    the free end. Its image is rebuilt from the end values of the step alone (a start force
    added to itself step after step would show in the reaction)."""
    rod, P = CANTILEVER, 3.0
    rate = 2.0 * 3.516 * math.sqrt(rod.EI / (rod.m * rod.L ** 4))
    scene = Scene(rod=rod, fluid=Fluid(drag="linear", rho_f=0.0, c_n=rate, c_t=rate),
                  start=End("free"), end=End("clamped"), loads=Loads(start_force=(-P, 0.0, 0.0)),
                  numerics=Numerics(N=32, dt=1e-2), outputs=Outputs(shape=True, every=50),
                  t_end=8.0)
    _, r = _run(scene)
    assert np.abs(r["FL"][-3:] - [-P, 0.0, 0.0]).max() < 1e-9     # settled, and not growing
    cl = r["centerline"][-1]
    chord = cl[0] - cl[-1]                         # from the clamp to the free end
    x, z = _elastica_tip(lambda s: P + 0.0 * s)
    assert math.hypot(abs(chord[0]) - abs(x), abs(chord[2]) - abs(z)) < 3e-4 * rod.L
    assert chord[0] < 0.0                          # bent toward the force


def test_a_rolled_back_pendulum_replays_bit_for_bit(replay):
    """A snapshot carries the dead loads' Jacobian images: the simplified Newton's restored
    factor is rebuilt exactly, though the pinned start has turned since it was made."""
    gravity = (-G * math.sin(THETA0), 0.0, G * math.cos(THETA0))
    scene = Scene(rod=PENDULUM, fluid=Fluid(drag="none"), start=End("pinned"), end=End("free"),
                  loads=Loads(gravity=gravity), numerics=Numerics(N=8, dt=2e-3), t_end=1.0)
    sim = Simulation(scene)
    first, again = replay(sim)
    assert np.array_equal(again, first)
    with pytest.raises(ValueError, match="scene"):         # the gravity is the scene's
        Simulation(scene.replace(loads=Loads())).set_state(sim.get_state())


def test_a_rod_placed_in_any_direction_feels_gravity_in_the_global_frame():
    """The pendulum of the first test, hung from (1, 2, 3) m along (sin θ0, 0, −cos θ0) by
    start_pose, under gravity along −z: the same swing, turned and moved (same period to 1e-9)."""
    N = 16
    T_body, _, _, _ = _pendulum_period(N)
    a = math.pi - THETA0                              # turns e3 to (sin θ0, 0, −cos θ0)
    q0 = (math.cos(a / 2), 0.0, math.sin(a / 2), 0.0)
    scene = Scene(rod=PENDULUM, fluid=Fluid(drag="none"), start=End("pinned"), end=End("free"),
                  loads=Loads(gravity=(0.0, 0.0, -G)), numerics=Numerics(N=N, dt=2e-3),
                  outputs=Outputs(shape=True), t_end=3.5)
    sim = Simulation(scene, start_pose=((1.0, 2.0, 3.0), q0))
    cl = sim.centerline()
    assert cl[0] == pytest.approx([1.0, 2.0, 3.0], abs=1e-15)
    assert cl[-1] - cl[0] == pytest.approx([math.sin(THETA0), 0.0, -math.cos(THETA0)], abs=1e-14)
    sim.run()
    r = sim.results
    tip = r["centerline"][:, -1] - r["centerline"][:, 0]
    angle = np.arctan2(tip[:, 0], -tip[:, 2])              # from the downward vertical
    t = r["t"]
    k = np.where((angle[:-1] > 0) & (angle[1:] <= 0))[0]
    T = np.diff(t[k] + (t[k + 1] - t[k]) * angle[k] / (angle[k] - angle[k + 1])).mean()
    assert T == pytest.approx(T_body, rel=1e-9)
    with pytest.raises(ValueError, match="start_pose quaternion"):
        Simulation(scene, start_pose=((0, 0, 0), (0, 0, 0, 0)))
