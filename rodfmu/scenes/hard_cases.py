"""Hard cases: scenes that push the solver, each run on a ladder of refinements.

Every case is a scene, a ladder of refinement levels (N cells, step dt [s]) and a key
output. :func:`run_level` integrates one level and measures what
``tests/test_hard_cases.py`` asserts and ``benchmarks/hard_cases.py`` reports in
``docs/hard_cases.md``:

* the counters ``n_steps``, ``n_newton``, ``n_rejected`` and the wall time;
* that every value stays finite and that the scheme creates no energy from nothing
  (:class:`Diverged` is raised when ``E_balance`` exceeds all the energy that ever
  entered the rod);
* the **support error**: the centerline is rebuilt from κ alone (the dynamics never use
  positions), so its far end must land where the end conditions hold it. For a pinned
  or clamped far end that is the support itself; for a free end it is where the end's
  own velocity carried it, ``R_L(0) + ∫ R(q_L) v_L dt`` (trapezoidal rule in time).
  The error is the largest distance from there over the run [m], and the end-to-end
  distance of an FF/PF rod must stay ``L_ee`` (the same check seen from the clamp);
* the **energy balance** ``E_balance = E − E0 − W_F − W_drag − W_applied − W_ends`` at
  the end, relative to the energy scale of the run (the largest total energy plus all
  work done, in absolute value);
* the key output, whose differences between levels give the observed order
  (levels halve ds and dt together unless the case says otherwise).

The test and the benchmark import this module for the scenes and the measurements only;
what must hold is written in the test, the tables are written by the benchmark::

    .venv/bin/python benchmarks/hard_cases.py --write         # long ladders -> docs (≈ 16 min)
    .venv/bin/python benchmarks/hard_cases.py --short         # the ladders the tests run
    .venv/bin/python benchmarks/hard_cases.py --case beck-2x  # one case (repeatable)
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..analysis import dominant_frequency, swirl_and_flip_rates
from ..base_state import base_state
from ..core.kinematics import rotate
from ..scene import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene
from ..simulation import Simulation

ROD = Rod()                       # paper Table 1
F_FAR = 22.5                      # [N/m]: F L³/(4π² EI) = 9.98, "far past onset" (paper Fig. 3b)
BECK_CRITICAL = 20.05             # Beck's flutter load P L²/EI (Beck 1952)
SWIRL_SLACK = 0.62                # twisted FF base state (secondary bifurcation at 0.595, A = 0.8)
SWIRL_WINDOW = (50.0, 200.0)      # [s] swirl rate measured here: after start-up, before any flip
TORSION_MODERATE = 30.0           # [rad/s] twist-rate amplitude: torsional energy ≈ 1 % of bending
TORSION_STRONG = 300.0            # [rad/s] twist-rate amplitude: torsional energy ≈ bending energy
TORSION_STEPS = 6                 # steps over which the torsional energy is recorded step by step
BEND_SPEED = 1.0                  # [m/s] initial 3D bending velocity amplitude of the cantilever
FIRST_STEP = 1e-6                 # [s] backward-Euler start for states with unknown consistent f
DIVERGENCE_CHECK = 20             # steps between energy/NaN checks


class Diverged(RuntimeError):
    """The run created energy from nothing or produced a non-finite value."""

    def __init__(self, message: str, t: float):
        super().__init__(message)
        self.t = t


@dataclass
class Run:
    """Measurements of one refinement level (units: SI; see the module docstring)."""
    case: str
    N: int
    dt: float
    t_end: float
    n_steps: int
    n_newton: int
    n_rejected: int
    wall: float
    results: dict
    t: np.ndarray                 # sample times of ``tip`` [s] (every step)
    tip: np.ndarray               # far-end positions (n, 3) [m]
    support_error: float          # max |R_L − R_L(0) − ∫ R(q_L) v_L dt| [m]
    lee_error: float              # max | |R_L − R_0| − L_ee(0) | [m] (0 for a free end)
    balance: float                # E_balance at t_end (minus its value at Case.balance_after) [J]
    energy_scale: float           # [J]
    y: np.ndarray                 # final state (N+1, 12)
    key: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extra: dict = field(default_factory=dict)

    @property
    def relative_balance(self) -> float:
        return abs(self.balance) / self.energy_scale


@dataclass(frozen=True)
class Case:
    """One hard case.

    setup(N, dt) -> (scene, state, rates); ``short`` is the test ladder ((N, dt), ...) from
    coarse to fine, ``long`` a tuple of such ladders for the benchmark; key(run) -> array:
    the key output; claim: 'order 2' (observed order of the key's differences) or 'Cauchy'
    (differences shrink monotonically).
    """
    id: str
    title: str
    setup: Callable[[int, float], tuple]
    short: tuple
    long: tuple
    t_short: float
    t_long: float
    key: Callable[[Run], np.ndarray]
    key_label: str
    claim: str
    first_step: bool = False      # start with one FIRST_STEP backward-Euler step
    balance_after: float = 0.0    # [s] E_balance counted from here (after a damped transient)
    torsion_steps: int = 0        # record the torsional energy of this many first steps


# --- scenes --------------------------------------------------------------------------------
def _outputs(dt, record_dt, **kw):
    return Outputs(energies=True, end_loads=True, omega3_mid=True,
                   every=max(1, int(round(record_dt / dt))), **kw)


def _kicked_base(ends, slack, F, amplitude, record_dt=0.02, duration=0.5, rho_inf=0.5):
    """Base state at rest, Morison drag, follower force F, in-plane kick."""
    def setup(N, dt):
        bs = base_state(ends, slack, N=N)
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=dt, rho_inf=rho_inf),
                         perturbation=Perturbation(amplitude=amplitude, plane="in",
                                                   duration=duration),
                         outputs=_outputs(dt, record_dt))
        return scene, bs.state, np.zeros_like(bs.state)
    return setup


def _swirl(N, dt):
    """Twisted FF base state at rest, F = 1 N/m switched on at t = 0, Morison drag, no kick."""
    bs = base_state("FF", SWIRL_SLACK, N=N)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                     numerics=Numerics(N=N, dt=dt), outputs=_outputs(dt, 0.2))
    return scene, bs.state, np.zeros_like(bs.state)


def spinning_cantilever(N: int, omega3: float, speed: float = BEND_SPEED) -> np.ndarray:
    """Straight cantilever at t = 0 with a 3D bending motion and a twist-rate field.

    ω2 = V q sin qs and ω1 = −V (sin 3qs · sin qs)' (two different shapes: the motion is
    three-dimensional), ω3 = W sin qs with q = π/(2L): the first torsional mode of a
    cantilever (ω3(0) = 0, κ3(L) = 0). The velocity is integrated from ω through the box
    scheme's own position compatibility, (v_{k+1} − v_k)/ds = ω̄ × a3 (κ = 0), so the
    discrete constraint holds exactly and the start excites no grid-scale transient.
    f = 0 is not the consistent internal force: start with a tiny backward-Euler step
    (Case.first_step), which finds it.
    """
    L = ROD.L
    s = np.linspace(0.0, L, N + 1)
    ds = L / N
    q = math.pi / (2.0 * L)
    y = np.zeros((N + 1, 12))
    y[:, 6] = -speed * q * (3 * np.cos(3 * q * s) * np.sin(q * s)
                            + np.sin(3 * q * s) * np.cos(q * s))
    y[:, 7] = speed * q * np.sin(q * s)
    y[:, 8] = omega3 * np.sin(q * s)
    mean = 0.5 * (y[1:, 6:8] + y[:-1, 6:8])
    y[1:, 3] = ds * np.cumsum(mean[:, 1])          # v1' = ω2
    y[1:, 4] = -ds * np.cumsum(mean[:, 0])         # v2' = −ω1
    return y


def _spinning(omega3, rho_inf, record_dt, scheme="generalized-alpha", newton="auto"):
    """Cantilever of :func:`spinning_cantilever`, no drag (energy must be conserved)."""
    def setup(N, dt):
        scene = Scene.with_ends("CF", rod=ROD, fluid=Fluid(drag="none"),
                                numerics=Numerics(N=N, dt=dt, rho_inf=rho_inf, scheme=scheme,
                                                  newton=newton),
                                outputs=_outputs(dt, record_dt), rotary_inertia=True)
        return scene, spinning_cantilever(N, omega3), None
    return setup


def _beck(N, dt):
    """Straight cantilever, tip follower force 2× Beck's, Morison drag, in-plane kick."""
    scene = Scene.with_ends("CF", rod=ROD, fluid=Fluid(drag="morison"),
                            loads=Loads(P_tip=2.0 * BECK_CRITICAL * ROD.EI / ROD.L ** 2),
                            numerics=Numerics(N=N, dt=dt),
                            perturbation=Perturbation(amplitude=1.0, plane="in", duration=1.0),
                            outputs=_outputs(dt, 0.02))
    return scene, None, None


