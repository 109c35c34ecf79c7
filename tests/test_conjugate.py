"""The conjugate rows in the solver (``Numerics(compatibility="conjugate")``, docs/supports.md).

Oracles, none of them the solver against itself:
- the kernel's cell rows equal those of the NumPy model of benchmarks/conjugate_rows.py, an
  implementation written apart (whose power and pose identities tests/test_conjugate_rows.py
  checks), for a random state;
- the cell law's k̃ solves Φ(k̃, f̄) = Bκ̄ (the law evaluated here, from its formula), and its
  derivatives are those of central differences;
- with the real stepper, the far pose rebuilt from the cell strains stays on its support with
  nothing held (no multipliers at all: the rows keep it), and held in the step the energy
  balance with nothing booked to W_supports falls as dt² at N = 12, 24 and 48, with no floor
  in ds;
- order 2 in space, and the box rows' rod in the limit.
"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from rodfmu import End, Fluid, Loads, Numerics, Perturbation, Scene, Simulation, SolverError
from rodfmu.base_state import base_state, static_residual
from rodfmu.core import layout as lay
from rodfmu.core.banded import band_width
from rodfmu.core.cell_law import cell_moment, solve_cell_law
from rodfmu.core.discretization import KL, KU, assemble
from rodfmu.core.held import multiplier_work, no_support
from rodfmu.core.supports import SUPPORT_NONE
from rodfmu.ends import END_COMPONENTS
from rodfmu.errors import ParameterError
from rodfmu.model import pack_parameters
from test_convergence_order import _quantities       # the kicked cantilever, tests/

_spec = importlib.util.spec_from_file_location(
    "conjugate_rows", Path(__file__).resolve().parents[1] / "benchmarks" / "conjugate_rows.py")
cr = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cr)

SLACK = 0.3


def test_the_kernel_rows_are_the_models():
    """A random state (κ ~ 0.2 1/m, f ~ 10 N) of the package's default rod: every cell row of
    discretization.assemble, with the OC rate c_rate k̃ (α_m = α_f = 1, no history), equals
    cell_rows of the NumPy model to 1e-12 of the rows' size (measured 1e-16 … 4e-15)."""
    N = 8
    scene = Scene(start=End("clamped"), end=End("clamped"), fluid=Fluid(drag="none"),
                  loads=Loads(F=0.0), numerics=Numerics(N=N, compatibility="conjugate"),
                  rotary_inertia=True)
    par, flags = pack_parameters(scene)
    rod = cr.Rod(N)
    assert np.allclose(rod.B, par[[lay.P_EI1, lay.P_EI2, lay.P_GJ]], rtol=1e-12)
    assert np.allclose(rod.J, par[[lay.P_J1, lay.P_J2, lay.P_J3]], rtol=1e-12)
    rng = np.random.default_rng(3)
    y = 0.2 * rng.normal(size=(N + 1, lay.NVAR))
    y[:, lay.FRC:] *= 50.0
    c_rate = 7.0
    res = np.empty(lay.NVAR * (N + 1))
    ab = np.empty((res.size, band_width(KL, KU)))
    bc_idx = np.array([END_COMPONENTS["clamped"], END_COMPONENTS["clamped"]])
    assemble(y, y, np.zeros_like(y), np.zeros((N, lay.NVAR)), par, flags, np.zeros((N, 3)),
             np.array([c_rate, 0.3, 0.0, 0.0]), bc_idx, np.zeros((2, 6)), np.ones(12),
             np.ones(12), res, ab, False)
    rows = res[6:-6].reshape(N, lay.NVAR)
    kt = cr.strain("conjugate", rod, y)
    # the PC row's ḋ is taken along the OC row's k̃̇ (the kernel's choice): give the model that
    dw = (y[1:, 6:9] - y[:-1, 6:9]) / rod.ds
    wb = 0.5 * (y[1:, 6:9] + y[:-1, 6:9])
    u_oc = dw + np.cross(kt, wb) + rod.c * np.sum(kt * dw, axis=1)[:, None] * kt
    zero = np.zeros((N, 3))
    ref = cr.cell_rows("conjugate", rod, y, kt, c_rate * kt, zero, zero, zero)
    ref[:, 6:9] = cr.cell_rows("conjugate", rod, y, kt, u_oc, zero, zero, zero)[:, 6:9]
    assert np.abs(rows - ref).max() < 1e-12 * np.abs(ref).max()


