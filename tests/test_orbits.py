"""Periodic orbits and rotating waves computed directly, against the time stepper.

Oracles: central differences of the step map (its tangent), the public Simulation
(time stepping with the same scheme: an orbit is its attractor, a rotating wave its
swirl), the rotation about e3 being an exact symmetry of the discrete map (its
multiplier is 1 to round-off), and the decay onto a stable orbit at the rate its
leading multiplier predicts.
"""
import hashlib

import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Simulation
from rodfmu.base_state import base_state
from rodfmu.core import layout as lay
from rodfmu.orbits import StepMap
from rodfmu.budget import BudgetError
from rodfmu.orbits.branches import orbit_branch
from rodfmu.orbits.krylov import Period
from rodfmu.orbits.periodic import find_periodic_orbit, guess_from_run, monodromy
from rodfmu.orbits.newton_log import ROUND_OFF_FACTOR, not_converged, round_off_level, stop_test
from rodfmu.orbits.rotating import find_rotating_wave, omega_guess
from rodfmu.orbits.symmetry import rotate

N_FLAP, DT = 8, 0.02
F_FLAP = 12.0                 # FF slack 0.3: a planar cycle (small, docs/orbits.md), stable in 3D at N = 8
N_SWIRL, F_SWIRL = 12, 2.0    # FF slack 0.65, A = 0.8: the twisted swirl


def _flapping_map():
    bs = base_state("FF", 0.3, N=N_FLAP)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F_FLAP),
                     numerics=Numerics(N=N_FLAP, dt=DT))
    return bs, StepMap(scene, state=bs.state)