# --- key outputs ---------------------------------------------------------------------------
def flapping_omega(run: Run) -> np.ndarray:
    """Angular frequency [rad/s] of the mid-span's e1 motion after its transient."""
    r = run.results
    est = dominant_frequency(r["t"], r["r_mid"][:, 0], t_start=2.0)
    run.extra["amplitude"] = est.amplitude
    run.extra["settled_cycles"] = est.n_cycles
    return np.array([est.omega])


def tip_omega(run: Run) -> np.ndarray:
    """Angular frequency [rad/s] of the free tip's e1 motion on the limit cycle."""
    est = dominant_frequency(run.t, run.tip[:, 0], t_start=0.25 * run.t_end)
    run.extra["amplitude"] = est.amplitude
    run.extra["settled_cycles"] = est.n_cycles
    return np.array([est.omega])


def kicked_omega(run: Run) -> np.ndarray:
    """Angular frequency [rad/s] of the mid-span's small in-plane oscillation."""
    r = run.results
    x = r["r_mid"][:, 0] - r["r_mid"][0, 0]
    return np.array([dominant_frequency(r["t"], x, t_start=1.0).omega])


def swirl_rate(run: Run) -> np.ndarray:
    """|mean ω3 at mid-span| [rad/s] over SWIRL_WINDOW (the swirl direction is chosen by
    round-off, so only the magnitude is comparable between levels)."""
    r = run.results
    t, w = r["t"], r["omega3_mid"]
    a, b = SWIRL_WINDOW
    sel = (t >= a) & (t <= b)
    return np.array([abs(np.trapezoid(w[sel], t[sel])) / (t[sel][-1] - t[sel][0])])