def test_the_cell_law_and_its_derivatives():
    """Φ(k̃, f̄) = Bκ̄ written out here (A, d, D of docs/supports.md) holds at the solver's k̃
    to 1e-13 of |Bκ̄|; K_κ and K_f equal central differences of k̃ to 1e-7 and 1e-6 of their
    largest entries (K_f's entries are about 3e-3 1/(N m); the differences' own error 1e-10)."""
    rng = np.random.default_rng(0)
    N, L = 12, 8.0
    ds = L / N
    c = 0.25 * ds * ds
    b = np.array([29.231, 29.231, 23.3848])
    e3 = np.array([0.0, 0.0, 1.0])
    none = np.empty((0, 3))
    for _ in range(10):
        kb, fb = 0.3 * rng.normal(size=3), 10.0 * rng.normal(size=3)
        kt, Kk, Kf = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
        assert solve_cell_law(kb, fb, b, c, kt, Kk, Kf)
        s = 1.0 + c * kt @ kt
        d = e3 - c * kt[2] * kt / s
        D = np.zeros((3, 3))                    # ∂d/∂k̃ by hand
        D -= c * kt[2] / s * np.eye(3)
        D[:, 2] -= c * kt / s
        D += 2.0 * c * c * kt[2] / s ** 2 * np.outer(kt, kt)
        A = np.eye(3) + c * np.outer(kt, kt)
        phi = A @ (b * kt - D.T @ fb) - c * np.cross(d, np.cross(fb, kt))
        assert np.abs(phi - b * kb).max() < 1e-13 * np.abs(b * kb).max()
        h = 1e-6
        for col in range(3):
            dk = np.zeros(3)
            dk[col] = h
            kp, km = np.empty(3), np.empty(3)
            solve_cell_law(kb + dk, fb, b, c, kp, none, none)
            solve_cell_law(kb - dk, fb, b, c, km, none, none)
            assert np.abs((kp - km) / (2 * h) - Kk[:, col]).max() < 1e-7 * np.abs(Kk).max()
            solve_cell_law(kb, fb + dk, b, c, kp, none, none)
            solve_cell_law(kb, fb - dk, b, c, km, none, none)
            assert np.abs((kp - km) / (2 * h) - Kf[:, col]).max() < 1e-6 * np.abs(Kf).max()


def _kicked(N, dt, rows="conjugate", F=10.0, t_end=1.0, plane="in", amplitude=0.05):
    bs = base_state("FF", SLACK, N=N, compatibility="conjugate" if rows == "conjugate" else "box")
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                     numerics=Numerics(N=N, dt=dt, compatibility=rows), t_end=t_end,
                     perturbation=Perturbation(amplitude=amplitude, plane=plane))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def _free_drift(N, dt, rows):
    """Largest far-end displacement / L over 0.5 s with nothing holding the far support (no
    pose rows, no multipliers, no projection: its velocity rows only), FF under a sudden
    F = 25 N/m and kicked out of its plane (2 N/m)."""
    sim = _kicked(N, dt, rows, F=25.0, plane="out", amplitude=2.0, t_end=0.5)
    st = sim.stepper
    st.sup, st.in_step, st.support = no_support(N + 1), False, SUPPORT_NONE
    r0, L = sim.centerline()[-1].copy(), sim.scene.rod.L
    drift = 0.0
    for _ in range(int(round(0.5 / dt))):
        sim.step()
        drift = max(drift, np.abs(sim.centerline()[-1] - r0).max() / L)
    return drift


