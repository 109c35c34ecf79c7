"""Hard cases of issue 5 stay stable: each finishes, keeps its supports and its energy balance,
and its key output converges under refinement.

The scenes, the refinement ladders and the measurements are in ``rodfmu.scenes.hard_cases``
(``benchmarks/hard_cases.py`` runs longer ladders of the same cases and writes
``docs/hard_cases.md``); what must hold is written here. Every case runs its short ladder (three
levels; five for ``rho1-strong-torsion``), coarse to fine, and must:

1. finish without SolverError, non-finite values or energy created from nothing
   (``hard_cases.Diverged``);
2. keep the rebuilt centerline on its supports: the far end of an FF/PF rod stays at its
   pin or clamp to round-off (1e-10 L: the supports are held at position level), and a free
   end goes where its own velocity took it, to the O(ds²) of rebuilding positions from κ: that
   error must fall at order ≥ 1.5 when ds is halved, and must not grow when only dt is refined;
3. keep the energy balance: |E_balance| relative to the energy scale falls strictly along
   the ladder (with the midpoint scheme, which conserves it exactly, it must be below the
   Newton tolerance at every level);
4. converge in its key output: the differences between levels shrink (Cauchy); cases that
   claim order 2 must show an observed order ≥ 1.5 on the finest pair.

Case-specific oracles (the linearised frequency of a kicked state, the decay factor of
gen-α for unresolved torsional waves, Beck's flutter growth, the swirl reversals) follow
below the generic test.
"""
import math

import numpy as np
import pytest

from rodfmu import Fluid, Simulation
from rodfmu.base_state import base_state, linearized_eigenvalues
from rodfmu.scenes import hard_cases as hc

ORDER_MIN = 1.5      # observed order accepted for a second-order claim (scheme order 2)

XFAIL: dict = {}       # case id -> reason, for a case that is known to fail (strict)
TESTED = [c.id for c in hc.CASES]


def _param(case_id):
    if case_id in XFAIL:
        return pytest.param(case_id, id=case_id,
                            marks=pytest.mark.xfail(strict=True, reason=XFAIL[case_id]))
    return pytest.param(case_id, id=case_id)


_LADDERS: dict = {}


def ladder(case_id):
    """The case's test ladder, run once per session (the oracles below reuse it)."""
    if case_id not in _LADDERS:
        _LADDERS[case_id] = hc.run_ladder(hc.BY_ID[case_id])
    return _LADDERS[case_id]


def _n_refined(runs):
    return len({r.N for r in runs}) == len(runs)


@pytest.mark.parametrize("case_id", [_param(c) for c in TESTED])
def test_hard_case_is_stable_and_converges(case_id):
    """Points 1–4 of the module docstring on the case's three-level ladder."""
    case = hc.BY_ID[case_id]
    runs = ladder(case_id)
    for r in runs:
        assert all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in r.results.values())
        assert r.n_steps >= round(r.t_end / r.dt)
    # 2. supports: a held far end to round-off (projection, docs/supports.md); a free end
    #    where its velocity took it, to the O(ds²) of the rebuild
    err = np.array([r.support_error for r in runs])
    far = case.setup(*case.short[0])[0].end.kind
    if far in ("clamped", "pinned", "sliding"):
        assert err.max() < 1e-10 * case.setup(*case.short[0])[0].rod.L, err
    elif _n_refined(runs):
        assert np.all(np.diff(err) < 0), err
        assert math.log2(err[-2] / err[-1]) >= ORDER_MIN, err
    else:
        assert err[-1] <= err[0], err
    # 3. energy balance: falls with the step; the midpoint scheme's is exact at every level
    #    (to the Newton tolerance: a discrete conservation law, tests/test_midpoint.py)
    rel = np.array([r.relative_balance for r in runs])
    numerics = case.setup(*case.short[0])[0].numerics
    if numerics.scheme == "midpoint":
        assert rel.max() < numerics.newton_tol, rel
    else:
        assert np.all(np.diff(rel) < 0), rel
    # 4. key output
    d = hc.differences([r.key for r in runs])
    assert d[1] < d[0], ([r.key for r in runs], d)
    if case.claim == "order 2":
        assert hc.observed_orders(d)[-1] >= ORDER_MIN, d


# --- case-specific oracles ------------------------------------------------------------------------
def test_morison_at_rest_oscillates_at_the_linearised_frequency():
    """The kicked base state oscillates at ω of the linearised undamped dynamics at the same N
    (eigenvalues of the in-plane linearisation, no time stepping); the gap is the time-stepping
    error, O(dt²). Newton needs no more iterations than without drag: the kink of |v × t| at
    v = 0 costs nothing (to 1 %: the simplified Newton keeps its factorization across steps,
    so its count moves by a few iterations with any change of the Jacobian)."""
    runs = ladder("morison-at-rest")
    gaps = []
    for r in runs:
        bs = base_state("FF", 0.3, N=r.N)
        lam, _ = linearized_eigenvalues("FF", bs.rod, bs.state, family="planar")
        omegas = np.abs(lam.imag)
        nearest = omegas[np.argmin(np.abs(omegas - r.key[0]))]
        gaps.append(abs(r.key[0] - nearest))
    assert gaps[1] < gaps[0] and math.log2(gaps[1] / gaps[2]) >= ORDER_MIN, gaps
    coarse = runs[0]
    case = hc.BY_ID["morison-at-rest"]
    scene, state, rates = case.setup(coarse.N, coarse.dt)
    sim = Simulation(scene.replace(fluid=Fluid(drag="none")), state=state, rates=rates)
    sim.advance_to(coarse.t_end)
    assert coarse.n_newton <= 1.01 * sim.n_newton and coarse.n_rejected == 0