def tip_position(run: Run) -> np.ndarray:
    """Free-tip position at t_end [m] (3 components)."""
    return run.tip[-1].copy()


def settled_midspan(run: Run) -> np.ndarray:
    """Mean mid-span position [m] over the last quarter of the run: the equilibrium the
    kicked rod settles to under the follower force."""
    r = run.results
    sel = r["t"] >= 0.75 * run.t_end
    return r["r_mid"][sel].mean(axis=0)


# --- the catalogue ---------------------------------------------------------------------------
LADDER_FLAP = ((16, 0.02), (32, 0.01), (64, 0.005))
LADDER_FLAP_LONG = (LADDER_FLAP + ((128, 0.0025),),)
LADDER_FLAP_FF = ((24, 0.015), (48, 0.0075), (96, 0.00375))
SPIN_DT = ((16, 0.01), (16, 0.005), (16, 0.0025))
SPIN_NDT = ((16, 0.01), (32, 0.005), (64, 0.0025))
# From ω_t dt = 3.1 (where the trapezoidal rule diverges) down to ω_t dt = 0.19: the tip at
# 10 s depends on the phase of the strong torsional wave, which no second-order scheme gets
# right above ω_t dt ≈ 1 (midpoint: differences 0.056, 0.165, 0.127 m from dt = 0.01 on),
# so the ladder refines until the torsion is resolved (docs/hard_cases.md)
SPIN_RESOLVE = ((16, 0.005), (16, 0.0025), (16, 0.00125), (16, 0.000625), (16, 0.0003125))
COARSE_DT = ((16, 0.1), (16, 0.05), (16, 0.025))
COARSE_NDT = ((16, 0.1), (32, 0.05), (64, 0.025))