@pytest.mark.parametrize("N", [12, 24])
def test_the_rows_alone_keep_the_far_pose_to_the_time_error(N):
    """With nothing holding it, the far end of the conjugate rows moves only by the time
    integrator's error: order > 1.8 in dt (measured 1.97, 1.89 at N = 12; 2.03, 2.01 at
    N = 24; 1.8e-5 L at dt = 2.5 ms); the box rows' drift does not fall with dt (orders
    within ±0.05; 1.4e-2 L at N = 12, 6.5e-3 L at N = 24), the O(ds²) defect of their rows."""
    dts = (0.01, 0.005, 0.0025)
    conj = [_free_drift(N, dt, "conjugate") for dt in dts]
    box = [_free_drift(N, dt, "box") for dt in (0.005, 0.0025)]
    assert all(np.log2(a / b) > 1.8 for a, b in zip(conj, conj[1:])), conj
    assert abs(np.log2(box[0] / box[1])) < 0.3, box
    assert box[1] > 100.0 * conj[2], (box, conj)


def test_energy_balance_with_nothing_booked_falls_as_dt_squared_at_every_cell_size():
    """FF flapping from the base state (F = 10 N/m, 1 s), held in the step: nothing is booked
    to W_supports (the rows' choice), and that choice is earned: the multipliers' work,
    evaluated here by the box rows' power formula, falls at order > 1.7 in dt (measured 1.97,
    2.60, 2.14 at N = 12, 24, 48: they only remove the time integrator's error); the far pose
    is on its support to 1e-12 after the run; and max |E_balance| / max |W_follower| falls
    with dt at order > 1.7 at N = 12, 24 and 48 (measured 1.92, 1.87, 1.90), at sizes that do
    not grow as ds shrinks (no floor in ds; measured 1.8e-3, 8.7e-4, 7.5e-4 at dt = 5 ms)."""
    ratios = {}
    for N in (12, 24, 48):
        worst, works = [], []
        for dt in (0.01, 0.005):
            sim = _kicked(N, dt)
            st, work = sim.stepper, [0.0]

            def unbooked(y_n, y_new, h, st=st, work=work):
                work[0] += float(multiplier_work(y_n, y_new, h, st.sup))
                return 0.0
            st.support_work = unbooked
            r = sim.run()
            assert np.all(r["W_supports"] == 0.0)
            assert sim.support_error < 1e-12
            worst.append(np.abs(r["E_balance"]).max() / np.abs(r["W_follower"]).max())
            works.append(abs(work[0]))
        assert np.log2(worst[0] / worst[1]) > 1.7, (N, worst)
        assert np.log2(works[0] / works[1]) > 1.7, (N, works)
        ratios[N] = worst[1]
    assert ratios[48] < 1.5 * ratios[12], ratios


def test_order_two_in_space_and_the_box_rows_rod_in_the_limit():
    """The kicked cantilever of tests/test_convergence_order.py (mid-span position, strain
    and kinetic energy after 2 s, dt = 1 ms) at N = 16, 32, 64: observed orders 1.8–2.3 for every quantity
    with the conjugate rows (measured 1.98, 1.87, 2.02, 2.00), and conjugate minus box rows at
    the same N falls at order > 1.5 (both O(ds²) from the same continuum rod; measured
    1.95–2.00)."""
    q = {rows: np.array([_quantities(N, 0.001, 0.5, rows) for N in (16, 32, 64)])
         for rows in ("conjugate", "box")}
    d = np.abs(np.diff(q["conjugate"], axis=0))
    orders = np.log2(d[0] / d[1])
    gap = np.abs(q["conjugate"] - q["box"])
    gap_orders = np.log2(gap[:-1] / gap[1:])
    assert np.all((orders > 1.8) & (orders < 2.3)), orders
    assert np.all(gap_orders > 1.5), gap_orders