@pytest.fixture(scope="module")
def flapping_guess():
    bs, m = _flapping_map()
    y = bs.state.copy()
    y[:, lay.VEL] = 1e-2 * np.sin(np.pi * np.arange(N_FLAP + 1) / N_FLAP)
    x_guess, T = guess_from_run(m, m.pack(y, np.zeros_like(y)), DT, 60.0,
                                lambda x: m.unpack(x)[0][N_FLAP // 2, lay.VEL])
    return bs, m, x_guess, T


@pytest.fixture(scope="module")
def flapping(flapping_guess):
    bs, m, x_guess, T = flapping_guess
    orbit = find_periodic_orbit(m, x_guess, T, int(round(T / DT)), tol=1e-10, method="dense")
    return bs, m, orbit


def test_step_tangent_equals_central_differences(flapping):
    _, m, orbit = flapping
    x = orbit.x0
    dt = orbit.T / orbit.steps
    _, rec = m.step(x, dt, keep=True)
    rng = np.random.default_rng(1)
    V = rng.standard_normal((m.n, 3)) * m.scales()[:, None]
    W = m.tangent(rec, V)
    eps = 1e-5
    fd = np.column_stack([(m.step(x + eps * v, dt) - m.step(x - eps * v, dt)) / (2 * eps)
                          for v in V.T])
    assert np.abs(fd - W).max() / np.abs(W).max() < 1e-8
    for name, h in (("dt", 1e-4 * dt), ("F", 1e-3)):
        d = m.dstep(rec, dt, name)
        if name == "dt":
            fd = (m.step(x, dt + h) - m.step(x, dt - h)) / (2 * h)
        else:
            m.set("F", F_FLAP + h)
            a = m.step(x, dt)
            m.set("F", F_FLAP - h)
            b = m.step(x, dt)
            m.set("F", F_FLAP)
            fd = (a - b) / (2 * h)
        assert np.abs(fd - d).max() / np.abs(d).max() < 1e-6, name


def test_orbit_is_what_the_time_stepper_repeats(flapping):
    """The public Simulation, started on the orbit with dt = T/M, comes back to the start
    after every M steps and crosses mid-span at intervals T (to 1e-6 relative). The orbit is
    one of the stepper with the far support projected after each step (rodfmu.orbits.flow):
    the Simulation runs with that too."""
    bs, m, orbit = flapping
    y0, yd0 = m.unpack(orbit.x0)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F_FLAP),
                     numerics=Numerics(N=N_FLAP, dt=orbit.T / orbit.steps, supports="projection"),
                     outputs=Outputs(state=True, energies=False, end_loads=False),
                     t_end=20 * orbit.T)
    r = Simulation(scene, state=y0.copy(), rates=yd0.copy()).run()
    state, t = r["state"], r["t"]
    back = state[orbit.steps * np.arange(1, 21)]
    scale = m.scales()[:m.ny].reshape(y0.shape)
    assert np.abs((back - y0) / scale).max() < 1e-7 * np.abs(y0 / scale).max()
    v = state[:, N_FLAP // 2, lay.VEL]
    up = np.nonzero((v[:-1] < 0) & (v[1:] >= 0))[0]
    crossings = t[up] - v[up] * (t[up + 1] - t[up]) / (v[up + 1] - v[up])
    period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    assert abs(period / orbit.T - 1.0) < 1e-6


def test_special_multipliers(flapping):
    """The rotation about e3 is an exact symmetry of the discrete map: its multiplier is 1 to
    round-off. The time shift is not (the map has a step): its multiplier differs from 1 by
    the scheme's error over a period, O(dt²) — far below the stepper's own error estimate."""
    _, m, orbit = flapping
    assert abs(orbit.neutral - 1.0) < 1e-9
    assert abs(orbit.trivial - 1.0) < 1e-3
    assert orbit.stable and orbit.in_plane is not None


def test_stepper_decays_onto_the_orbit_at_the_leading_multiplier(flapping):
    """Kicked along the leading Floquet mode, the nonlinear time stepper's deviation from the
    orbit, read through that mode's left eigenvector, is multiplied by the leading multiplier
    (modulus and phase) every period."""
    _, m, orbit = flapping
    s = m.scales()
    _, M, _ = monodromy(m, orbit.x0, orbit.T, orbit.steps)
    mu, right = np.linalg.eig(M)
    lead = int(np.argmin(np.abs(mu - orbit.leading)))
    left = np.linalg.inv(right)[lead]
    x = orbit.x0 + 1e-6 * np.real(right[:, lead]) * s
    dt = orbit.T / orbit.steps
    c = []
    for _ in range(12):
        x = m.flow(x, dt, orbit.steps)
        c.append(left @ ((x - orbit.x0) / s))
    ratios = np.array(c[1:]) / np.array(c[:-1])
    assert abs(orbit.leading) < 1.0
    assert np.abs(ratios - orbit.leading).max() < 1e-4, (ratios, orbit.leading)


def test_monodromy_products_are_the_dense_monodromys(flapping):
    """One pass of the matrix-free tangent (a directional difference of the support
    projection per step) gives M v of the dense monodromy (its whole Jacobian per step).

    Both differences of the projection carry a round-off of about ε/h ≈ 2e-10 of κ's scale
    (h = 1e-6/L), and they differ in where it lands: one step agrees to 1e-11, a period of
    35 steps, through transients 2000× the direction's size, to 1e-6 of the largest entry."""
    _, m, orbit = flapping
    dt = orbit.T / orbit.steps
    _, dense = m.step(orbit.x0, dt, keep=True)
    _, products = m.step(orbit.x0, dt, keep="products")
    rng = np.random.default_rng(3)
    V = rng.standard_normal((m.n, 2)) * m.scales()[:, None]
    a, b = m.tangent(dense, V), m.tangent(products, V)
    assert np.abs(a - b).max() < 1e-11 * np.abs(a).max()
    _, M, _ = monodromy(m, orbit.x0, orbit.T, orbit.steps)
    period = Period(m, orbit.x0, orbit.T, orbit.steps)
    for v in rng.standard_normal((3, m.n)):
        Mv = M @ v
        assert np.abs(period.apply(v) - Mv).max() < 1e-6 * np.abs(Mv).max()


def test_newton_krylov_finds_the_dense_solvers_orbit_and_multipliers(flapping_guess, flapping):
    """From the same guess, Newton–Krylov with Arnoldi (no monodromy matrix) lands on the
    orbit of the dense solver, and its leading multipliers are the dense eigenvalues'."""
    _, m, x_guess, T = flapping_guess
    _, _, dense = flapping
    orbit = find_periodic_orbit(m, x_guess, T, int(round(T / DT)), tol=1e-10, method="krylov")
    assert abs(orbit.T / dense.T - 1.0) < 1e-10
    assert orbit.residual < 1e-10 and all("krylov" in h for h in orbit.history)
    assert abs(orbit.neutral - 1.0) < 1e-8 and abs(orbit.trivial - dense.trivial) < 1e-7
    for lead, full in ((orbit.in_plane, dense.in_plane), (orbit.out_of_plane, dense.out_of_plane)):
        for mu in full[:4]:   # well inside the Arnoldi window: its tail may be less converged
            assert np.abs(lead - mu).min() < 1e-7, (mu, lead)


def test_orbit_branch_on_monodromy_products_follows_the_dense_branch(flapping):
    """Continued in F on monodromy products (GMRES, Arnoldi), the branch has the points, the
    periods and the leading multipliers of the continuation on the dense monodromy."""
    _, m, orbit = flapping
    runs = []
    for method in ("dense", "krylov"):
        m.set("F", F_FLAP)
        runs.append(orbit_branch(m, orbit, "F", 8.0, ds=0.05, ds_max=0.4, max_points=4,
                                 method=method))
    m.set("F", F_FLAP)
    dense, krylov = runs
    assert len(dense.points) == len(krylov.points) == 4
    assert np.abs(krylov.p() - dense.p()).max() < 1e-7
    assert np.abs(krylov.values("T") / dense.values("T") - 1.0).max() < 1e-9
    lead_k, lead_d = krylov.values("leading"), dense.values("leading")   # either of a pair
    assert np.abs(lead_k.real - lead_d.real).max() < 1e-6
    assert np.abs(np.abs(lead_k.imag) - np.abs(lead_d.imag)).max() < 1e-6


def test_newton_krylov_off_the_coordinate_planes(flapping_guess, flapping):
    """Turned by 0.3 rad about e3, the orbit lies in no coordinate plane: the general path
    (the bordered system with its turn column, the special multipliers told apart by their
    Arnoldi eigenvectors) finds the period and the multipliers of the planar dense solve,
    since the turn is an exact symmetry of the map; the end state's turn comes out at 0."""
    _, m, x_guess, T = flapping_guess
    _, _, dense = flapping
    orbit = find_periodic_orbit(m, rotate(x_guess, 0.3, N_FLAP + 1), T, dense.steps,
                                method="krylov")
    assert orbit.in_plane is None
    assert abs(orbit.T / dense.T - 1.0) < 1e-10
    assert abs(orbit.neutral - 1.0) < 1e-8 and abs(orbit.trivial - dense.trivial) < 1e-7
    for mu in dense.multipliers[:4]:
        assert np.abs(orbit.multipliers - mu).min() < 1e-7, (mu, orbit.multipliers)
    assert orbit.history[-1]["turn"] < 1e-9


def test_a_period_too_large_to_record_is_refused_with_its_numbers(flapping):
    _, m, orbit = flapping
    with pytest.raises(BudgetError, match=r"GiB at N = 8 \(step 1 of"):
        Period(m, orbit.x0, orbit.T, orbit.steps, max_bytes=1000)
    with pytest.raises(ValueError, match="method"):
        find_periodic_orbit(m, orbit.x0, orbit.T, orbit.steps, method="sparse")


def test_rotating_wave_turns_at_the_time_steppers_swirl_rate():
    bs = base_state("FF", 0.65, N=N_SWIRL)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F_SWIRL),
                     numerics=Numerics(N=N_SWIRL, dt=DT), t_end=80.0,
                     outputs=Outputs(end_loads=True, every=5))
    m = StepMap(scene, state=bs.state)
    x_guess, Omega = omega_guess(m, m.pack(bs.state, np.zeros_like(bs.state)), DT, 20.0)
    wave = find_rotating_wave(m, x_guess, Omega, DT)
    assert abs(wave.neutral - 1.0) < 1e-8
    assert wave.stable
    r = Simulation(scene, state=bs.state).run()
    t, mid = r["t"], r["r_mid"]
    late = t > 60.0
    phi = np.unwrap(np.arctan2(mid[:, 1], mid[:, 0]))
    rate = np.polyfit(t[late], phi[late], 1)[0]
    assert abs(rate / wave.Omega - 1.0) < 1e-6, (rate, wave.Omega)