CASES = [
    # With the supports held at position level, N = 16 is pre-asymptotic for this case (ω at
    # N = 16, 32, 64, 128: 3.8110, 3.8134, 3.8195, 3.8213 rad/s) and the observed order on
    # N = 24, 48, 96 is 1.35: the FF test ladder starts at N = 24 and claims Cauchy convergence.
    Case("ff-far-past-onset", f"FF, slack 0.3, F = {F_FAR} N/m (F L³/4π²EI ≈ 10), Morison drag",
         _kicked_base("FF", 0.3, F_FAR, 0.05), LADDER_FLAP_FF, LADDER_FLAP_LONG, 12.0, 20.0,
         flapping_omega, "flapping ω [rad/s]", "Cauchy"),
    Case("pf-far-past-onset", f"PF, slack 0.3, F = {F_FAR} N/m, Morison drag",
         _kicked_base("PF", 0.3, F_FAR, 0.05), LADDER_FLAP, LADDER_FLAP_LONG, 12.0, 20.0,
         flapping_omega, "flapping ω [rad/s]", "order 2"),
    Case("ff-swirl-flips", f"twisted FF, slack {SWIRL_SLACK}, A = 0.8, F = 1 N/m, Morison drag",
         _swirl, ((32, 0.2), (32, 0.1), (32, 0.05)),
         (((32, 0.2), (32, 0.1), (32, 0.05), (32, 0.025)), ((16, 0.1), (32, 0.05), (64, 0.025))),
         SWIRL_WINDOW[1], SWIRL_WINDOW[1], swirl_rate, "|mean ω3_mid| on 50–200 s [rad/s]",
         "order 2"),
    Case("rho1-torsional-waves", f"cantilever, 3D bending + twist rate {TORSION_MODERATE:g} rad/s, "
         "ρ∞ = 1, rotary inertia, no drag", _spinning(TORSION_MODERATE, 1.0, 0.01), SPIN_DT,
         (SPIN_DT + ((16, 0.00125),), SPIN_NDT), 10.0, 10.0, tip_position,
         "tip position at t_end [m]", "order 2", first_step=True),
    # no numerical damping asked for (ρ∞ = 1): the energy-conserving midpoint rule, since the
    # trapezoidal rule (generalized-α, ρ∞ = 1) diverges here at dt = 0.005 (docs/hard_cases.md)
    Case("rho1-strong-torsion", f"cantilever, 3D bending + twist rate {TORSION_STRONG:g} rad/s "
         "(torsional energy ≈ bending), no numerical damping (implicit midpoint), rotary "
         "inertia, no drag",
         # full Newton also when switched to the trapezoidal rule (with_scheme): the time at
         # which that unstable run blows up is a property of one trajectory, measured with it
         _spinning(TORSION_STRONG, 1.0, 0.01, scheme="midpoint", newton="full"), SPIN_RESOLVE,
         (((16, 0.01),) + SPIN_RESOLVE, ((32, 0.005), (32, 0.0025), (32, 0.00125), (32, 0.000625))),
         10.0, 10.0, tip_position, "tip position at t_end [m]", "order 2", first_step=True),
    Case("coarse-dt-damps-torsion", f"same cantilever, twist rate {TORSION_MODERATE:g} rad/s, "
         "ρ∞ = 0.5, dt ≫ torsional period 0.0101 s", _spinning(TORSION_MODERATE, 0.5, 0.1),
         COARSE_DT, (((16, 0.2),) + COARSE_DT, COARSE_NDT), 20.0, 20.0, tip_position,
         "tip position at t_end [m]", "Cauchy", first_step=True, balance_after=1.0,
         torsion_steps=TORSION_STEPS),
    Case("coarse-dt-strong-torsion", f"same, twist rate {TORSION_STRONG:g} rad/s "
         "(torsional energy ≈ bending), ρ∞ = 0.5", _spinning(TORSION_STRONG, 0.5, 0.1), COARSE_DT,
         (COARSE_DT + ((16, 0.0125),), ((16, 0.005), (16, 0.0025), (16, 0.00125))), 20.0, 20.0,
         tip_position, "tip position at t_end [m]", "Cauchy", first_step=True, balance_after=1.0,
         torsion_steps=TORSION_STEPS),
    Case("morison-at-rest", "FF, slack 0.3, F = 0, Morison drag, kick 1e-4 N/m",
         _kicked_base("FF", 0.3, 0.0, 1e-4), LADDER_FLAP, LADDER_FLAP_LONG, 10.0, 10.0,
         kicked_omega, "oscillation ω [rad/s]", "order 2"),
    Case("pf-slack-0.7", f"PF, slack 0.7 (highly bent), F = {F_FAR} N/m, Morison drag",
         _kicked_base("PF", 0.7, F_FAR, 0.05), ((64, 0.01), (64, 0.005), (64, 0.0025)),
         (((64, 0.01), (64, 0.005), (64, 0.0025)), ((32, 0.01), (64, 0.005), (128, 0.0025))),
         12.0, 20.0, flapping_omega, "flapping ω [rad/s]", "order 2"),
    Case("ff-slack-0.005", f"FF, slack 0.005 (barely buckled), F = {F_FAR} N/m, Morison drag",
         _kicked_base("FF", 0.005, F_FAR, 0.05), LADDER_FLAP, LADDER_FLAP_LONG, 12.0, 20.0,
         flapping_omega, "flapping ω [rad/s]", "order 2"),
    Case("beck-2x", "cantilever, tip follower P = 40 EI/L² (2× Beck), Morison drag",
         _beck, ((16, 0.04), (32, 0.02), (64, 0.01)),
         (((16, 0.04), (32, 0.02), (64, 0.01), (128, 0.005)),), 40.0, 60.0,
         tip_omega, "limit-cycle ω [rad/s]", "order 2"),
    Case("pf-follower-toward-pin", f"PF, slack 0.3, F = −{F_FAR} N/m (toward the pin), "
         "Morison drag, kick 0.5 N/m",
         _kicked_base("PF", 0.3, -F_FAR, 0.5), LADDER_FLAP, LADDER_FLAP_LONG, 20.0, 40.0,
         settled_midspan, "settled mid-span position [m]", "Cauchy"),
]
BY_ID = {c.id: c for c in CASES}


