"""Energy: conservation without loads, decay with numerical damping, balance with loads.

A cantilever is kicked out of plane by a 1 N/m pulse for 1 s (tip rotation
≈ 10°, geometrically nonlinear), then moves freely for 39 s. The trapezoidal rule
(ρ∞ = 1) is not exactly energy-conserving for a nonlinear system: E_S + E_K
stays in a band of width O(dt²) with no drift (measured: 8.5e-5 of E at
dt = 0.01, 2.1e-5 at dt = 0.005, N = 16). At much larger amplitudes (a 2 N/m
kick) the band is wider (1.6e-3) and no longer O(dt²): nonlinear coupling feeds
grid-scale modes of the box scheme, which ρ∞ = 1 does not damp and the
cell-midpoint energy does not see; more cells or ρ∞ < 1 remove it. Generalized-α with ρ∞ < 1 has
no per-step decay guarantee for a nonlinear system either: a step may raise E
by an O(dt³) consistency error, so the asserted property is that E never rises
above its value at the end of the kick by more than that (falling) error, and
ends lower.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Scene, Simulation

KICK = Perturbation(amplitude=1.0, plane="out", duration=1.0)


def _free_energy(rho_inf, dt, t_end=40.0):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="none"), perturbation=KICK,
                            numerics=Numerics(N=16, dt=dt, rho_inf=rho_inf), t_end=t_end,
                            outputs=Outputs(end_loads=False, omega3_mid=False))
    r = Simulation(scene).run()
    after = r["t"] >= KICK.duration
    return (r["E_strain"] + r["E_kin"])[after]


@pytest.mark.parametrize("dt", [0.01, 0.005])
def test_energy_conserved_without_damping(dt):
    e = _free_energy(1.0, dt)
    band = (e.max() - e.min()) / e[0]
    assert band < 1.2e-4 * (dt / 0.01) ** 2           # the O(dt²) band measured above, +40 %
    n5 = int(5.0 / dt)                                  # no drift: first and last 5 s agree
    assert abs(e[-n5:].mean() - e[:n5].mean()) / e[0] < 1e-5


def test_energy_band_shrinks_at_order_two():
    bands = [np.ptp(_free_energy(1.0, dt)) for dt in (0.01, 0.005)]
    assert 1.8 < np.log2(bands[0] / bands[1]) < 2.3


@pytest.mark.parametrize("rho_inf", [0.0, 0.5])
def test_energy_does_not_grow_with_numerical_damping(rho_inf):
    rises = []
    for dt in (0.01, 0.005):
        e = _free_energy(rho_inf, dt)
        assert e[-1] < e[0]
        rises.append(max(0.0, (e.max() - e[0]) / e[0]))
    # any rise above the post-kick energy is a discretization error that vanishes with dt
    # (measured order 1.78 for ρ∞ = 0 and 1.95 for ρ∞ = 0.5)
    assert np.log2(rises[0] / rises[1]) > 1.5


def _balance_residual(dt):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5),
                            numerics=Numerics(N=16, dt=dt, rho_inf=0.5), t_end=3.0,
                            outputs=Outputs(end_loads=False, omega3_mid=False))
    r = Simulation(scene).run()
    return np.abs(r["E_balance"]).max(), np.abs(r["W_drag"]).max()


def test_energy_balance_with_drag_and_follower_converges():
    """E(t) − E(0) − W_F − W_drag − W_kick → 0 at order 2 in dt."""
    (r1, w1), (r2, _), (r3, _) = (_balance_residual(dt) for dt in (0.02, 0.01, 0.005))
    assert r1 < 1e-3 * w1                      # already small beside the work done
    assert 1.8 < np.log2(r1 / r2) < 2.3 and 1.8 < np.log2(r2 / r3) < 2.3
