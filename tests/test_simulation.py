"""Simulation's contract: counters, refusal of ill-posed starts, rollback, recording."""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Scene, Simulation


@pytest.mark.parametrize("code", ["FF", "PF"])
def test_straight_taut_rod_is_refused_with_a_pointer_to_base_states(code):
    with pytest.raises(ValueError, match="base state"):
        Simulation(Scene.with_ends(code))


def _cantilever(**kw):
    return Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                           numerics=Numerics(N=8, dt=0.01),
                           perturbation=Perturbation(amplitude=0.5, plane="out", duration=0.2),
                           **kw)


def test_counters_and_recording():
    sim = Simulation(_cantilever(outputs=Outputs(every=3)))
    for _ in range(9):
        sim.step()
    assert sim.n_steps == 9 and sim.n_rejected == 0
    assert 2 * sim.n_steps <= sim.n_newton <= 12 * sim.n_steps
    assert len(sim.results["t"]) == 1 + 3                       # initial sample + every 3rd step
    assert sim.results["t"][-1] == pytest.approx(0.09)


def test_rollback_replays_bit_for_bit():
    sim = Simulation(_cantilever())
    sim.advance_to(0.1)
    snap = sim.get_state()
    sim.advance_to(0.3)
    first = sim.y.copy(), dict(sim.work)
    sim.set_state(snap)
    sim.advance_to(0.3)
    assert np.array_equal(sim.y, first[0]) and sim.work == first[1]


def test_advance_to_lands_exactly():
    sim = Simulation(_cantilever())
    sim.advance_to(0.125)                                       # not a multiple of dt
    assert sim.t == pytest.approx(0.125, abs=1e-15)


def test_tip_force_switched_on_mid_run_keeps_the_energy_balance():
    """Beck's column load applied at t = 0.5 s: its work enters W_follower, E − E0 − ΣW stays
    small beside the work done."""
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), numerics=Numerics(N=8, dt=0.01),
                            perturbation=Perturbation(amplitude=0.5, plane="out", duration=0.3),
                            t_end=3.0)
    sim = Simulation(scene)
    sim.advance_to(0.5)
    sim.set_tip_force(40.0 * scene.rod.EI / scene.rod.L ** 2)
    sim.advance_to(3.0)
    out = sim.outputs()
    assert abs(out["W_follower"]) > 1e-3
    assert abs(out["E_balance"]) < 1e-2 * (abs(out["W_follower"]) + abs(out["W_applied"]))
    with pytest.raises(ValueError, match="P_tip"):
        sim.set_tip_force(float("nan"))


def test_saved_file_follows_the_umask(tmp_path):
    import os
    sim = Simulation(_cantilever())
    sim.step()
    old = os.umask(0o022)
    try:
        sim.save(tmp_path / "r.h5")
    finally:
        os.umask(old)
    assert (tmp_path / "r.h5").stat().st_mode & 0o777 == 0o644


def test_a_kick_turned_about_the_axis_turns_the_response_of_a_straight_rod():
    """A straight isotropic cantilever is symmetric about its axis: the response to a kick
    turned by an angle is the response to the unturned kick, turned by that angle; a lagged
    a2 component makes the kick turn, and the mid-span then circles the axis (ω3 ≠ 0)."""
    import math

    def mid_span(**kick):
        scene = Scene.with_ends("CF", loads=Loads(P_tip=5.0), numerics=Numerics(N=8, dt=0.02),
                                perturbation=Perturbation(amplitude=0.05, **kick), t_end=1.5)
        res = Simulation(scene).run()
        return res["r_mid"], res["omega3_mid"], res["W_applied"]

    base, _, w_base = mid_span()
    angle = 0.7
    turned, w3, w_turned = mid_span(angle=angle)
    c, s = math.cos(angle), math.sin(angle)
    rotated = np.column_stack([c * base[:, 0] - s * base[:, 1], s * base[:, 0] + c * base[:, 1],
                               base[:, 2]])
    scale = np.abs(base).max()
    assert np.abs(turned - rotated).max() < 1e-9 * scale
    assert np.abs(w3).max() < 1e-9 and np.allclose(w_turned, w_base, rtol=1e-9, atol=1e-15)
    off_line = lambda r: np.abs(r[:, 0] - r[:, 1]).max() / np.hypot(r[:, 0], r[:, 1]).max()
    planar, _, _ = mid_span(angle=math.pi / 4)
    swirl, w3, _ = mid_span(angle=math.pi / 4, lag=0.5)
    assert off_line(planar) < 1e-9                       # stays on the line x = y
    assert off_line(swirl) > 0.1 and np.abs(w3).max() > 1e-6    # 3D: it twists


def test_a_snapshot_carries_the_loads_and_replays_bit_for_bit():
    """Loads changed before a snapshot come back with it: change F and P_tip, snapshot, change
    them again, restore: the continuation equals the uninterrupted run bit for bit (in the
    same simulation, and in a new one restored from the bytes of a state file)."""
    from rodfmu import snapshot_io as sio
    sim = Simulation(_cantilever())
    sim.advance_to(0.1)
    sim.set_follower_force(3.0)
    sim.set_tip_force(2.0)
    snap = sim.get_state()
    blob = sio.encode(sio.simulation_fields(snap), kind="simulation")
    sim.advance_to(0.3)
    reference = sim.y.copy(), dict(sim.work), sim.results
    sim.set_follower_force(9.0)
    sim.set_tip_force(-1.0)
    sim.advance_to(0.35)
    sim.set_state(snap)
    assert (sim.follower_force, sim.scene.loads.P_tip) == (3.0, 2.0)
    other = Simulation(_cantilever())
    other.set_state(sio.simulation_snapshot(sio.decode(blob, kind="simulation")))
    for run in (sim, other):
        run.advance_to(0.3)
        assert np.array_equal(run.y, reference[0]) and run.work == reference[1]
        assert all(np.array_equal(run.results[k], reference[2][k]) for k in reference[2])


def test_save_writes_the_loads_that_ran(tmp_path):
    """After set_follower_force/set_tip_force the scene (and the saved file) has the F and P_tip
    of the steps that ran, not those of the constructor."""
    import json
    import h5py
    sim = Simulation(_cantilever())
    sim.set_follower_force(4.5)
    sim.set_tip_force(1.25)
    sim.step()
    sim.save(tmp_path / "r.h5")
    with h5py.File(tmp_path / "r.h5") as fh:
        loads = json.loads(fh.attrs["scene"])["loads"]
    zero = [0.0, 0.0, 0.0]
    assert loads == {"F": 4.5, "P_tip": 1.25, "gravity": zero, "start_force": zero,
                     "end_force": zero}
    assert sim.scene.loads.F == sim.follower_force == 4.5


def test_a_refused_load_changes_nothing():
    sim = Simulation(_cantilever())
    with pytest.raises(ValueError, match="F"):
        sim.set_follower_force(float("inf"))
    from rodfmu import End
    clamped = Simulation(Scene(start=End("free"), end=End("clamped"),
                               numerics=Numerics(N=8, dt=0.01)))
    with pytest.raises(ValueError, match="P_tip"):
        clamped.set_tip_force(1.0)
    assert sim.scene.loads == Loads(F=1.0) and clamped.scene.loads.P_tip == 0.0
