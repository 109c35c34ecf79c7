"""An end that turns on a schedule while it slides (End('sliding', motion=...)): its support
follows the motion at position level, and the rod reaches the uniform twist of the turn
(oracle: M3 = GJ Θ/L, κ3 = Θ/L, the end section turned by Θ about its axis)."""
import math

import numpy as np
import pytest

from rodfmu import Scene, Simulation
from rodfmu.errors import ParameterError
from rodfmu.scene import End, Fluid, Loads, Numerics, Outputs, Rod

THETA, T_TURN = 1.5, 1.0        # [rad], [s]: the end turns by Θ with a smooth ramp, then holds


def _turn(t):
    """Body-frame (v, ω) of the sliding end: ω3 = dθ/dt of θ = Θ (1 − cos(π t/T))/2."""
    w = 0.5 * THETA * math.pi / T_TURN * math.sin(math.pi * t / T_TURN) if t < T_TURN else 0.0
    return (0.0, 0.0, 0.0), (0.0, 0.0, w)


@pytest.mark.parametrize("supports", ["step", "projection"])
def test_a_turned_sliding_end_twists_the_rod_uniformly(supports):
    """The twist rate converges at order 2 to Θ/L (the box scheme turns each cell by
    2 atan(ds κ3/2), Cayley's map), and so does the sliding end's position (each twisted cell's
    chord is ds/(1 + (ds κ3/2)²)); the end's frame follows the schedule's Θ to O(dt²)."""
    rod = Rod(EI=1.0, A=0.8, m=1.0, L=1.0, d=0.01)
    errors, shortening = [], []
    for N in (8, 16):
        scene = Scene(rod=rod, fluid=Fluid(drag="linear", rho_f=0.0, c_n=5.0, c_t=5.0),
                      start=End("clamped"), end=End("sliding", motion=_turn),
                      loads=Loads(P_tip=-0.5),                 # a pull of 0.5 N along the axis
                      numerics=Numerics(N=N, dt=5e-3, supports=supports),
                      outputs=Outputs(every=100), t_end=4.0)
        sim = Simulation(scene)
        sim.run()
        r = sim.results
        moment = rod.GJ * THETA / rod.L            # the rod pulls its support back: ML3 = −M
        assert np.abs(r["ML"][-1, :2]).max() < 1e-12
        assert np.ptp(sim.y[:, 2]) < 1e-12                             # κ3 the same everywhere
        errors.append(abs(-r["ML"][-1, 2] / moment - 1.0))
        assert r["FL"][-1] == pytest.approx([0.0, 0.0, -0.5], abs=1e-9)  # the pull, reacted
        tip = sim.centerline()[-1] - sim.centerline()[0]
        assert tip[:2] == pytest.approx([0.0, 0.0], abs=1e-12)           # straight
        shortening.append(1.0 - tip[2] / rod.L)
        q = sim.frames()[-1]                                             # turned about e3
        assert q[1:3] == pytest.approx([0.0, 0.0], abs=1e-12)
        assert 2.0 * math.atan2(q[3], q[0]) == pytest.approx(THETA, abs=1e-4)
    assert 1.9 < math.log2(errors[0] / errors[1]) < 2.1, errors
    assert 1.9 < math.log2(shortening[0] / shortening[1]) < 2.1, shortening


def test_only_driven_and_sliding_ends_move():
    with pytest.raises(ParameterError, match="motion"):
        End("clamped", motion=_turn)
    with pytest.raises(ParameterError, match="motion"):
        End("sliding", motion="not callable")
