"""Supports held at position level (docs/supports.md).

Oracles: the rank of the static problem (the continuum FF and PF rods have exactly one
neutral direction, the rotation about e3 with the sections untwisting), Newton's third law on
the whole rod (the support reactions of an equilibrium balance, a discrete conservation law of
the Cayley-map rebuild), the requested geometry (twisted states at the asked slack), the
return of a flapped rod to its unique base state, and the order in dt of the far support's
drift without projection: with the geometric compatibility rows the pose is an exact invariant
of the semi-discrete equations, so only the time integrator moves it (O(dt²)); with the plain
box rows it drifts at a rate that no dt removes.
"""
import numpy as np
import pytest

from rodfmu import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.base_state import base_state, static_jacobian
from rodfmu.core.kinematics import reconstruct
from rodfmu.core.supports import (SUPPORT_CLAMP, SUPPORT_HINGE, SUPPORT_PIN, SUPPORT_SLIDE,
                                  support_error, support_jacobian)

CASES = [("FF", 0.3, 0.8, "planar"), ("FF", 0.65, 0.8, "twisted"), ("PF", 0.4, 0.8, "planar")]


@pytest.mark.parametrize("ends, slack, A, branch", CASES)
@pytest.mark.parametrize("N", [16, 24])
def test_static_jacobian_has_only_the_neutral_rotation_as_null_space(ends, slack, A, branch, N):
    bs = base_state(ends, slack, rod=Rod(A=A), N=N)
    assert bs.branch == branch
    sv = np.linalg.svd(static_jacobian(ends, bs.rod, bs.state), compute_uv=False)
    # measured: smallest ~1e-16, next 1e-3 … 2e-2 (relative to the largest, ~1e2)
    assert sv[-1] < 1e-12 * sv[0]
    assert sv[-2] > 1e-6 * sv[0]


@pytest.mark.parametrize("ends, slack, A, branch", CASES)
@pytest.mark.parametrize("N", [16, 32])
def test_support_reactions_balance_at_rest_and_the_slack_is_the_one_asked(ends, slack, A, branch, N):
    bs = base_state(ends, slack, rod=Rod(A=A), N=N)
    r, L = bs.centerline, bs.rod.L
    loads = bs.end_loads
    P = np.linalg.norm(loads["F0"])
    assert np.abs(loads["F0"] + loads["FL"]).max() < 1e-10 * P
    moment = loads["M0"] + loads["ML"] + np.cross(r[-1] - r[0], loads["FL"])
    assert np.abs(moment).max() < 1e-10 * P * L
    assert np.abs(r[-1] - r[0] - [0.0, 0.0, L * (1.0 - slack)]).max() < 1e-11 * L


def _kbar(y):
    """κ̄ (N, 3) [1/m]: the cell strains of the box rows."""
    return 0.5 * (y[1:, :3] + y[:-1, :3])


def test_a_flapped_rod_returns_to_its_base_state():
    """25 s of flapping far past onset, then rest (F = 0, a damping fluid): the clamp load is
    the base state's again, at every N: the equilibrium on the support is unique, and the
    support held in the step leaves nothing of the flapping behind (measured 1.3e-10 at
    N = 16 and 32 after 120 s of rest, where E_kin is 1e-20 J: the decay, not the scheme; the
    projection after each step left 1.4e-5 and 7.1e-6, the velocity-level supports of before
    3.3e-2 at N = 32)."""
    errors = []
    for N in (16, 32):
        bs = base_state("FF", 0.3, N=N)
        flap = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                        numerics=Numerics(N=N, dt=0.01), t_end=25.0,
                        perturbation=Perturbation(amplitude=0.05, plane="in"),
                        outputs=Outputs(every=100))
        sim = Simulation(flap, state=bs.state, rates=np.zeros_like(bs.state))
        sim.run()
        assert sim.results["E_kin"].max() > 1.0                      # it really flapped
        c = 2.0 * bs.rod.m / bs.rod.time_scale
        rest = bs.scene(fluid=Fluid(drag="linear", c_n=c, c_t=c), numerics=Numerics(N=N, dt=0.05),
                        t_end=120.0, outputs=Outputs(every=100))
        calm = Simulation(rest, state=sim.y, rates=sim.yd)
        calm.run()
        out = calm.outputs()
        errors.append(abs(out["FL"][2] / bs.end_loads["FL"][2] - 1.0))
    assert max(errors) < 1e-8


