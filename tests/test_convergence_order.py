"""Observed order of accuracy on a nonlinear, large-amplitude 3D-capable run.

A cantilever with Morison drag and a follower force is kicked out of plane by a
2 N/m pulse (mid-span deflection ≈ 0.5 m, tip rotation ≈ 20°; nonlinear
drag and geometry). The observed order from three refinements,
p = log2(|q_h − q_{h/2}| / |q_{h/2} − q_{h/4}|), must be ≈ 2 for the
quantities a user reads: mid-span position, strain and kinetic energy.
"""
import numpy as np
import pytest

from rodfmu import Fluid, Loads, Numerics, Perturbation, Scene, Simulation


def _quantities(N, dt, rho_inf, compatibility="auto"):
    scene = Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            numerics=Numerics(N=N, dt=dt, rho_inf=rho_inf,
                                              compatibility=compatibility),
                            perturbation=Perturbation(amplitude=2.0, plane="out", duration=1.5),
                            t_end=2.0)
    sim = Simulation(scene)
    sim.run()
    out = sim.outputs()
    return np.array([out["r_mid"][1], out["r_mid"][2], out["E_strain"], out["E_kin"]])


def _observed_orders(values):
    d = np.abs(np.diff(np.array(values), axis=0))
    return np.log2(d[0] / d[1])


@pytest.mark.parametrize("rho_inf", [0.5, 1.0])
def test_order_two_in_time(rho_inf):
    orders = _observed_orders([_quantities(16, dt, rho_inf) for dt in (0.02, 0.01, 0.005)])
    assert np.all((orders > 1.8) & (orders < 2.3)), orders


def test_order_two_in_space():
    orders = _observed_orders([_quantities(N, 0.001, 0.5) for N in (16, 32, 64)])
    assert np.all((orders > 1.8) & (orders < 2.3)), orders
