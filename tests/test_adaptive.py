"""The PI step-size controller: tolerance proportionality, step bounds, and its inputs.

Oracle: a fixed-step run with dt = 5e-4 (error ≈ 1e-7, below every tolerance
tested) of a kicked cantilever with Morison drag and a follower force.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Scene, Simulation


def _run(numerics, t_end=4.0):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            numerics=numerics, t_end=t_end,
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5),
                            outputs=Outputs(end_loads=False, shape=True))
    sim = Simulation(scene)
    sim.run()
    out = sim.outputs()
    return np.array([out["r_mid"][1], out["r_mid"][2], out["E_strain"]]), sim


@pytest.fixture(scope="module")
def reference():
    return _run(Numerics(N=16, dt=5e-4))[0]


def test_error_follows_the_tolerance(reference):
    """Global error ∝ tol^q with q ≈ 2/3 … 1 for local-error control of a 2nd-order method
    (measured: 6.8e-3, 1.3e-3, 1.3e-4, 2.7e-5 for tol = 1e-2 … 1e-5)."""
    tols = [1e-2, 1e-3, 1e-4, 1e-5]
    errors = [np.abs(_run(Numerics(N=16, dt=1e-3, controller="pi", rtol=t, atol=t))[0]
                      - reference).max() for t in tols]
    assert all(b < a for a, b in zip(errors, errors[1:]))
    slope = np.polyfit(np.log10(tols), np.log10(errors), 1)[0]
    assert 0.6 < slope < 1.1, (errors, slope)
    assert errors[2] < 5 * 1e-4                        # the tolerance means what it says, within 5×


def test_dt_max_bounds_every_step():
    _, sim = _run(Numerics(N=8, dt=1e-3, controller="pi", rtol=1e-2, atol=1e-2, dt_max=0.05),
                  t_end=2.0)
    t = sim.results["t"]
    assert np.diff(t).max() <= 0.05 + 1e-12
    assert t[-1] == pytest.approx(2.0, abs=1e-12)      # lands on t_end exactly


@pytest.mark.parametrize("field, value", [("controller", "rk45"), ("rtol", -1.0), ("atol", 0.0),
                                          ("dt_max", -0.1), ("rtol", float("nan"))])
def test_bad_controller_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=f"numerics.{field}"):
        Numerics(**{field: value})


def test_pi_starts_from_a_base_state_with_zero_rates_and_a_sudden_load():
    """Zero initial rates do not fit the follower force switched on at t = 0; the error test
    must not trust them (it used to refuse every step until the floor)."""
    from rodfmu.base_state import base_state
    bs = base_state("FF", 0.3, N=16, cache=None)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0), t_end=1.0,
                     numerics=Numerics(N=16, dt=1e-3, controller="pi", rtol=3e-5, atol=3e-5))
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    sim.run()                      # raised SolverError at t = 1e-3 s before the fix
    assert sim.t == pytest.approx(1.0)