def _far_drift(rows, dt, N=16, t_end=10.0):
    """Far-clamp tilt [rad] of the twisted swirl after t_end with the projection off (the far
    end 'driven' at zero velocity: the same end rows as a clamp, but no position constraint)."""
    bs = base_state("FF", 0.65, N=N)
    still = End("driven", motion=lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    scene = Scene(rod=bs.rod, start=End("clamped"), end=still, fluid=Fluid(drag="morison"),
                  loads=Loads(F=2.0), numerics=Numerics(N=N, dt=dt, compatibility=rows,
                                                        newton_tol=1e-12),
                  outputs=Outputs(energies=False, end_loads=False, omega3_mid=False), t_end=t_end)
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    q, r = sim.frames(), sim.centerline()
    sim.run()
    g = np.zeros(6)
    support_error(_kbar(sim.y), bs.rod.L / N, q[0], r[0], q[-1].copy(), r[-1].copy(), SUPPORT_CLAMP,
                  np.empty((N + 1, 4)), np.empty((N + 1, 3)), g)
    return np.linalg.norm(g[3:])


def test_geometric_rows_make_the_far_pose_an_invariant_up_to_the_time_error():
    geo = [_far_drift("geometric", dt) for dt in (0.04, 0.02)]
    box = [_far_drift("box", dt) for dt in (0.04, 0.02)]
    assert 1.8 < np.log2(geo[0] / geo[1]) < 2.6          # O(dt²): measured 2.1
    assert box[1] > 0.5 * box[0]                          # does not shrink with dt
    assert geo[1] < 0.2 * box[1]


@pytest.mark.parametrize("stretched", [False, True])
@pytest.mark.parametrize("kind", [SUPPORT_CLAMP, SUPPORT_PIN, SUPPORT_SLIDE, SUPPORT_HINGE])
def test_support_jacobian_matches_finite_differences(kind, stretched):
    """At g = 0 (the support where the rod's far end is) for every kind; the hinge's rows
    (position, and its axis a2 along the support's s2) are exact off the support too. Also
    for a rod that stretches and shears: its cell strains have six columns, the chords
    (r̄ + x × r̄)/(1 + |x|²) with r̄ = a3 + C f̄ (held fixed: ∂g/∂κ at fixed f)."""
    rng = np.random.default_rng(kind)
    N, L = 7, 2.0
    ds = L / N
    y = np.zeros((N + 1, 12))
    y[:, :3] = rng.normal(size=(N + 1, 3))           # bent and twisted, O(1) turns [1/m]
    strains = np.array([0.0, 0.0, 1.0]) + 0.2 * rng.normal(size=(N, 3))

    def _kbar(yk):
        kbar = 0.5 * (yk[1:, :3] + yk[:-1, :3])
        return np.hstack([kbar, strains]) if stretched else kbar

    q0, r0 = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    quats, cl = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    reconstruct(_kbar(y), ds, q0, r0, quats, cl)
    poses = [(quats[-1].copy(), cl[-1].copy())]
    if kind == SUPPORT_HINGE:
        q_off = quats[-1] + 0.2 * rng.normal(size=4)
        poses.append((q_off / np.linalg.norm(q_off), cl[-1] + 0.1 * L))

    def g_of(yk, q_s, r_s):
        g = np.zeros(6)
        m = support_error(_kbar(yk), ds, q0, r0, q_s, r_s, kind, np.empty((N + 1, 4)),
                          np.empty((N + 1, 3)), g)
        return g[:m]

    for q_s, r_s in poses:
        g = np.zeros(6)
        m = support_error(_kbar(y), ds, q0, r0, q_s, r_s, kind, quats, cl, g)
        J = np.zeros((6, 3 * (N + 1)))
        assert support_jacobian(_kbar(y), ds, q_s, kind, quats, cl, J) == m
        J_fd = np.zeros((m, 3 * (N + 1)))
        for c in range(3 * (N + 1)):
            h = 1e-6
            yp, ym = y.copy(), y.copy()
            yp[c // 3, c % 3] += h
            ym[c // 3, c % 3] -= h
            J_fd[:, c] = (g_of(yp, q_s, r_s) - g_of(ym, q_s, r_s)) / (2 * h)
        # central differences with h = 1e-6: truncation ~h² |g'''|, round-off ~1e-16/h
        assert np.abs(J[:m] - J_fd).max() <= 1e-8 * np.abs(J_fd).max()