# --- running one level -------------------------------------------------------------------------
class _FarEnd:
    """Tracks the far end: rebuilt position versus where its end condition holds it."""

    def __init__(self, sim: Simulation):
        line = sim.centerline()
        self.r0 = line[-1].copy()
        self.lee0 = float(np.linalg.norm(line[-1] - line[0]))
        self.held = sim.scene.end.kind in ("pinned", "clamped")
        self.travel = np.zeros(3)
        self.g = self._velocity(sim)
        self.error = 0.0
        self.lee_error = 0.0

    @staticmethod
    def _velocity(sim):
        g = np.empty(3)
        rotate(sim.frames()[-1], sim.y[-1, 3:6], g)
        return g

    def update(self, sim, dt) -> np.ndarray:
        line = sim.centerline()
        g = self._velocity(sim)
        self.travel += 0.5 * dt * (self.g + g)
        self.g = g
        self.error = max(self.error, float(np.linalg.norm(line[-1] - self.r0 - self.travel)))
        if self.held:
            self.lee_error = max(self.lee_error,
                                 abs(float(np.linalg.norm(line[-1] - line[0])) - self.lee0))
        return line[-1]


def _energy_in(out, e0):
    work = sum(abs(out[k]) for k in ("W_follower", "W_drag", "W_applied", "W_ends"))
    return abs(e0) + work


def torsional_energy(y: np.ndarray, rod: Rod = ROD) -> float:
    """½∫ (GJ κ3² + ρJ_p ω3²) ds [J] with cell means (the quadrature of the energy outputs)."""
    ds = rod.L / (y.shape[0] - 1)
    k3 = 0.5 * (y[1:, 2] + y[:-1, 2])
    w3 = 0.5 * (y[1:, 8] + y[:-1, 8])
    return float(0.5 * ds * np.sum(rod.GJ * k3 ** 2 + rod.rotary_inertia[2] * w3 ** 2))


