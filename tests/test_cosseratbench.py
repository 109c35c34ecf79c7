"""rodfmu inside cosseratbench (the third-party rod benchmark, rodfmu[cosseratbench]): found
by its entry point, honest about its capabilities, and scored by the suite's own runner
against the suite's analytical references (Euler–Bernoulli's tip deflection, the elastic
catenary, the hanging rod's first mode, Greenhill's critical twist). Bounds: the errors measured at the suite's element
counts (docs/benchmark.md), with a margin of about 2."""
import numpy as np
import pytest
from cosseratbench.experiment import run
from cosseratbench.registry import load_experiment, load_solver
from cosseratbench.solver import Capability, Solver


@pytest.fixture(scope="module")
def solver():
    s = load_solver("rodfmu")                 # through the entry point group
    assert isinstance(s, Solver)
    return s


def test_capabilities_are_the_models(solver):
    assert solver.capabilities == {Capability.STRETCH, Capability.SHEAR}     # no contact


@pytest.mark.parametrize("experiment, bounds", [
    ("cantilever", {"tip_deflection_error": 5e-4}),           # measured 2.0e-4 (PyElastica 7.3e-2)
    ("catenary", {"shape_error": 1e-3, "sag_error": 2e-3}),   # 4.9e-4, 8.0e-4 (4.5e-4, 1.4e-4)
    ("pendulum", {"period_error": 1.5e-4}),                   # 4.1e-5
    ("twist", {"critical_twist_error": 1.2e-2}),              # 5.9e-3 (PyElastica 1.1e-2)
])
def test_the_suite_scores_rodfmu_against_its_references(solver, experiment, bounds):
    r = run(load_experiment(experiment), solver)
    assert r.outcome == "completed", r.failure
    for name, bound in bounds.items():
        assert r.metrics[name] < bound, (name, r.metrics)
    if experiment != "twist":
        assert r.observations["max_strain"] < 1e-2      # the stretch is the physics' (≤ 1e-2)
    # (twisted by Θ over N cells, the box scheme's chords are ds/(1 + (Θ/2N)²): at the suite's
    # critical twist the suite reads that 2.7 % shortening as strain; docs/benchmark.md)
    if experiment == "pendulum":                        # no damping allowed: energy holds
        assert abs(r.metrics["amplitude_change"]) < 2e-4, r.metrics


@pytest.mark.parametrize("experiment, missing", [("capstan", "cylinder_contact"),
                                                 ("pile", "plane_contact")])
def test_what_the_model_lacks_is_reported_unsupported(solver, experiment, missing):
    r = run(load_experiment(experiment), solver, n_elements=8)
    assert r.outcome == "unsupported" and missing in r.missing


def test_a_curved_start_is_the_scenarios(solver):
    """The pendulum starts bent into its first mode: the rod's nodes at t = 0 are the
    scenario's (to the box scheme's O(ds²) in the curvatures) and its directors the suite's."""
    exp = load_experiment("pendulum")
    scenario = exp.scenario
    tr = solver.run(scenario, n_elements=50, n_frames=3)
    rod = scenario.rods[0]
    assert np.abs(tr.positions[0][0] - rod.nodes(50)).max() < 2e-4
    assert np.abs(tr.directors[0][0] - rod.directors(50)).max() < 1e-12
    assert np.allclose(tr.times, np.linspace(0.0, scenario.duration, 3), rtol=0, atol=1e-12)
