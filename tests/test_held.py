"""A far support held inside the step (core/held.py, docs/supports.md).

Oracles: the far end rebuilt from κ (the rod's own Cayley rebuild, an independent function of
the state) sits on its nominal support after every step; the committed rates are
generalized-α's rates of the committed states, recomputed here from the scheme's formulas (a
change of κ after the step, as the projection makes, breaks them); the energy balance of the
box rows falls as dt² at two cell sizes (no floor in ds).
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation
from rodfmu.base_state import base_state

SLACK = 0.3


def _kicked(ends, N, dt, supports="auto", F=25.0, t_end=2.0, every=1):
    bs = base_state(ends, SLACK, N=N)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                     numerics=Numerics(N=N, dt=dt, supports=supports), t_end=t_end,
                     perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=every))
    return bs, Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def _alpha(rho):
    """(α_m, α_f, γ) of the second-order generalized-α member (Jansen, Whiting & Hulbert)."""
    am = (3.0 - rho) / (2.0 * (1.0 + rho))
    af = 1.0 / (1.0 + rho)
    return am, af, 0.5 + am - af


def _angle(p, q):
    """Rotation angle [rad] between two unit quaternions."""
    return 2.0 * np.arcsin(min(1.0, np.linalg.norm(
        p[0] * q[1:] - q[0] * p[1:] - np.cross(p[1:], q[1:]))))


@pytest.mark.parametrize("ends", ["FF", "PF", "HF"])
def test_the_far_support_holds_after_every_step_and_nothing_moves_the_state_after_it(ends):
    """300 steps of flapping far past onset (N = 16, dt = 0.01 s): after every step the rebuilt
    far end is on its support to 1e-12 L (a clamp's frame to 1e-12 rad; measured 5e-15 at
    most), and ẏ_{n+1} = (y_{n+1} − y_n)/(γ dt) − (1 − γ)/γ ẏ_n holds to round-off (measured
    4e-16 of each column's largest rate): the committed state is Newton's answer, not moved
    after the step."""
    N, dt = 16, 0.01
    bs, sim = _kicked(ends, N, dt)
    L = bs.rod.L
    q_s = sim.frames()[-1].copy()
    gamma = _alpha(sim.scene.numerics.rho_inf)[2]
    worst_pose = worst_rate = 0.0
    for _ in range(300):
        y_n, yd_n = sim.y.copy(), sim.yd.copy()
        sim.step()
        cl, q = sim.centerline(), sim.frames()
        worst_pose = max(worst_pose, np.abs(cl[-1] - cl[0] - [0.0, 0.0, L * (1 - SLACK)]).max() / L)
        if ends == "FF":
            worst_pose = max(worst_pose, _angle(q[-1], q_s))
        rates = (sim.y - y_n) / (gamma * dt) - (1.0 - gamma) / gamma * yd_n
        scale = np.abs(sim.yd).max(axis=0) + 1e-300
        worst_rate = max(worst_rate, (np.abs(rates - sim.yd) / scale).max())
    assert sim.results["E_kin"].max() > 1.0                          # it really flapped
    assert worst_pose < 1e-12
    assert worst_rate < 1e-9


def test_the_projection_moves_the_state_after_the_step():
    """The contrast: with Numerics(supports='projection') κ is moved after the step and its
    rates are not (the defect the step's rows remove): the rate identity of κ is off by far
    more than round-off (measured 3.8e-2 of the largest κ rate within 100 steps)."""
    N, dt = 16, 0.01
    _, sim = _kicked("FF", N, dt, supports="projection")
    gamma = _alpha(sim.scene.numerics.rho_inf)[2]
    worst = 0.0
    for _ in range(100):
        y_n, yd_n = sim.y.copy(), sim.yd.copy()
        sim.step()
        rates = (sim.y - y_n) / (gamma * dt) - (1.0 - gamma) / gamma * yd_n
        worst = max(worst, (np.abs(rates - sim.yd)[:, :3] / np.abs(sim.yd[:, :3]).max()).max())
    assert worst > 1e-4


@pytest.mark.parametrize("N", [12, 24])
def test_energy_balance_falls_as_dt_squared_at_every_cell_size(N):
    """FF flapping from the base state (F = 10 N/m, 1 s): max |E_balance| / max |W_follower|,
    W_supports (the multipliers' work) included, falls with dt at order > 1.7 at N = 12 and
    24 (measured 2.23 and 1.88): the box rows' energy identity is exact in space, and the
    held support adds no floor in ds."""
    worst = []
    for dt in (0.01, 0.005):
        _, sim = _kicked("FF", N, dt, F=10.0, t_end=1.0)
        r = sim.run()
        worst.append(np.abs(r["E_balance"]).max() / np.abs(r["W_follower"]).max())
    assert np.log2(worst[0] / worst[1]) > 1.7, worst


def test_supports_settings_are_checked():
    """'step' needs a clamped start (the far pose is rebuilt from the s = 0 section, which must
    not move in the step); an unknown name is refused; both errors name the field."""
    from rodfmu import End, Scene
    from rodfmu.errors import ParameterError
    with pytest.raises(ParameterError) as err:
        Scene(start=End("pinned"), end=End("clamped"), numerics=Numerics(supports="step"))
    assert err.value.field == "numerics.supports" and "clamped" in str(err.value)
    with pytest.raises(ValueError, match="numerics.supports"):
        Numerics(supports="lagrange")
    # 'auto' projects where 'step' cannot hold
    from rodfmu.model import support_method
    assert support_method(Scene(start=End("pinned"), end=End("clamped"))) == "projection"
    assert support_method(Scene(start=End("clamped"), end=End("hinge"))) == "step"
    assert support_method(Scene(start=End("clamped"), end=End("free"))) == "none"
