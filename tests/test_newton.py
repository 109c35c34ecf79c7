"""The simplified Newton (rodfmu.core.newton.simplified_newton_solve) and the banded solve
over the factors' extents (rodfmu.core.banded).

Oracles: the full-band solve and LAPACK's dense solve for the extents; full Newton from
the same predictor for the simplified iteration (its answer within the Newton tolerance,
the same status where full Newton fails); the bit-for-bit replay of a restored snapshot.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Perturbation, Scene, Simulation
from rodfmu.core.banded import band_lu, band_solve
from rodfmu.core.discretization import KL, KU, assemble
from test_banded import staircase, to_band        # the rod Jacobian's pattern, band storage
from rodfmu.core.newton import (CONVERGED, NS_COEF, NS_FACTOR, NS_FACTORIZATIONS,
                                NS_FALLBACKS, newton_solve)

@pytest.mark.parametrize("density", [0.5, 0.8, 1.0])
def test_solve_over_the_extents_is_bitwise_the_full_band_solve(density):
    rng = np.random.default_rng(11)
    A = staircase(rng, 9, density)
    n = A.shape[0]
    ab, ab_ext = to_band(A, KL, KU), to_band(A, KL, KU)
    ipiv, ipiv_ext = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    ext = np.full((n, 2), -1, dtype=np.int64)
    assert band_lu(ab, KL, KU, ipiv) == 0 and band_lu(ab_ext, KL, KU, ipiv_ext, ext) == 0
    assert np.array_equal(ab, ab_ext) and np.array_equal(ipiv, ipiv_ext)   # same factors
    d = KL + KU
    for k in range(n):                       # every skipped entry is an exact zero
        assert 0 <= ext[k, 0] <= min(KL, n - 1 - k) and 0 <= ext[k, 1] <= min(d, k)
        assert not ab[k, d + 1 + ext[k, 0]:d + 1 + min(KL, n - 1 - k)].any()
        assert not ab[k, d - min(d, k):d - ext[k, 1]].any()
    for _ in range(3):
        b = rng.normal(size=n)
        x, x_ext = b.copy(), b.copy()
        band_solve(ab, KL, KU, ipiv, x)
        band_solve(ab_ext, KL, KU, ipiv_ext, x_ext, ext)
        assert np.array_equal(x, x_ext)
        x_ref = np.linalg.solve(A, b)
        assert np.linalg.norm(x - x_ref, np.inf) <= 1e-10 * np.linalg.cond(A, np.inf) * \
            np.linalg.norm(x_ref, np.inf)


def _kicked_cantilever(N=16, dt=1e-3, **numerics):
    """The benchmark's kind of scene: a cantilever under twice Leipholz's follower load, bent
    and kicked out of plane, Morison drag (3D flapping with twist)."""
    from rodfmu import Rod
    rod = Rod()
    s = np.linspace(0.0, rod.L, N + 1)
    state = np.zeros((N + 1, 12))
    state[:, 1] = (1.0 - s / rod.L) / rod.L
    scene = Scene.with_ends("CF", rod=rod, fluid=Fluid(drag="morison"),
                            loads=Loads(F=2 * 40.05 * rod.EI / rod.L ** 3),
                            perturbation=Perturbation(amplitude=0.5, plane="out", duration=0.5),
                            numerics=Numerics(N=N, dt=dt, **numerics))
    return scene, state


def _full_newton_answer(sim, dt):
    """Full Newton on the next step of ``sim`` from the predictor, with arrays of its own."""
    st, m = sim.stepper, sim.model
    coef, _ = st.prepare(sim.y, sim.yd, sim.t, dt)
    y = st.y_new.copy()
    ab, ipiv, res, out = np.empty_like(st.ab), np.empty_like(st.ipiv), np.empty_like(st.res), \
        np.zeros(3)
    status = newton_solve(y, sim.y, sim.yd, st.hist, m.par, m.flags, st.fext_new, coef,
                          m.bc_idx, m.bc_val, m.rowscale, m.varscale, st.newton_tol,
                          st.max_newton, ab, ipiv, res, out, st.sup, st.dead)
    return status, y


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_each_step_is_full_newtons_answer_within_the_tolerance(dt):
    """Step by step from the same state and predictor, the simplified Newton's answer is
    within the Newton tolerance of full Newton's (measured: at most 0.15 tol), with fewer
    factorizations than iterations (the factors are kept across steps)."""
    scene, state = _kicked_cantilever(dt=dt)
    sim = Simulation(scene, state=state)
    tol = scene.numerics.newton_tol
    worst = 0.0
    for _ in range(150):
        status, y_full = _full_newton_answer(sim, dt)
        assert status == CONVERGED
        sim.step()
        assert sim.n_rejected == 0
        worst = max(worst, float(np.max(np.abs(sim.y - y_full) / sim.model.varscale)))
    assert worst <= 0.5 * tol, worst / tol
    newton = sim.stepper.newton_state
    assert newton[NS_FACTORIZATIONS] < 0.5 * sim.n_newton
    assert newton[NS_FALLBACKS] == 0


def test_a_failure_is_full_newtons_failure():
    """One iteration cannot follow a loaded rod: the step fails as with full Newton (the
    fallback tried it), the factor is dropped, and the rod at rest converges in one."""
    scene, state = _kicked_cantilever(max_newton=1)
    sim = Simulation(scene, state=state)
    st = sim.stepper
    full, _ = _full_newton_answer(sim, scene.numerics.dt)
    coef, _ = st.prepare(sim.y, sim.yd, sim.t, scene.numerics.dt)
    assert st.solve(sim.y, sim.yd, coef) == full != CONVERGED
    assert st.newton_state[NS_FACTOR] == 0.0 and st.newton_state[NS_FALLBACKS] == 1
    rest = Simulation(Scene.with_ends("CF", numerics=Numerics(N=16, dt=1e-3, max_newton=1)))
    rest.step()
    assert rest.n_newton == 1


def test_a_restored_snapshot_rebuilds_its_factor_and_replays_bit_for_bit():
    """The snapshot carries the point of the kept Jacobian: after a restore, in this
    simulation or a fresh one, the same factor is rebuilt and the steps are the same."""
    scene, state = _kicked_cantilever()
    sim = Simulation(scene, state=state)
    for _ in range(40):
        sim.step()
    snap = sim.get_state()
    assert snap.stepper["newton"][NS_FACTOR] == 1.0
    for _ in range(30):
        sim.step()
    first = sim.y.copy(), sim.n_newton
    for target in (sim, Simulation(scene, state=state)):
        target.set_state(snap)
        for _ in range(30):
            target.step()
        assert np.array_equal(target.y, first[0]) and target.n_newton == first[1]


def test_changed_step_coefficients_refactor():
    """A step of another size (here a landing step of advance_to) gets a fresh factor; so
    does the first generalized-α step after a backward-Euler start."""
    scene, state = _kicked_cantilever()
    sim = Simulation(scene, state=state, rates=None)          # backward-Euler first step
    newton = sim.stepper.newton_state
    sim.step()
    after_euler = newton[NS_FACTORIZATIONS]
    sim.step()                                               # ρ∞ member: other coefficients
    assert newton[NS_FACTORIZATIONS] > after_euler
    dt = scene.numerics.dt
    assert np.array_equal(newton[NS_COEF:NS_COEF + 4], sim.stepper.scheme.coefficients(dt))
    for _ in range(5):
        sim.step()
    before = newton[NS_FACTORIZATIONS]
    sim.advance_to(sim.t + 0.3 * dt)                         # one step of 0.3 dt
    assert newton[NS_FACTORIZATIONS] > before
    assert newton[NS_COEF] == pytest.approx(sim.stepper.scheme.coefficients(0.3 * dt)[0], rel=1e-9)


@pytest.mark.parametrize("scheme, newton, full", [
    ("generalized-alpha", "auto", False), ("midpoint", "auto", True),
    ("generalized-alpha", "full", True), ("midpoint", "simplified", False)])
def test_numerics_newton_chooses_the_solver(scheme, newton, full):
    """'auto': full Newton for the midpoint scheme (its exact energy balance), else simplified;
    a full-Newton stepper keeps no factor."""
    scene, state = _kicked_cantilever()
    scene = scene.replace(numerics=Numerics(N=16, dt=1e-3, scheme=scheme, newton=newton))
    sim = Simulation(scene, state=state)
    for _ in range(3):
        sim.step()
    assert sim.stepper.full_newton == full
    assert (sim.stepper.newton_state[NS_FACTORIZATIONS] == 0) == full


def test_a_step_converged_at_its_first_residual_keeps_no_unfactored_jacobian():
    """A step whose predictor already solves it (a rod at rest), with coefficients the kept
    factor does not fit, has assembled a Jacobian into the factor's storage without factoring
    it: it must not pass for a factor. Oracle: the next step, back at the old coefficients
    from a perturbed start, lands on the rest state (its residual assembled independently),
    without a fallback to full Newton (was: a ZeroDivisionError in the solve with that
    matrix)."""
    scene = Scene.with_ends("CF", fluid=Fluid(drag="linear"), loads=Loads(F=0.0),
                            numerics=Numerics(N=16, dt=0.01), t_end=1.0)
    sim = Simulation(scene)
    st, m = sim.stepper, sim.model
    y, yd = sim.y.copy(), np.zeros_like(sim.yd)
    rng = np.random.default_rng(1)
    perturbed = y + 1e-3 * rng.standard_normal(y.shape) * np.maximum(np.abs(y).max(0), 1e-2)

    def solve(dt, start):
        coef, _ = st.prepare(y, yd, 0.0, dt)
        st.y_new[:] = start
        return st.solve(y, yd, coef), coef
    assert solve(0.01, perturbed)[0] == CONVERGED and st.newton_state[NS_FACTOR] == 1.0
    assert solve(0.03, y)[0] == CONVERGED and st.newton_out[0] == 1    # its first residual
    status, coef = solve(0.01, perturbed)
    assert status == CONVERGED and st.newton_state[NS_FALLBACKS] == 0
    res, ab = np.empty_like(st.res), np.empty_like(st.ab)
    largest = assemble(st.y_new, y, yd, st.hist, m.par, m.flags, st.fext_new, coef, m.bc_idx,
                       m.bc_val, m.rowscale, m.varscale, res, ab, False)
    assert largest <= scene.numerics.newton_tol
    assert np.abs(st.y_new - y).max() <= 1e-6 * np.abs(perturbed - y).max()
