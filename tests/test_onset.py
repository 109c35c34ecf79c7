"""Onset of flapping: static continuation in F with eigenvalues, checked two independent ways.

Oracles: Leipholz's column (cantilever, distributed follower force) flutters at
F = 40.05 EI/L³ through a Hopf point; for a pre-stressed FF rod the onset found by
continuation must agree with the time stepper, which sees a small kick of the
static state die just below it and the rod flap just above it.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.onset import flapping_onset, follower_branch

ROD = Rod()


def test_leipholz_column_is_a_hopf_point_at_its_critical_load():
    onset = flapping_onset("CF", 0.0, ROD, N=24, F_max=3.0, n_scan=8)
    assert onset.kind == "hopf"
    assert onset.F_cr * ROD.L ** 3 / ROD.EI == pytest.approx(40.05, rel=0.015)
    assert onset.omega > 0.5                           # flutter: an oscillation is born [rad/s]


@pytest.fixture(scope="module")
def ff_onset():
    return flapping_onset("FF", 0.3, ROD, N=16, F_max=30.0, n_scan=10, rtol=2e-3)


def _kicked_kinetic_energy(state, F):
    scene = Scene.with_ends("FF", numerics=Numerics(N=16, dt=0.02), fluid=Fluid(drag="morison"),
                            loads=Loads(F=F), t_end=30.0, outputs=Outputs(every=25),
                            perturbation=Perturbation(amplitude=1e-3, plane="in", duration=0.5))
    r = Simulation(scene, state=state, rates=np.zeros_like(state)).run()
    return r["E_kin"][r["t"] > 20.0].max()


def test_ff_continuation_and_time_stepper_agree(ff_onset):
    F_cr = ff_onset.F_cr
    below = follower_branch("FF", 0.3, [0.95 * F_cr], ROD, N=16)[-1]
    assert below.leading.real * ROD.time_scale < 1e-6  # linearly stable static state
    assert _kicked_kinetic_energy(below.state, 0.95 * F_cr) < 1e-5          # the kick stays small [J]
    last_static = [p for p in ff_onset.branch if p.F < F_cr][-1]
    assert _kicked_kinetic_energy(last_static.state, 1.05 * F_cr) > 1.0     # flapping [J]
