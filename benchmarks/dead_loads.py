"""Dead loads: the numbers of docs/dead_loads.md and what gravity costs a step.

    PYTHONPATH=. .venv/bin/python benchmarks/dead_loads.py [--repeats 5]

Prints the compound pendulum's period error against the elliptic integral (N = 16, 32, 64),
the cantilever under a dead tip force against the elastica (N = 16, 32), and the cost of a
step with gravity on against the same scene without it (the paper's cantilever under a tip
follower force, Beck's flutter, Morison drag; best of the repeats, interleaved).
"""
import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from rodfmu import Scene, Simulation  # noqa: E402
from rodfmu.scene import Loads, Numerics, Outputs, Perturbation  # noqa: E402
from test_dead_loads import (CANTILEVER, _compound_pendulum_period, _elastica_tip,  # noqa: E402
                             _pendulum_period, _settled)


def pendulum() -> None:
    exact = _compound_pendulum_period()
    print(f"compound pendulum, theta0 = 0.5 rad: exact period {exact:.9f} s")
    print("| N | period [s] | error | newton / step |")
    print("|---|---|---|---|")
    for N in (16, 32, 64):
        T, _, _, r = _pendulum_period(N)
        its = np.diff(r["newton_iterations"]).mean()          # a cumulative count
        print(f"| {N} | {T:.9f} | {T / exact - 1:.3e} | {its:.2f} |")


def cantilever() -> None:
    P = 3.0
    x, z = _elastica_tip(lambda s: P + 0.0 * s)
    print(f"\ncantilever, dead tip force P L^2/EI = {P:g}: elastica tip ({x:.7f}, {z:.7f})")
    print("| N | tip error / L |")
    print("|---|---|")
    for N in (16, 32, 64):
        tip, _ = _settled(N, Loads(end_force=(-P, 0.0, 0.0)))
        print(f"| {N} | {math.hypot(tip[0] - x, tip[2] - z) / CANTILEVER.L:.3e} |")


def cost(repeats: int) -> None:
    base = Scene.from_toml(ROOT / "rodfmu" / "scenes" / "cf_beck.toml")
    print("\nBeck's cantilever (cf_beck.toml), 1 s: ms per step, best of", repeats)
    print("| N | without gravity | with g = 9.81 m/s^2 across | ratio | Newton/step without, with |")
    print("|---|---|---|---|---|")
    for N in (16, 32, 64):
        times, its = {False: np.inf, True: np.inf}, {}
        for _ in range(repeats):
            for on in (False, True):
                loads = Loads(F=base.loads.F, P_tip=base.loads.P_tip,
                              gravity=(9.81, 0.0, 0.0) if on else (0.0, 0.0, 0.0))
                scene = base.replace(loads=loads, numerics=Numerics(N=N, dt=2e-3),
                                     perturbation=Perturbation(amplitude=0.05, duration=0.2),
                                     outputs=Outputs(), t_end=1.0)
                sim = Simulation(scene)
                t0 = time.perf_counter()
                sim.run()
                times[on] = min(times[on], (time.perf_counter() - t0) / sim.n_steps)
                its[on] = sim.n_newton / sim.n_steps
        print(f"| {N} | {1e3 * times[False]:.4f} | {1e3 * times[True]:.4f} | "
              f"{times[True] / times[False]:.3f} | {its[False]:.2f}, {its[True]:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    pendulum()
    cantilever()
    cost(args.repeats)


if __name__ == "__main__":
    main()
