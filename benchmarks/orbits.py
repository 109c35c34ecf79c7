"""CPU time to a periodic orbit / rotating wave: solved directly vs waited for by time stepping.

    python benchmarks/orbits.py            # prints the table quoted in docs/orbits.md

Both methods run the same step map (rodfmu.orbits.StepMap, same dt). "Direct" is a
short settling run (to get near the attractor) plus Newton on the orbit to a residual
of 1e-10. "Time stepping" continues from the same start until the attractor's
frequency is known to 1e-6 relative: the interval between consecutive upward
crossings of the mid-span velocity equals the orbit's period T to 1e-6 (flapping), or
the turning rate of the mid-span curvature over one step equals Ω to 1e-6 (swirl).
"""
from __future__ import annotations

import time

import numpy as np

from rodfmu import Fluid, Loads, Numerics
from rodfmu.base_state import base_state
from rodfmu.core import layout as lay
from rodfmu.orbits import StepMap
from rodfmu.orbits.periodic import find_periodic_orbit, guess_from_run
from rodfmu.orbits.rotating import find_rotating_wave, omega_guess

DT = 0.02
TOL = 1e-6
MAX_TIME = 3000.0          # [s] of simulated time before time stepping gives up


def flapping(N, F=12.0, settle=60.0):
    bs = base_state("FF", 0.3, N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=DT)), state=bs.state)
    y = bs.state.copy()
    y[:, lay.VEL] = 1e-2 * np.sin(np.pi * np.arange(N + 1) / N)
    x_start = m.pack(y, np.zeros_like(y))
    signal = lambda x: m.unpack(x)[0][N // 2, lay.VEL]           # noqa: E731
    t0 = time.process_time()
    xg, T = guess_from_run(m, x_start, DT, settle, signal)
    orbit = find_periodic_orbit(m, xg, T, int(round(T / DT)))
    direct = time.process_time() - t0
    # time stepping with the orbit's step, from the same start
    dt = orbit.T / orbit.steps
    t0 = time.process_time()
    x, prev, t, last = x_start, signal(x_start), 0.0, None
    while t < MAX_TIME:
        x = m.step(x, dt)
        cur = signal(x)
        t += dt
        if prev < 0.0 <= cur:
            tc = t - dt * cur / (cur - prev)
            if last is not None and abs((tc - last) / orbit.T - 1.0) < TOL:
                break
            last = tc
        prev = cur
    stepping = time.process_time() - t0
    return "FF 0.3 cycle from a small kick (docs/orbits.md: A), F = %g" % F, N, orbit.T, direct, stepping, t


def swirl(N, F=2.0, settle=20.0):
    bs = base_state("FF", 0.65, N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=DT)), state=bs.state)
    x_start = m.pack(bs.state, np.zeros_like(bs.state))
    t0 = time.process_time()
    xg, om = omega_guess(m, x_start, DT, settle)
    rw = find_rotating_wave(m, xg, om, DT)
    direct = time.process_time() - t0
    mid = N // 2
    angle = lambda x: np.arctan2(m.unpack(x)[0][mid, 1], m.unpack(x)[0][mid, 0])  # noqa: E731
    t0 = time.process_time()
    x, t, a = x_start, 0.0, angle(x_start)
    while t < MAX_TIME:
        x = m.step(x, DT)
        t += DT
        b = angle(x)
        rate = np.angle(np.exp(1j * (b - a))) / DT
        a = b
        if t > 1.0 and abs(rate / rw.Omega - 1.0) < TOL:
            break
    stepping = time.process_time() - t0
    return "swirl FF 0.65, A = 0.8, F = %g" % F, N, 2 * np.pi / abs(rw.Omega), direct, stepping, t


def main():
    print("| scene | N | period [s] | direct CPU [s] | time stepping CPU [s] "
          "(simulated time [s]) | ratio |")
    print("|---|---|---|---|---|---|")
    for fn, N in ((flapping, 8), (flapping, 16), (swirl, 12), (swirl, 24)):
        name, N, T, direct, stepping, t = fn(N)
        print(f"| {name} | {N} | {T:.5f} | {direct:.2f} | {stepping:.2f} ({t:.0f}) | "
              f"{stepping / direct:.2f} |", flush=True)


if __name__ == "__main__":
    main()
