"""CPU time to a periodic orbit / rotating wave: solved directly vs waited for by time stepping.

    python benchmarks/orbits.py            # prints the table quoted in docs/orbits.md
    python benchmarks/orbits.py --shooting     # dense against matrix-free shooting, N = 16 … 128
                                               # (≈ 5 min)
    python benchmarks/orbits.py --convergence  # ω of the flapping cycle in N and dt, the fold and
                                               # the swirl's rate in N (≈ 10 min)

Both methods run the same step map (rodfmu.orbits.StepMap, same dt). "Direct" is a
short settling run (to get near the attractor) plus Newton on the orbit to a residual
of 1e-10. "Time stepping" continues from the same start until the attractor's
frequency is known to 1e-6 relative: the interval between consecutive upward
crossings of the mid-span velocity equals the orbit's period T to 1e-6 (flapping), or
the turning rate of the mid-span curvature over one step equals Ω to 1e-6 (swirl).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Rod
from rodfmu.base_state import base_state
from rodfmu.core import layout as lay
from rodfmu.orbits import StepMap
from rodfmu.orbits.periodic import find_periodic_orbit, guess_by_recurrence, guess_from_run
from rodfmu.orbits.rotating import find_rotating_wave, omega_guess

DT = 0.02
TOL = 1e-6
MAX_TIME = 3000.0          # [s] of simulated time before time stepping gives up


def flapping_map(N, F, dt=DT):
    """(StepMap, start): FF slack 0.3 under F [N/m], Morison drag, with an in-plane kick."""
    bs = base_state("FF", 0.3, N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=dt)), state=bs.state)
    y = bs.state.copy()
    y[:, lay.VEL] = 1e-2 * np.sin(np.pi * np.arange(N + 1) / N)
    return m, m.pack(y, np.zeros_like(y))


def swirl_map(N, F=2.0):
    """(StepMap, start): the twisted FF slack-0.65 base state (A = 0.8) under F [N/m]."""
    bs = base_state("FF", 0.65, N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=DT)), state=bs.state)
    return m, m.pack(bs.state, np.zeros_like(bs.state))


def flapping(N, F=12.0, settle=60.0):
    m, x_start = flapping_map(N, F)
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
    m, x_start = swirl_map(N, F)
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


# the window of the guess's recurrence [s] per load: it holds one period of the cycle and not
# two (T ≈ 1.63 s at f = 400, 0.885 s at f = 800; a wider one let the recurrence pick twice the
# period at N = 128, dt = 0.01 s; crossings of the mid-span speed miss the f = 800 cycle's)
WINDOW = {400.0: 2.5, 800.0: 1.3}


def flapping_cycle(N, f, method, dt=DT, settle=60.0):
    """The FF slack-0.3 flapping cycle at F = f EI/L³ (Morison drag) from an in-plane kick:
    (orbit, CPU [s] of the settling run for the guess, CPU [s] of Newton and the multipliers)."""
    rod = Rod()
    m, x_start = flapping_map(N, f * rod.EI / rod.L ** 3, dt)
    t0 = time.process_time()
    xg, T = guess_by_recurrence(m, x_start, dt, settle, WINDOW[f])
    t1 = time.process_time()
    orbit = find_periodic_orbit(m, xg, T, int(round(T / dt)), method=method)
    return orbit, t1 - t0, time.process_time() - t1


def shooting(dense_ns=(16, 32), krylov_ns=(16, 32, 64, 128), loads=(400.0, 800.0)):
    """Dense against matrix-free shooting: CPU, Newton and GMRES iterations, ω, the leading
    out-of-plane multiplier."""
    print(f"dt = {DT} s; FF slack 0.3, Morison drag; CPU seconds of one run each\n")
    print("| f = F L³/EI | N | method | settling run for the guess [s] | Newton + multipliers [s] "
          "| Newton iterations | GMRES iterations | ω [rad/s] | leading out-of-plane \\|μ\\| |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f in loads:
        for N in sorted(set(dense_ns) | set(krylov_ns)):
            if f == 800.0 and N < 32:
                continue          # the kick settles on another cycle there (T ≈ 1.8 s)
            for method in ("dense", "krylov"):
                if N not in (dense_ns if method == "dense" else krylov_ns):
                    continue
                orbit, settle, solve = flapping_cycle(N, f, method)
                gm = "/".join(str(h["krylov"]) for h in orbit.history if "krylov" in h) or "–"
                mu = orbit.out_of_plane[0] if orbit.out_of_plane is not None else orbit.leading
                print(f"| {f:g} | {N} | {method} | {settle:.1f} | {solve:.2f} | "
                      f"{orbit.iterations} | {gm} | {2 * np.pi / orbit.T:.8f} | {abs(mu):.4g} |",
                      flush=True)


def convergence(ns=(32, 64, 128), dts=(0.02, 0.01, 0.005), loads=(400.0, 800.0)):
    """The flapping frequency in N and dt (matrix-free shooting), the FF slack-0.3 fold in N
    (rodfmu.onset) and the swirl's turning rate in N (rotating waves), with observed orders
    and Richardson limits."""
    from rodfmu.onset import flapping_onset

    def orders(v):
        return ", ".join(f"{np.log2(abs((v[i] - v[i + 1]) / (v[i + 1] - v[i + 2]))):.2f}"
                         for i in range(len(v) - 2))

    print("| f = F L³/EI | dt [s] | ω at N = " + " / ".join(map(str, ns))
          + " [rad/s] | observed orders in N | Richardson (last two, order 2) | CPU [s] |")
    print("|---|---|---|---|---|---|")
    for f in loads:
        for dt in dts:
            t0 = time.process_time()
            w = [2 * np.pi / flapping_cycle(N, f, "krylov", dt=dt)[0].T for N in ns]
            print(f"| {f:g} | {dt:g} | " + " / ".join(f"{x:.7f}" for x in w) + f" | {orders(w)} | "
                  f"{w[-1] + (w[-1] - w[-2]) / 3.0:.7f} | {time.process_time() - t0:.0f} |",
                  flush=True)
    fold_ns = (32, 64, 96, 128)
    t0 = time.process_time()
    F = [flapping_onset("FF", 0.3, Rod(), N=N, F_max=20.0, n_scan=6).F_cr for N in fold_ns]
    a, b = fold_ns[-2:]
    print("\n| FF slack-0.3 fold [N/m] at N = " + " / ".join(map(str, fold_ns))
          + " | observed order (32, 64, 128) | Richardson (96, 128) | CPU [s] |\n|---|---|---|---|")
    print("| " + " / ".join(f"{x:.6f}" for x in F) + " | "
          + orders([F[0], F[1], F[3]]) + f" | {F[-1] + (F[-1] - F[-2]) * a * a / (b * b - a * a):.6f} | "
          f"{time.process_time() - t0:.0f} |", flush=True)
    swirl_ns = (32, 64, 128)
    t0 = time.process_time()
    om = []
    for N in swirl_ns:
        m, x_start = swirl_map(N)
        xg, guess = omega_guess(m, x_start, DT, 20.0)
        om.append(find_rotating_wave(m, xg, guess, DT).Omega)
    print("\n| swirl Ω [rad/s] (FF 0.65, A = 0.8, F = 2 N/m, dt = 0.02 s) at N = "
          + " / ".join(map(str, swirl_ns)) + " | observed order | Richardson (64, 128) | CPU [s] |"
          "\n|---|---|---|---|")
    print("| " + " / ".join(f"{x:.7f}" for x in om) + f" | {orders(om)} | "
          f"{om[-1] + (om[-1] - om[-2]) / 3.0:.7f} | {time.process_time() - t0:.0f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shooting", action="store_true",
                    help="dense against matrix-free shooting, N = 16 … 128")
    ap.add_argument("--convergence", action="store_true",
                    help="ω of the flapping cycle in N and dt, the fold and the swirl in N")
    args = ap.parse_args()
    if args.shooting or args.convergence:
        if args.shooting:
            shooting()
        if args.convergence:
            convergence()
        return
    print("| scene | N | period [s] | direct CPU [s] | time stepping CPU [s] "
          "(simulated time [s]) | ratio |")
    print("|---|---|---|---|---|---|")
    for fn, N in ((flapping, 8), (flapping, 16), (swirl, 12), (swirl, 24)):
        name, N, T, direct, stepping, t = fn(N)
        print(f"| {name} | {N} | {T:.5f} | {direct:.2f} | {stepping:.2f} ({t:.0f}) | "
              f"{stepping / direct:.2f} |", flush=True)


if __name__ == "__main__":
    main()