def test_orbit_command(tmp_path, capsys):
    from rodfmu.cli import main
    assert main(["orbit", "--ends", "FF", "--slack", "2", "--F", "2"]) == 2
    assert "slack must be in [0.0001, 0.7]" in capsys.readouterr().err
    out = tmp_path / "swirl.json"
    assert main(["orbit", "--ends", "FF", "--slack", "0.65", "--F", "2", "--N", str(N_SWIRL),
                 "--kind", "wave", "--settle", "20", "--json", str(out)]) == 0
    import json
    result = json.loads(out.read_text())
    assert result["stable"] and abs(result["Omega"]) > 0.5


# --- Newton's stop rule (rodfmu.orbits.newton_log) on problems whose achievable residual is known


def _noisy(x, eta):
    """η times a pseudo-random vector in [-1, 1] that changes with every bit of ``x``: round-off
    of known amplitude."""
    seed = int.from_bytes(hashlib.blake2b(x.tobytes(), digest_size=8).digest(), "little")
    return eta * np.random.default_rng(seed).uniform(-1.0, 1.0, x.shape)


def _ill_conditioned(n=20, condition=1e4):
    """(A, b, x*) with A symmetric of the given condition number, x* = A⁻¹ b exactly O(1)."""
    q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((n, n)))
    A = q @ np.diag(np.geomspace(1.0, 1.0 / condition, n)) @ q.T
    x_star = np.linspace(1.0, 2.0, n)
    return A, A @ x_star, x_star