def test_the_settings_that_cannot_hold_are_refused():
    """The midpoint rule and ρ∞ near 1 (no damping for the fast mode the cell law gives f; at
    ρ∞ = 0.99 and 1 every run of a review's scan failed, 0.97 ran), the projection and a start
    that is not clamped with a held far end: each refused, naming the field."""
    with pytest.raises(ParameterError, match="numerics.compatibility"):
        Numerics(compatibility="conjugate", scheme="midpoint")
    with pytest.raises(ParameterError, match="numerics.supports"):
        Numerics(compatibility="conjugate", supports="projection")
    with pytest.raises(ParameterError, match=r"numerics.rho_inf must be in \[0, 0.95\]"):
        Numerics(compatibility="conjugate", rho_inf=1.0)        # no damping either
    Numerics(compatibility="box", rho_inf=1.0)
    with pytest.raises(ParameterError, match="clamped start"):
        Scene(start=End("pinned"), end=End("clamped"),
              numerics=Numerics(compatibility="conjugate"))
    Scene.with_ends("CF", numerics=Numerics(compatibility="conjugate"))     # nothing held


def test_a_cell_past_its_buckling_load_is_named():
    """N = 8 under F = 25 N/m: the cells' compression passes what the cell law can carry
    (2c|f̄3| < GJ, docs/supports.md); the run stops with a SolverError that says so, with the
    compression carried and an N that keeps it 4× below."""
    sim = _kicked(8, 0.01, F=25.0, t_end=10.0)
    with pytest.raises(SolverError, match=r"conjugate.*buckles.*numerics\.N ≥ \d+"):
        sim.run()


def _cell_law_eigenvalues(sim, y):
    """Eigenvalues (N, 3) of every cell's ∂Φ/∂k̃ at its strain in ``y``, by central
    differences of the cell law (cell_moment) and numpy."""
    b = np.array([sim.scene.rod.EI, sim.scene.rod.EI, sim.scene.rod.GJ])
    c = 0.25 * sim.model.ds ** 2
    kt = sim.model.cell_strains(y)
    fb = 0.5 * (y[1:, 9:12] + y[:-1, 9:12])
    out = []
    for k, f in zip(kt, fb):
        J, lo, hi = np.empty((3, 3)), np.empty(3), np.empty(3)
        for a in range(3):
            h = 1e-6 * max(1.0, abs(k[a]))
            e = np.eye(3)[a] * h
            cell_moment(k + e, f, b, c, hi)
            cell_moment(k - e, f, b, c, lo)
            J[:, a] = (hi - lo) / (2 * h)
        out.append(np.linalg.eigvals(J))
    return np.array(out)


def test_no_accepted_state_has_a_cell_bent_against_its_moment():
    """N = 10 under F = 25 N/m: some cells are pushed past what they carry (N ≥ 13 keeps them
    4× below). Past it a cell law has another root, where the cell bends against its moment;
    the run went on on such roots for 10 s (926 of 1000 steps). Oracle: every accepted state's
    cells have a cell-law Jacobian whose eigenvalues (central differences, numpy) have positive
    real parts, the stable root; the run stops with the SolverError that names the buckling.
    At N = 12 (all cells stable, smallest real part above 0) the same run goes on."""
    sim = _kicked(10, 0.01, F=25.0, t_end=3.0)
    with pytest.raises(SolverError, match=r"conjugate.*buckles") as failure:
        while True:
            sim.step()
            assert _cell_law_eigenvalues(sim, sim.y).real.min() > 0.0
    assert failure.value.t < 0.5
    ok = _kicked(12, 0.01, F=25.0, t_end=0.3)
    while ok.t < 0.3 - 1e-9:
        ok.step()
        assert _cell_law_eigenvalues(ok, ok.y).real.min() > 0.0


