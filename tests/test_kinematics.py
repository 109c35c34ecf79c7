"""The centerline rebuilt from κ alone honours the end conditions that the dynamics imposed on v, ω.

The dynamics never use positions: a pinned end is held by v(L) = 0 and a
sliding clamp by v⊥(L) = 0, ω(L) = 0. Integrating the frames and the centerline
from the clamp at s = 0 through κ must land the far end where those conditions
keep it, up to the O(ds²) error of the reconstruction, during a large 3D motion.
"""
import numpy as np
import pytest

from rodfmu import End, Fluid, Loads, Numerics, Perturbation, Scene, Simulation
from rodfmu.core.kinematics import rotate


def _run(end_kind, N):
    scene = Scene(start=End("clamped"), end=End(end_kind), fluid=Fluid(drag="morison"),
                  loads=Loads(F=0.5), numerics=Numerics(N=N, dt=0.005),
                  perturbation=Perturbation(amplitude=20.0, plane="out", duration=1.0), t_end=1.5)
    sim = Simulation(scene)
    r0 = sim.centerline()
    sim.run()
    return sim, r0, sim.centerline()


@pytest.mark.parametrize("end_kind", ["sliding"])  # pinned: see test_base_state.py
def test_far_end_stays_where_its_conditions_hold_it(end_kind):
    errors = []
    for N in (16, 32, 64):
        sim, start, now = _run(end_kind, N)
        moved = np.abs(now - start).max()          # the rod itself moves by ≈ 0.6 m
        assert moved > 0.5
        assert np.allclose(now[0], start[0], atol=1e-14)            # clamped end: fixed
        if end_kind == "pinned":
            errors.append(np.linalg.norm(now[-1] - start[-1]))
        else:                                                       # slides along e3 only
            errors.append(np.linalg.norm(now[-1, :2] - start[-1, :2]))
            a3 = np.empty(3)
            rotate(sim.frames()[-1], np.array([0.0, 0.0, 1.0]), a3)
            assert np.allclose(a3, [0, 0, 1], atol=1e-3)
    # O(ds²): measured 1.0e-2, 2.9e-3, 7.7e-4 m for N = 16, 32, 64
    assert errors[1] < errors[0] / 3.0 and errors[2] < errors[1] / 3.0
    assert errors[2] < 1e-2 * moved


def test_centerline_is_inextensible():
    sim, _, now = _run("sliding", 16)
    seg = np.linalg.norm(np.diff(now, axis=0), axis=1)
    assert np.allclose(seg, sim.scene.rod.L / 16, rtol=1e-12)