def test_strong_torsion_without_numerical_damping_needs_the_midpoint_rule():
    """``rho1-strong-torsion`` with the trapezoidal rule (generalized-α, ρ∞ = 1) at
    dt = 0.005 s (ω_t dt = 3.1) creates energy from nothing (E from 0.79 J past 1.6 J within
    5 s); the midpoint rule at the same step, and at dt = 0.01 s, keeps E to the Newton
    tolerance (the generic test refines its ladder from dt = 0.005 s)."""
    case = hc.BY_ID["rho1-strong-torsion"]
    with pytest.raises(hc.Diverged):
        hc.run_level(hc.with_scheme(case, "generalized-alpha"), 16, 0.005, case.t_short)
    for dt in (0.01, 0.005):
        run = hc.run_level(case, 16, dt, case.t_short)
        assert run.relative_balance < case.setup(16, dt)[0].numerics.newton_tol, run.balance


def _gen_alpha_torsion_decay(rho_inf, omega_dt, steps):
    """Energy of one undamped mode ÿ = −ω² y (first-order form) after k gen-α steps, relative to
    the start, from the amplification matrix of Jansen, Whiting & Hulbert (2000) built here."""
    am = (3.0 - rho_inf) / (2.0 * (1.0 + rho_inf))
    af = 1.0 / (1.0 + rho_inf)
    g = 0.5 + am - af
    A = np.array([[0.0, -omega_dt], [omega_dt, 0.0]])           # time in units of dt
    I, Z = np.eye(2), np.zeros((2, 2))
    lhs = np.block([[-af * A, am * I], [I, -g * I]])
    rhs = np.block([[(1.0 - af) * A, -(1.0 - am) * I], [I, (1.0 - g) * I]])
    G = np.linalg.solve(lhs, rhs)
    x = np.array([1.0, 0.0, 0.0, omega_dt])                      # consistent rate ẏ = A y
    out = []
    for _ in range(steps):
        x = G @ x
        out.append(x[0] ** 2 + x[1] ** 2)
    return np.array(out)


@pytest.mark.parametrize("case_id", ["coarse-dt-damps-torsion", "coarse-dt-strong-torsion"])
def test_coarse_steps_damp_torsional_waves_as_gen_alpha_predicts(case_id):
    """With dt ≫ the torsional period, each step multiplies the energy of the (unresolved)
    fundamental torsional wave by the gen-α amplification at ω_t dt: measured against the 2×2
    linear analysis, with ω_t = (π/2L) √(GJ/ρJ_p) of the cantilever, while the rod bends in 3D.
    The sources of disagreement are the box scheme's dispersion (≈ 1e-3 at N = 16) and the
    bending–torsion coupling, hence rtol = 1 %."""
    rod = hc.ROD
    omega_t = math.pi / (2.0 * rod.L) * math.sqrt(rod.GJ / rod.rotary_inertia[2])
    for r in ladder(case_id):
        e = r.extra["torsion_steps"]
        measured = e[1:] / e[0]
        predicted = _gen_alpha_torsion_decay(0.5, omega_t * r.dt, len(measured))
        assert np.allclose(measured, predicted, rtol=0.01), (r.dt, measured, predicted)


def test_beck_column_at_twice_flutter_load_grows_to_a_limit_cycle():
    """Above Beck's load the motion is driven by the tip follower force, not by the kick: over
    the second half of the run the follower force does orders of magnitude more work than the
    kick ever did (and the drag dissipates it: the balance test above). The limit cycle's
    amplitude converges."""
    runs = ladder("beck-2x")
    for r in runs:
        res = r.results
        w = res["W_follower"]
        late = w[-1] - np.interp(0.5 * r.t_end, res["t"], w)
        assert late > 100.0 * res["W_applied"][-1], (late, res["W_applied"][-1])
    amp = [r.extra["amplitude"] for r in runs]
    d = hc.differences(amp)
    assert d[1] < d[0], amp


def test_pf_follower_toward_the_pin_decays():
    """Paper: no instability when the follower force points from the clamp to the pin. The
    kinetic energy's envelope falls from quarter to quarter of the run at every level."""
    for r in ladder("pf-follower-toward-pin"):
        t, ek = r.results["t"], r.results["E_kin"]
        q = [ek[(t >= a * r.t_end) & (t < (a + 0.25) * r.t_end)].max() for a in (0, .25, .5, .75)]
        assert np.all(np.diff(q) < 0), q


def test_twisted_ff_rod_swirls_without_the_drift_flips():
    """The twisted FF base state swirls under F = 1 N/m. At this coarse resolution (N = 32,
    dt = 0.1 s) it used to reverse twice (≈ 790 s and 1190 s) when the far clamp was held only
    through its velocities: those flips were the drift of the rebuilt far clamp (docs/supports.md).
    With the supports held at position level the swirl keeps its sense over the whole 1300 s
    and its rate at the end is within 20 % of its rate after start-up."""
    N, dt, t_end = hc.SWIRL_FLIPS_SHORT
    run = hc.swirl_flip_run(N, dt, t_end)
    f = hc.flips(run.results)
    assert f.n_flips == 0, f.flip_times
    assert run.support_error < 1e-10 * 8.0                   # L = 8 m
    t, r = run.results["t"], run.results["r_mid"]
    phi = np.unwrap(np.arctan2(r[:, 1], r[:, 0]))
    early = np.polyfit(t[(t > 50) & (t < 200)], phi[(t > 50) & (t < 200)], 1)[0]
    late = np.polyfit(t[t > t_end - 150], phi[t > t_end - 150], 1)[0]
    assert abs(early) > 0.05 and np.sign(late) == np.sign(early)
    assert abs(late / early - 1.0) < 0.2, (early, late)
