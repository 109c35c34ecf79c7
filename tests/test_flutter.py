"""Follower-force flutter of a cantilever without drag (Beck's and Leipholz's columns).

Critical loads: Beck P = 20.05 EI/L², Leipholz
F = 40.05 EI/L³. From a slightly kicked straight state, with ρ∞ = 1 (no
numerical damping) and no rotary inertia (the classical columns), the kinetic
energy stays at the kick's level below the critical load and grows by orders of
magnitude above it.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation

ROD = Rod()


def _kinetic_energy_growth(loads):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="none"), loads=loads,
                            numerics=Numerics(N=16, dt=0.02, rho_inf=1.0),
                            perturbation=Perturbation(amplitude=1e-3, duration=1.0),
                            rotary_inertia=False, t_end=90.0,
                            outputs=Outputs(end_loads=False, omega3_mid=False))
    r = Simulation(scene).run()
    t, ek = r["t"], r["E_kin"]
    early = ek[(t > 2.0) & (t < 10.0)].max()
    late = ek[t > 60.0].max()
    return late / early


@pytest.mark.parametrize("load, unstable", [
    (Loads(P_tip=19.0 * ROD.EI / ROD.L ** 2), False),
    (Loads(P_tip=21.0 * ROD.EI / ROD.L ** 2), True),
    (Loads(F=38.0 * ROD.EI / ROD.L ** 3), False),
    (Loads(F=42.0 * ROD.EI / ROD.L ** 3), True),
], ids=["beck-19", "beck-21", "leipholz-38", "leipholz-42"])
def test_flutter_threshold(load, unstable):
    growth = _kinetic_energy_growth(load)
    if unstable:
        assert growth > 100.0
    else:
        assert growth < 1.1


# --- the same columns as Hopf points of the linearised problem, converging in N ----------------
# Beck (1952): P_cr = 20.05 EI/L²; Leipholz (1962): F_cr = 40.05 EI/L³. Both are computed here
# as the Hopf point (two imaginary pairs collide and leave the axis) of the straight
# cantilever's linearisation, located by the continuation's event on max Re λ
# (rodfmu.onset.flutter_load). The box scheme is second order in ds, so the located loads at
# N = 8, 16, 32 must show an observed order near 2; the Richardson extrapolation of the last
# two must land on the analytical value within what is left of the discretization error,
# estimated by how much the extrapolation still moves (from (8, 16) to (16, 32)). The
# search runs over [0.75, 1.25] × the analytical load: both columns are stable below it.
from rodfmu.onset import flutter_load  # noqa: E402


@pytest.fixture(scope="module", params=[("P_tip", 20.05, 2), ("F", 40.05, 3)],
                ids=["beck", "leipholz"])
def flutter_ladder(request):
    load, exact, power = request.param
    unit = ROD.EI / ROD.L ** power
    onsets = [flutter_load(load, ROD, N, p_range=(0.75 * exact * unit, 1.25 * exact * unit),
                           n_scan=4) for N in (8, 16, 32)]
    return load, exact, [o.F_cr / unit for o in onsets], onsets


def test_flutter_loads_converge_at_second_order_to_beck_and_leipholz(flutter_ladder):
    load, exact, (p8, p16, p32), onsets = flutter_ladder
    assert all(o.kind == "hopf" and o.omega > 0.0 for o in onsets)
    order = np.log2((p8 - p16) / (p16 - p32))
    assert 1.8 < order < 2.2, (load, p8, p16, p32, order)
    r16 = p16 + (p16 - p8) / 3.0                   # the O(ds²) term removed
    r32 = p32 + (p32 - p16) / 3.0
    # the analytical values are given to 4 digits: half a unit of the last one is their error
    assert abs(r32 - exact) <= abs(r32 - r16) + 0.005, (p8, p16, p32, r16, r32)
    assert abs(p32 - exact) > 10.0 * abs(r32 - exact)   # the extrapolation did the work
