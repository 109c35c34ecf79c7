"""Small-amplitude vibrations against the Euler–Bernoulli and torsion-wave frequencies.

Each run starts from the exact mode shape as a velocity field on the straight
rod (v1 = ε φ_n, ω2 = v1' from eq. (3)), so the response is one mode; the
frequency is read from zero crossings over several periods. ρ∞ = 1 and
dt = T/400 make the time error (~(ω dt)²/12 ≈ 2e-5) negligible beside the
space error. The clamped–clamped oracle (zero axial load) is a clamp at s = L
that slides axially: an inextensible rod between two fixed clamps at distance L
is taut and cannot bend at all, and axial sliding is a second-order effect.
"""
import numpy as np
import pytest

from rodfmu import End, Fluid, Numerics, Outputs, Rod, Scene, Simulation

ROD = Rod()
OMEGA0 = np.sqrt(ROD.EI / (ROD.m * ROD.L ** 4))
ENDS = {"CF": ("clamped", "free"), "CC": ("clamped", "sliding")}


def _bending_mode(code, beta_L, s):
    """Euler–Bernoulli mode φ(s) and φ'(s) of a cantilever (CF) or clamped–clamped (CC) beam."""
    b = beta_L / ROD.L
    x = b * s
    if code == "CF":
        sig = (np.cosh(beta_L) + np.cos(beta_L)) / (np.sinh(beta_L) + np.sin(beta_L))
    else:
        sig = (np.cosh(beta_L) - np.cos(beta_L)) / (np.sinh(beta_L) - np.sin(beta_L))
    phi = np.cosh(x) - np.cos(x) - sig * (np.sinh(x) - np.sin(x))
    dphi = b * (np.sinh(x) + np.sin(x) - sig * (np.cosh(x) - np.cos(x)))
    return phi, dphi


def _measured_frequency(scene, state, omega_exact, column, node, periods=5):
    sim = Simulation(scene, state=state)
    t_end = periods * 2 * np.pi / omega_exact
    ts, xs = [], []
    while sim.t < t_end:
        sim.step()
        ts.append(sim.t)
        xs.append(sim.y[node, column])
    ts, xs = np.array(ts), np.array(xs)
    i = np.nonzero(np.sign(xs[:-1]) != np.sign(xs[1:]))[0]
    crossings = ts[i] - xs[i] * (ts[i + 1] - ts[i]) / (xs[i + 1] - xs[i])
    period = 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    return 2 * np.pi / period


def _bending_error(code, beta_L, N):
    omega = beta_L ** 2 * OMEGA0
    start, end = ENDS[code]
    scene = Scene(start=End(start), end=End(end), fluid=Fluid(drag="none"),
                  numerics=Numerics(N=N, dt=2 * np.pi / omega / 400, rho_inf=1.0),
                  rotary_inertia=False,
                  outputs=Outputs(energies=False, end_loads=False, omega3_mid=False))
    s = np.linspace(0.0, ROD.L, N + 1)
    phi, dphi = _bending_mode(code, beta_L, s)
    y0 = np.zeros((N + 1, 12))
    y0[:, 3], y0[:, 7] = 1e-4 * phi, 1e-4 * dphi
    return _measured_frequency(scene, y0, omega, column=3, node=int(0.37 * N)) / omega - 1.0


CASES = [("CF", 1.8751), ("CF", 4.6941), ("CC", 4.7300), ("CC", 7.8532)]


@pytest.mark.parametrize("code, beta_L", CASES)
def test_bending_frequency_within_half_percent(code, beta_L):
    assert abs(_bending_error(code, beta_L, N=64)) < 5e-3


@pytest.mark.parametrize("code, beta_L", CASES)
def test_bending_frequency_converges_at_order_two(code, beta_L):
    e16, e32 = _bending_error(code, beta_L, 16), _bending_error(code, beta_L, 32)
    order = np.log2(abs(e16 / e32))
    assert 1.8 < order < 2.3, (e16, e32)


@pytest.mark.parametrize("n", [1, 2])
def test_torsional_wave_frequency(n):
    """Cantilever, rotary inertia on: ω_n = (2n − 1)π/(2L) √(GJ/(ρ J_p)), ρ J_p = m d²/8."""
    N = 64
    c = np.sqrt(ROD.GJ / ROD.rotary_inertia[2])
    omega = (2 * n - 1) * np.pi / (2 * ROD.L) * c
    scene = Scene.with_ends("CF", fluid=Fluid(drag="none"),
                            numerics=Numerics(N=N, dt=2 * np.pi / omega / 400, rho_inf=1.0),
                            outputs=Outputs(energies=False, end_loads=False, omega3_mid=False))
    s = np.linspace(0.0, ROD.L, N + 1)
    y0 = np.zeros((N + 1, 12))
    y0[:, 8] = 1e-3 * np.sin((2 * n - 1) * np.pi * s / (2 * ROD.L))
    measured = _measured_frequency(scene, y0, omega, column=8, node=int(0.81 * N))
    # box scheme on a wave equation: relative error ≈ (k ds)²/12, k = (2n−1)π/(2L)
    assert abs(measured / omega - 1) < 2e-3
