"""The rod that stretches and shears (finite rod.EA, rod.GA: the special Cosserat rod,
docs/stretch.md) against oracles: the axial wave speed √(EA/m), the static stretch of a
hanging rod, Timoshenko's shear correction of a cantilever's deflection, and the energy
balance. The Kirchhoff rod (EA = GA = inf) is the default and runs as before."""
import math

import numpy as np
import pytest

from rodfmu import Scene, Simulation
from rodfmu.errors import ParameterError
from rodfmu.scene import End, Fluid, Loads, Numerics, Outputs, Rod

EA = 100.0                                    # [N]: soft, so that the axial mode is slow


def _hanging(N, damped, t_end, dt=1e-3):
    """A rod clamped at s = 0, free at s = L, gravity along it (it hangs along e3)."""
    rate = 2.0 * math.pi / 2.0 * math.sqrt(EA)            # the axial mode, critically
    fluid = (Fluid(drag="linear", rho_f=0.0, c_n=rate, c_t=rate) if damped
             else Fluid(drag="none"))
    scene = Scene(rod=Rod(EI=1.0, A=0.8, m=1.0, L=1.0, d=0.01, EA=EA), fluid=fluid,
                  start=End("clamped"), end=End("free"), loads=Loads(gravity=(0.0, 0.0, 5.0)),
                  numerics=Numerics(N=N, dt=dt), outputs=Outputs(shape=True), t_end=t_end)
    sim = Simulation(scene)
    sim.run()
    r = sim.results
    return r, r["centerline"][:, -1, 2] - r["centerline"][:, 0, 2]


def test_axial_wave_converges_at_order_two_to_its_speed():
    """Gravity switched on at t = 0 starts the axial modes of the clamped–free rod about its
    static stretch; the first, ω = (π/2L) √(EA/m), is read from the displacement's
    projection on its shape sin(π s/2L) (the higher modes' dispersion would shift the tip's
    zero crossings)."""
    exact = math.pi / 2.0 * math.sqrt(EA)
    errors = []
    for N in (16, 32):
        r, _ = _hanging(N, damped=False, t_end=1.2, dt=2.5e-4)
        s = np.linspace(0.0, 1.0, N + 1)
        weights = np.full(N + 1, 1.0 / N)
        weights[[0, -1]] *= 0.5
        u = r["centerline"][:, :, 2] - r["centerline"][:, :1, 2] - s
        q = (u * np.sin(0.5 * np.pi * s) * weights).sum(axis=1)
        x = q - q.mean()
        t = r["t"]
        k = np.where((x[:-1] > 0) & (x[1:] <= 0))[0]
        period = np.diff(t[k] + (t[k + 1] - t[k]) * x[k] / (x[k] - x[k + 1])).mean()
        errors.append(abs(2.0 * math.pi / period / exact - 1.0))
        # no dissipation: the energy stays to the time error (0.17 J of strain exchanged)
        assert np.abs(r["E_balance"]).max() < 1e-4 * r["E_strain"].max()
    assert 1.7 < math.log2(errors[0] / errors[1]) < 2.4, errors
    assert errors[1] < 1e-3, errors


def test_hanging_rod_stretches_by_its_weight_exactly_at_any_n():
    """At rest the tension is m g (L − s), linear in s, which the box rows' cell means carry
    exactly: the rod is longer by m g L²/(2 EA), to round-off, at N = 5."""
    _, z = _hanging(5, damped=True, t_end=3.0)
    assert z[-1] == pytest.approx(1.0 + 5.0 / (2.0 * EA), rel=1e-12)


def test_timoshenko_shear_correction_of_a_cantilever():
    """A small dead tip force P: δ = P L³/(3 EI) + P L/GA (Timoshenko); here the shear term is
    a quarter of the bending one, and the nonlinear terms are 1e-7 of δ."""
    EI, L, P = 1.0, 1.0, 1e-4
    GA = 4.0 * 3.0 * EI / L ** 2
    rod = Rod(EI=EI, A=0.8, m=1.0, L=L, d=0.01, GA=GA)
    rate = 2.0 * 3.516 * math.sqrt(EI)
    exact = P * L ** 3 / (3.0 * EI) + P * L / GA
    errors = []
    for N in (8, 16):
        scene = Scene(rod=rod, fluid=Fluid(drag="linear", rho_f=0.0, c_n=rate, c_t=rate),
                      start=End("clamped"), end=End("free"),
                      loads=Loads(end_force=(-P, 0.0, 0.0)), numerics=Numerics(N=N, dt=1e-2),
                      outputs=Outputs(shape=True, every=100), t_end=12.0)
        sim = Simulation(scene)
        sim.run()
        tip = sim.results["centerline"][-1, -1] - sim.results["centerline"][-1, 0]
        errors.append(abs(-tip[0] / exact - 1.0))
    assert 1.7 < math.log2(errors[0] / errors[1]) < 2.4, errors
    assert errors[1] < 2e-3, errors                  # the shear term is 20 % of δ


def test_stiffness_settings_are_checked():
    rod = Rod(EA="section", GA="section")
    EA_, GA_ = Rod().section_stiffness()
    assert (rod.EA, rod.GA) == (EA_, GA_) and rod.stretches and not Rod().stretches
    # a steel-like check of the section formulas: E A = 16 EI/d², k G A with ν = EI/GJ − 1
    assert EA_ == pytest.approx(16 * Rod().EI / Rod().d ** 2)
    for bad in (0.0, -1.0, "soft", float("nan")):
        with pytest.raises(ParameterError, match="rod.EA"):
            Rod(EA=bad)
    with pytest.raises(ParameterError, match="numerics.compatibility"):
        Scene.with_ends("CF", rod=Rod(EA=1e3), numerics=Numerics(compatibility="geometric"))
