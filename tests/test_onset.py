"""Static branches under follower force, their folds and their spectra (rodfmu.onset).

Oracles: the dense QZ spectrum of the same small pencil (near the axis, the shift-invert
eigenvalues must be the same numbers); the definition of a fold (the static Jacobian is
singular there, checked by its singular values, not by the continuation's own tangent); the
time stepper (a kick of the static state stays small just below the FF fold and the rod flaps
just above it); a base state's static residual recomputed from its state. Beck's and
Leipholz's columns as Hopf points are in tests/test_flutter.py.
"""
import numpy as np
import pytest
import scipy.linalg

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.onset import (GROWTH_TOL, NEUTRAL_BAND, StaticProblem, eigenvalues_near_axis,
                          flapping_onset, follower_branch, frequency_cap, _problem)

ROD = Rod()
T = ROD.time_scale


def _dense_near_axis(A, B, cap):
    """Finite eigenvalues of the dense pencil with 0 ≤ Im λ, |λ| ≤ cap (both sides of a
    pair on the real axis), outside the neutral band."""
    lam = scipy.linalg.eig(A.toarray(), -B.toarray(), right=False)
    lam = lam[np.isfinite(lam)]
    return np.sort_complex(lam[(lam.imag >= -1e-9 * np.abs(lam)) & (np.abs(lam) <= cap)
                               & (np.abs(lam) * T > 1.0)])


@pytest.mark.parametrize("ends, F", [("FF", 6.0), ("CF", 3.0)])
@pytest.mark.parametrize("family", ["planar", "out_of_plane"])
def test_shift_invert_eigenvalues_equal_the_dense_ones_near_the_axis(ends, F, family):
    N = 8
    pt = follower_branch(ends, 0.3, [F], ROD, N=N)[-1]       # CF at 3 N/m: past Leipholz's load
    problem = _problem(ends, 0.3, ROD, N)
    A, B = problem.pencil(problem.unknowns(pt.state), F, family)
    cap = 4.0 * frequency_cap(ROD, N)      # more eigenvalues to compare than the default cap
    dense = _dense_near_axis(A, B, cap)
    si = eigenvalues_near_axis(A, B, cap, T)
    si = np.sort_complex(si[(np.abs(si) <= cap) & (np.abs(si) * T > 1.0)])
    assert dense.size >= 3 and si.size == dense.size
    nearest = np.abs(si[:, None] - dense[None, :]).min(axis=0)   # each dense one found
    assert nearest.max() <= 1e-8 * np.abs(dense).max()


def test_pf_spectrum_has_no_grid_scale_growth():
    # The old dense, filtered spectrum reported a Hopf point here (PF, slack 0.1, N = 24,
    # F = 3 N/m) at ω ≈ 1.7e5 rad/s; the time stepper sees a stable rod.
    pt = follower_branch("PF", 0.1, [3.0], ROD, N=24)[-1]
    assert pt.leading.real * T <= GROWTH_TOL
    assert np.all(np.abs(pt.eigenvalues.imag) <= frequency_cap(ROD, 24))


@pytest.fixture(scope="module")
def ff_onset():
    return flapping_onset("FF", 0.3, ROD, N=16, F_max=20.0, n_scan=6)


def test_ff_static_branch_ends_at_a_fold_where_the_jacobian_is_singular(ff_onset):
    assert ff_onset.kind == "fold" and ff_onset.omega == 0.0
    fold = next(e for e in ff_onset.continuation.events if e["kind"] == "fold")
    problem = _problem("FF", 0.3, ROD, 16)
    scale = problem.scale(1.0)[:-1]                  # unknowns in their natural sizes
    smallest = lambda z, p: np.linalg.svd(problem.jacobian(z, p)[:, :-1] * scale,
                                          compute_uv=False)[-1]
    assert smallest(fold["z"], fold["p"]) < 1e-6 * smallest(ff_onset.continuation.points[0].z, 0.0)
    # planar stable up to it: no Hopf point before the fold
    before = ff_onset.branch[:fold["index"] + 1]
    assert len(before) >= 5 and all(p.leading.real * T <= GROWTH_TOL for p in before)
    assert ff_onset.branch[-1].leading.real * T > 0.1   # past the fold: a real λ > 0


def _kicked_kinetic_energy(state, F):
    scene = Scene.with_ends("FF", numerics=Numerics(N=16, dt=0.02), fluid=Fluid(drag="morison"),
                            loads=Loads(F=F), t_end=30.0, outputs=Outputs(every=25),
                            perturbation=Perturbation(amplitude=1e-3, plane="in", duration=0.5))
    r = Simulation(scene, state=state, rates=np.zeros_like(state)).run()
    return r["E_kin"][r["t"] > 20.0].max()


def test_ff_continuation_and_time_stepper_agree(ff_onset):
    F_cr = ff_onset.F_cr
    below = follower_branch("FF", 0.3, [0.95 * F_cr], ROD, N=16)[-1]
    assert below.leading.real * T < GROWTH_TOL          # linearly stable static state
    assert _kicked_kinetic_energy(below.state, 0.95 * F_cr) < 1e-5          # the kick stays small [J]
    fold = next(e for e in ff_onset.continuation.events if e["kind"] == "fold")
    last_static = ff_onset.branch[fold["index"]]
    assert _kicked_kinetic_energy(last_static.state, 1.05 * F_cr) > 1.0     # flapping [J]


def test_twisted_ff_base_state_near_the_secondary_bifurcation_is_polished():
    # slack 0.60 at N = 24 once stopped at a static residual of 9.5e-4 (the polish stalled)
    from rodfmu.base_state import base_state, static_residual
    bs = base_state("FF", 0.60, N=24, cache=None)
    assert bs.branch == "twisted"
    assert static_residual("FF", bs.rod, bs.state, slack=0.60) <= 1e-12