def run_level(case: Case, N: int, dt: float, t_end: float) -> Run:
    """Integrate one level of ``case`` to ``t_end`` [s] with constant steps ``dt`` [s].

    Raises SolverError (Newton failed at the step floor) or :class:`Diverged`.
    """
    scene, state, rates = case.setup(N, dt)
    sim = Simulation(scene, state=state, rates=rates)
    out0 = sim.outputs()
    e0 = out0["E_strain"] + out0["E_kin"]
    wall = time.perf_counter()
    if case.first_step:
        sim.step(FIRST_STEP)
    far = _FarEnd(sim)
    n = int(round((t_end - sim.t) / dt))
    times, tips = np.empty(n), np.empty((n, 3))
    torsion = [torsional_energy(sim.y)]
    e_max = e0
    for k in range(n):
        sim.step(dt)
        tips[k] = far.update(sim, dt)
        times[k] = sim.t
        if k < case.torsion_steps:
            torsion.append(torsional_energy(sim.y))
        if k % DIVERGENCE_CHECK == 0 or k == n - 1:
            out = sim.outputs()
            e_max = max(e_max, out["E_strain"] + out["E_kin"])
            if not np.all(np.isfinite(sim.y)) or out["E_balance"] > _energy_in(out, e0):
                raise Diverged(f"{case.id} N={N} dt={dt}: energy created from nothing at "
                               f"t = {sim.t:.4g} s (E_balance = {out['E_balance']:.4g} J, "
                               f"E = {out['E_strain'] + out['E_kin']:.4g} J, E0 = {e0:.4g} J)",
                               t=sim.t)
    wall = time.perf_counter() - wall
    out = sim.outputs()
    results = sim.results
    balance = float(out["E_balance"])
    if case.balance_after > 0.0:      # count only what happens after the damped transient
        balance -= float(np.interp(case.balance_after, results["t"], results["E_balance"]))
    run = Run(case=case.id, N=N, dt=dt, t_end=t_end, n_steps=sim.n_steps, n_newton=sim.n_newton,
              n_rejected=sim.n_rejected, wall=wall, results=results, t=times, tip=tips,
              support_error=far.error, lee_error=far.lee_error, balance=balance,
              energy_scale=e_max + _energy_in(out, 0.0), y=sim.y.copy())
    run.extra["balance_total"] = float(out["E_balance"])
    run.extra["balance_max"] = float(np.max(results["E_balance"]))
    run.extra["torsion_steps"] = np.array(torsion)
    run.key = np.atleast_1d(case.key(run))
    return run


def with_scheme(case: Case, scheme: str) -> Case:
    """``case`` with ``numerics.scheme = scheme`` at every level (ladders unchanged): e.g.
    ``rho1-strong-torsion`` with 'generalized-alpha', the trapezoidal rule that diverges."""
    def setup(N, dt):
        scene, state, rates = case.setup(N, dt)
        numerics = dataclasses.replace(scene.numerics, scheme=scheme)
        return scene.replace(numerics=numerics), state, rates
    return dataclasses.replace(case, setup=setup, title=f"{case.title} [scheme: {scheme}]")


def run_ladder(case: Case) -> list:
    """The test ladder of one case."""
    return [run_level(case, N, dt, case.t_short) for N, dt in case.short]


def differences(values) -> np.ndarray:
    """|k_{i+1} − k_i| (norm for vectors) between consecutive levels."""
    v = [np.atleast_1d(np.asarray(x, dtype=float)) for x in values]
    return np.array([np.linalg.norm(b - a) for a, b in zip(v[:-1], v[1:])])


def observed_orders(diffs) -> np.ndarray:
    """log2 of consecutive difference ratios (refinement by 2)."""
    d = np.asarray(diffs, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log2(d[:-1] / d[1:])


# --- swirl and flips ---------------------------------------------------------------------------
def flips(results: dict, t_start: float = SWIRL_WINDOW[0]):
    """Swirl reversals of a swirling run: ``rodfmu.analysis.swirl_and_flip_rates`` with the
    hysteresis set to half the mean |ω3| of the swirl window, so the swirl's own wiggles
    (which stay on one side of zero) do not count; returns the SwirlFlipRates result."""
    t, w = results["t"], results["omega3_mid"]
    a, b = SWIRL_WINDOW
    sel = (t >= a) & (t <= b)
    h = 0.5 * float(np.mean(np.abs(w[sel])))
    return swirl_and_flip_rates(t, w, r_mid=results["r_mid"], hysteresis=h, t_start=t_start)


def swirl_flip_run(N: int, dt: float, t_end: float) -> Run:
    """One long swirling run (the flips); same measurements as a ladder level."""
    return run_level(BY_ID["ff-swirl-flips"], N, dt, t_end)


SWIRL_FLIPS_SHORT = (32, 0.1, 1300.0)       # two flips at this resolution (≈ 790 s, 1190 s)
SWIRL_FLIPS_LONG = ((32, 0.1, 1300.0), (32, 0.05, 2200.0), (32, 0.025, 2200.0), (64, 0.05, 6000.0))
