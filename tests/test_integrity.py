"""Nothing silent: a restored state continues bit for bit or is refused, a non-finite step
is an error, and time is exact or refused.

Oracles: the uninterrupted run (a restored run must equal it to the bit), exact rational
arithmetic (``fractions.Fraction``) for the clock, the step count n·dt of a run that lands
on its target, and the state before a refused call (bit-identical after it).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu import snapshot_io as sio
from rodfmu.base_state import base_state
from rodfmu.budget import SolverError
from rodfmu.clock import TIME_RESOLUTION, Clock

KICK = Perturbation(amplitude=2.0, plane="out", duration=0.05)


def _ff(**numerics):
    return Scene.with_ends("FF", perturbation=KICK, t_end=0.3,
                           numerics=Numerics(N=8, dt=0.005, **numerics))


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    cache = tmp_path_factory.mktemp("bases")
    return {s: base_state("FF", s, rod=Rod(), N=8, cache=cache) for s in (0.3, 0.4)}


def _fields(sim) -> dict:
    return sio.simulation_fields(sim.get_state())


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k]
        for k in a)


# --- item 1: the far support travels with the state ------------------------------------------
@pytest.mark.parametrize("built_from", ["blank", "slack 0.4"])
def test_a_state_restored_into_a_simulation_built_anew_continues_bit_for_bit(bases, built_from):
    """The FMU builds a blank Simulation before it restores (never initialised, fmi2Reset);
    a Python user may restore into one built from another base state: either continues the
    slack-0.3 run to the bit, far support included."""
    scene = _ff()
    ref = Simulation(scene, state=bases[0.3].state)
    ref.advance_to(0.05)
    blob = sio.dumps_simulation(ref)
    ref.advance_to(0.25)
    other_state = np.zeros_like(ref.y) if built_from == "blank" else bases[0.4].state
    other = Simulation(scene, state=other_state, rates=np.zeros_like(ref.y))
    sio.loads_simulation(other, blob)
    other.advance_to(0.25)
    assert np.array_equal(other.outputs()["FL"], ref.outputs()["FL"])
    assert np.array_equal(other.y, ref.y) and other.work == ref.work


@pytest.mark.parametrize("change, field", [
    ({"numerics": Numerics(N=8, dt=0.0025)}, "numerics.dt"),
    ({"numerics": Numerics(N=8, dt=0.005, rho_inf=0.2)}, "numerics.rho_inf"),
    ({"perturbation": Perturbation(amplitude=3.0, plane="out", duration=0.05)},
     "perturbation.amplitude"),
    ({"rotary_inertia": False}, "rotary_inertia"),
    ({"outputs": Outputs(every=2)}, "outputs.every"),
])
def test_a_state_of_another_scene_is_refused_naming_the_field(bases, change, field):
    ref = Simulation(_ff(), state=bases[0.3].state)
    ref.advance_to(0.02)
    other = Simulation(_ff().replace(**change), state=bases[0.3].state)
    before = _fields(other)
    with pytest.raises(sio.StateError, match=field.replace(".", r"\.")):
        other.set_state(ref.get_state())
    assert _same(_fields(other), before)


def _cantilever():
    return Scene.with_ends("CF", loads=Loads(F=5.0), perturbation=KICK,
                           numerics=Numerics(N=8, dt=0.01), t_end=1.0)


@pytest.mark.parametrize("part, key, value, reason", [
    ("counters", "n_steps", 2 ** 60, "2\\^53"),
    ("controller", "dt_next", -0.01, "constant step"),
    ("controller", "dt_prev", -1.0, "> 0"),
    ("controller", "err_prev", 0.0, "1e-10"),
    ("clock", "t_lo", 1e-3, "remainder"),
    ("recorder", "steps_since_record", 1, "outputs.every"),
    ("pose", "q_far", np.array([1.0, 1.0, 0.0, 0.0]), "unit quaternion"),
    ("work", "E0", None, "null exactly"),
    ("model", "scene", "{not json", "not the JSON"),
])
def test_a_crafted_value_out_of_its_range_is_refused_and_changes_nothing(part, key, value,
                                                                          reason):
    sim = Simulation(_cantilever())
    sim.advance_to(0.05)
    snap = sim.get_state()
    getattr(snap, part)[key] = value
    before = _fields(sim)
    with pytest.raises(sio.StateError, match=reason):
        sim.set_state(snap)
    assert _same(_fields(sim), before)


def test_a_state_of_the_previous_format_is_refused_by_its_version():
    # format 2 had no cell strains; its bytes (with a valid checksum) are named as such,
    # not as "not a RodFMU state"
    import hashlib
    sim = Simulation(_cantilever())
    data = sio.dumps_simulation(sim)
    body = b"RodFMU-state-2\n" + data[len(sio.MAGIC):-32]
    with pytest.raises(sio.StateError, match="format 2.*cannot be resumed"):
        sio.loads_simulation(sim, body + hashlib.sha256(body).digest())


def test_a_time_that_cannot_resolve_the_step_is_refused_in_a_state():
    sim = Simulation(_cantilever())
    snap = sim.get_state()
    snap.t = 1e12
    with pytest.raises(sio.StateError, match="cannot resolve"):
        sim.set_state(snap)


def test_a_restore_that_fails_half_way_puts_the_state_before_back(monkeypatch):
    """Whatever a restore meets (here a ZeroDivisionError in the last part), nothing of the
    refused state stays in the instance."""
    from rodfmu.observers import Recorder
    sim = Simulation(_cantilever())
    sim.advance_to(0.05)
    snap = sim.get_state()
    sim.advance_to(0.1)
    before = _fields(sim)
    original = Recorder.restore
    calls = []

    def failing(self, st):
        calls.append(1)
        if len(calls) == 1:
            raise ZeroDivisionError("float division by zero")
        original(self, st)
    monkeypatch.setattr(Recorder, "restore", failing)
    with pytest.raises(sio.StateError, match="ZeroDivisionError"):
        sim.set_state(snap)
    assert _same(_fields(sim), before)


@pytest.mark.parametrize("column, value", [(0, 1e160), (3, 1e160)])
def test_a_state_whose_frames_or_outputs_cannot_be_computed_is_refused(column, value):
    """κ1 = 1e160 1/m: the frames' reconstruction divides by zero (numba raises
    ZeroDivisionError); v1 = 1e160 m/s: E_kin overflows. Refused, nothing changed."""
    sim = Simulation(_cantilever())
    sim.advance_to(0.05)
    snap = sim.get_state()
    snap.y[:, column] = value
    before = _fields(sim)
    with pytest.raises(sio.StateError, match="ZeroDivisionError|not finite"):
        sim.set_state(snap)
    assert _same(_fields(sim), before)
    assert np.isfinite(sim.outputs()["E_kin"])


# --- item 2: a non-finite step is an error ----------------------------------------------------
def test_a_step_that_makes_the_state_non_finite_is_a_solver_error(monkeypatch):
    """Newton "converged" to a NaN (injected): SolverError, the state and the time of the
    last finite step, and nothing of the failed step is kept (but the Newton iteration's
    count and memory, which record the attempt as they do for a rejected step)."""
    from rodfmu.stepper import Stepper
    sim = Simulation(_cantilever())
    sim.advance_to(0.05)
    before = _fields(sim)
    real = Stepper.attempt

    def poisoned(self, y, yd, t, dt):
        result = real(self, y, yd, t, dt)
        result.y[3, 2] = math.nan
        return result
    monkeypatch.setattr(Stepper, "attempt", poisoned)
    with pytest.raises(SolverError, match="non-finite") as err:
        sim.advance_to(0.1)
    assert err.value.test == "non-finite"
    after = _fields(sim)
    for attempt in ("counters.n_newton", "stepper.newton", "stepper.y_jac"):
        before.pop(attempt), after.pop(attempt)
    assert _same(after, before)


def test_an_output_that_overflows_is_a_solver_error_naming_it():
    """A finite state whose kinetic energy m v² L/2 overflows (v = 1e160 m/s)."""
    y = np.zeros((9, 12))
    y[:, 3] = 1e160
    with pytest.raises(SolverError, match="output E_kin is not finite"):
        Simulation(_cantilever(), state=y)


def test_rodfmu_run_exits_non_zero_and_saves_the_finite_part(tmp_path, monkeypatch, capsys):
    import h5py
    from rodfmu.cli import main
    from rodfmu.stepper import Stepper
    real = Stepper.attempt

    def poisoned(self, y, yd, t, dt):
        result = real(self, y, yd, t, dt)
        if t >= 0.045:
            result.yd[0, 4] = math.inf
        return result
    monkeypatch.setattr(Stepper, "attempt", poisoned)
    scene = tmp_path / "s.toml"
    scene.write_text('ends = "CF"\nt_end = 0.1\n[numerics]\nN = 8\ndt = 0.01\n')
    out = tmp_path / "o.h5"
    assert main(["run", str(scene), "-q", "-o", str(out)]) == 1
    assert "non-finite" in capsys.readouterr().err
    with h5py.File(out, "r") as fh:
        t = fh["results/t"][()]
        assert np.all(np.isfinite(fh["results/E_kin"][()])) and np.isfinite(fh["state"][()]).all()
    np.testing.assert_allclose(t, np.arange(6) * 0.01, rtol=0, atol=1e-15)


# --- item 3: time ------------------------------------------------------------------------------
@pytest.mark.parametrize("t0, dt", [(1e10, 0.01), (1e12, 0.01), (1e300, 0.01), (1e7, 1e-3)])
def test_a_start_time_that_cannot_resolve_dt_is_refused_up_front(t0, dt):
    with pytest.raises(ValueError, match="t0 = .* cannot resolve steps of dt"):
        Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=dt)), t0=t0)


def test_a_target_that_cannot_resolve_dt_is_refused_before_any_step():
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01),
                                     outputs=Outputs(every=10 ** 9)))
    with pytest.raises(ValueError, match="cannot resolve"):
        sim.advance_to(1e12, max_steps=10 ** 15)
    assert sim.n_steps == 0 and sim.t == 0.0


def test_the_resolution_limit_is_the_spacing_of_floats():
    """ulp(t) = 2^(e − 52) on [2^e, 2^(e+1)): the last binade whose spacing is within
    dt · TIME_RESOLUTION is accepted to its top, the next one refused from its bottom."""
    dt = 0.01
    e = math.floor(52 + math.log2(dt * TIME_RESOLUTION))
    scene = Scene.with_ends("CF", numerics=Numerics(N=8, dt=dt))
    Simulation(scene, t0=math.nextafter(2.0 ** (e + 1), 0.0))
    with pytest.raises(ValueError, match="cannot resolve"):
        Simulation(scene, t0=2.0 ** (e + 1))


def test_a_run_far_from_zero_lands_on_its_target_with_the_step_count():
    """At t0 = 1e6 s the float sum t += 0.01 drifts; the step count defines t: 100 steps,
    t = t0 + 1 exactly."""
    t0 = 1e6
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01)), t0=t0)
    sim.advance_to(t0 + 1.0)
    assert sim.t == t0 + 1.0 and sim.n_steps == 100
    assert sim.results["t"][50] == float(Fraction(t0) + 50 * Fraction(0.01))


@pytest.mark.parametrize("t0, dt, n", [(3e5, 1e-3, 100_000), (0.0, 0.1, 100_000),
                                       (-7.25, 1e-4, 50_000)])
def test_the_clock_is_the_exact_sum_of_its_steps(t0, dt, n):
    """Against exact rationals: the clock's t is fl(t0 + n dt), the naive float sum is not
    (so the test can tell them apart)."""
    clock, naive = Clock(t0), t0
    for _ in range(n):
        clock.advance(dt)
        naive += dt
    exact = Fraction(t0) + n * Fraction(dt)
    assert clock.t == float(exact)
    assert Fraction(clock.t) + Fraction(clock.lo) == exact
    assert naive != float(exact)


@pytest.mark.parametrize("call, arg", [
    ("step", "0.01"), ("step", True), ("step", [0.01]), ("advance_to", "1"),
    ("advance_to", math.nan), ("advance_to", -0.5), ("advance_to", None),
])
def test_arguments_that_are_not_a_time_ahead_are_refused(call, arg):
    sim = Simulation(_cantilever())
    sim.advance_to(0.02)
    before = _fields(sim)
    with pytest.raises(ValueError, match=r"must be a number|finite|before the current time"):
        getattr(sim, call)(arg)
    assert _same(_fields(sim), before)


@pytest.mark.parametrize("t0", [math.nan, math.inf, "0"])
def test_a_start_time_that_is_not_a_finite_number_is_refused(t0):
    with pytest.raises(ValueError, match="t0 must be"):
        Simulation(_cantilever(), t0=t0)