@pytest.mark.parametrize("ends, slack", [("FF", 0.3), ("PF", 0.4), ("FF", 0.65)])
def test_base_states_of_the_conjugate_rows(ends, slack):
    """base_state(..., compatibility='conjugate') at N = 16: an equilibrium of the conjugate
    rows (static residual below 1e-11; the box rows' residual of the same state is far
    larger, above 1e-6: another equilibrium), the far end at its nominal pose to 1e-11 L,
    and the support reactions balance to 1e-12 of the end load (measured 4e-16 … 8e-15):
    Newton's third law on the whole rod, exact because the conjugate rows at rest are the
    box rows in k̃, whose frames and chords the rebuild uses."""
    bs = base_state(ends, slack, N=16, cache=None, compatibility="conjugate")
    assert bs.compatibility == "conjugate" and bs.stability["stable"]
    assert static_residual(ends, bs.rod, bs.state, slack=slack, compatibility="conjugate") < 1e-11
    assert static_residual(ends, bs.rod, bs.state, slack=slack) > 1e-6
    r, L = bs.centerline, bs.rod.L
    assert np.abs(r[-1] - r[0] - [0.0, 0.0, L * (1.0 - slack)]).max() < 1e-11 * L
    F0, FL, M0, ML = (bs.end_loads[k] for k in ("F0", "FL", "M0", "ML"))
    assert np.abs(F0 + FL).max() < 1e-12 * np.abs(F0).max()
    assert np.abs(M0 + ML + np.cross(r[-1] - r[0], FL)).max() < 1e-12 * np.abs(F0).max() * L


def test_conjugate_base_states_converge_to_the_box_rows_limit():
    """The twisted FF state (slack 0.65): its slowest planar ω² with the conjugate rows minus
    the box rows' falls at order > 1.7 from N = 16 to 32 to 48 (measured 2.44, 2.06): two
    O(ds²) approximations of the same equilibrium and spectrum."""
    gaps = []
    for N in (16, 32, 48):
        w = [base_state("FF", 0.65, N=N, cache=None, compatibility=rows).stability["planar"][0]
             for rows in ("box", "conjugate")]
        gaps.append(abs(w[1] - w[0]))
    assert np.log2(gaps[0] / gaps[1]) > 1.7, gaps
    assert np.log(gaps[1] / gaps[2]) / np.log(1.5) > 1.7, gaps


def test_a_base_state_runs_only_with_its_own_rows():
    """A base state of the box rows refuses the conjugate rows and the other way round,
    naming numerics.compatibility: each is an equilibrium of its own rows only."""
    box = base_state("FF", SLACK, N=12)
    with pytest.raises(ParameterError, match="numerics.compatibility"):
        box.scene(numerics=Numerics(N=12, compatibility="conjugate"))
    conj = base_state("FF", SLACK, N=12, compatibility="conjugate")
    assert conj.scene().numerics.compatibility == "conjugate"
    with pytest.raises(ParameterError, match="numerics.compatibility"):
        conj.scene(numerics=Numerics(N=12))


def test_a_restored_state_replays_bit_for_bit(replay):
    """get_state after 20 steps, 30 more steps, set_state, the same 30 steps: the same state to
    the last bit (the cell strains and their rates, which the conjugate rows step, travel with
    the state); with the 'pi' controller too."""
    for numerics in (dict(dt=0.01), dict(dt=0.01, controller="pi", rtol=1e-4, atol=1e-4)):
        bs = base_state("FF", SLACK, N=12, compatibility="conjugate")
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0), t_end=1.0,
                         numerics=Numerics(N=12, compatibility="conjugate", **numerics))
        first, again = replay(Simulation(scene, state=bs.state))
        assert np.array_equal(again, first)


@pytest.mark.parametrize("newton", ["simplified", "full"])
def test_a_buckled_cell_is_named_with_nothing_held_too(newton):
    """A cantilever (nothing held at s = L, so no support rows see the cell law fail first),
    N = 6, under a tip force 3× what its cells carry and an out-of-plane kick: the step whose
    Newton meets a cell past its buckling load is cut like any failed step (a NaN row is NaN to
    Newton), and the run stops with the SolverError that names the buckling — not a state made
    non-finite by a step taken as converged."""
    rod = Scene.with_ends("CF").rod
    c = 0.25 * (rod.L / 6) ** 2
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"),
                            loads=Loads(F=0.0, P_tip=3.0 * min(rod.EI, 0.5 * rod.GJ) / c),
                            perturbation=Perturbation(amplitude=0.5, plane="out"), t_end=0.5,
                            numerics=Numerics(N=6, dt=0.01, compatibility="conjugate",
                                              newton=newton))
    with pytest.raises(SolverError, match=r"conjugate.*buckles"):
        Simulation(scene).run()