def _newton(residual_of, jacobian_of, x, tol, max_iter):
    """A plain Newton with the orbit solvers' stop rule: (x, how it stopped, history)."""
    history = []
    for it in range(1, max_iter + 1):
        r = residual_of(x)
        size = np.abs(x).max()
        delta = np.linalg.solve(jacobian_of(x), -r)
        stop = stop_test(history, False, it, np.abs(r).max() / size,
                         np.abs(delta).max() / size, tol, "x1", x[0], "",
                         lambda: round_off_level(residual_of, x, size))
        if stop == "round-off":
            return x, stop, history
        x = x + delta
        if stop == "converged":
            return x, stop, history
    raise not_converged("test problem", max_iter, history)


def test_round_off_level_is_the_residuals_noise():
    """On A x − b plus noise of amplitude η the estimate is η's range: between η and 2η (the
    largest of 3 × 20 differences of two uniform draws; A's own round-off is 1e-16)."""
    A, b, x_star = _ill_conditioned()
    eta = 1e-12
    level = round_off_level(lambda x: A @ x - b + _noisy(x, eta), x_star, 1.0)
    assert eta < level <= 2 * eta


def test_newton_accepts_a_residual_at_its_round_off():
    """Condition 1e4 and noise 1e-14: the achievable residual is ≈ 1e-14, the update then
    ≈ 1e-10 > tol forever (the swirl at A = 1.0's case). Newton stops at round-off, and the
    solution is x* to the condition times the noise."""
    A, b, x_star = _ill_conditioned()
    eta, tol = 1e-14, 1e-11
    x, stop, history = _newton(lambda x: A @ x - b + _noisy(x, eta), lambda x: A,
                               x_star + 0.1, tol, 20)
    assert stop == "round-off"
    assert history[-1]["update"] > tol and history[-1]["residual"] <= 2 * eta
    assert np.abs(x - x_star).max() < 1e4 * 2 * eta * np.sqrt(x.size)


def test_newton_refuses_a_stagnation_above_round_off():
    """r = x² (a double root): Newton only halves x, so relative to |x| the residual (x² / x)
    falls below tol while the update stays 1/2, and the residual stays 1e15 times above its
    round-off (≈ 4 ε x² / x): not accepted, and the failure names residual, update and
    round-off level."""
    with pytest.raises(RuntimeError, match=r"residual .*update 0.5.*round-off level"):
        _newton(lambda x: x * x, lambda x: np.diag(2 * x), np.ones(3), 1e-11, 45)


def _twisted_map(F):
    """(step map, state) of the FF rod at slack 0.65, A = 0.8 (the swirl's scene) at load F,
    started on the static twisted base state with zero rates."""
    bs = base_state("FF", 0.65, N=N_SWIRL)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N_SWIRL, dt=DT)), state=bs.state)
    return m, m.pack(bs.state, np.zeros_like(bs.state))


def test_rotating_wave_solver_accepts_the_static_twisted_state_at_round_off():
    """At F = 0 the twisted base state (rodfmu.base_state's solver, not the step map) is a
    rotating wave with Ω = 0. Its residual is round-off, but the bordered Jacobian is nearly
    singular there, so the Newton update computed from that round-off stays above tol: the
    solver stops at round-off on the first iterate, the base state itself."""
    m, x = _twisted_map(0.0)
    wave = find_rotating_wave(m, x, 0.0, DT)
    last = wave.history[-1]
    assert last["update"] > 1e-11 and last["residual"] <= 1e-11
    assert last["residual"] <= ROUND_OFF_FACTOR * last["round_off"]
    assert wave.iterations == 1 and wave.Omega == 0.0 and np.array_equal(wave.x, x)


def test_rotating_wave_solver_names_residual_and_update_when_it_fails():
    """From the F = 0 base state at F = 2 N/m the swirl is far: two iterations do not get there."""
    m, x = _twisted_map(F_SWIRL)
    with pytest.raises(RuntimeError, match=r"rotating wave: Newton did not converge in 2 "
                                           r"iterations \(residual [0-9.e+-]+, update [0-9.e+-]+\)"):
        find_rotating_wave(m, x, 0.0, DT, max_iter=2)


def test_orbits_stand_on_the_steppers_public_face():
    """rodfmu.orbits reaches the core only for the state layout (the meaning of the columns);
    the band layout, the Newton status codes and the support codes stay behind the stepper
    (rodfmu.stepper, rodfmu.step_tangent), so the core can change without touching orbits."""
    import ast
    from pathlib import Path
    import rodfmu.orbits
    reached = set()
    for path in Path(rodfmu.orbits.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and (
                    node.module.startswith("core") or ".core" in f".{node.module}"):
                reached |= {f"{node.module}.{a.name}" for a in node.names}
    assert reached <= {"core.layout"}, reached
