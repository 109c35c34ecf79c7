"""Follower-force flutter of a cantilever without drag (Beck's and Leipholz's columns).

Critical loads: Beck P = 20.05 EI/L², Leipholz
F = 40.05 EI/L³. From a slightly kicked straight state, with ρ∞ = 1 (no
numerical damping) and no rotary inertia (the classical columns), the kinetic
energy stays at the kick's level below the critical load and grows by orders of
magnitude above it.
"""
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
