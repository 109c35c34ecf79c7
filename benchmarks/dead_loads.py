"""Dead loads: the numbers of docs/dead_loads.md and what gravity costs a step.

    PYTHONPATH=. .venv/bin/python benchmarks/dead_loads.py [--repeats 5]

Prints the compound pendulum's period error against the elliptic integral (N = 16, 32, 64),
the cantilever under a dead tip force against the elastica (N = 16, 32, 64), and the cost of a
step with gravity on against the same scene without it (best of the repeats, interleaved): on
Beck's cantilever (a tip follower force, Morison drag), which gravity across the rod makes fall
and swing far, and on the paper's FF flapping in water, to which gravity normal to its plane
adds little motion.
"""
import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from rodfmu import Scene, Simulation  # noqa: E402
from rodfmu.base_state import base_state  # noqa: E402
from rodfmu.scene import Loads, Numerics, Outputs, Perturbation, load_toml  # noqa: E402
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


def _cost_row(N, repeats, scene_of):
    """(ms per step without, with gravity; Newton iterations per step without, with): best of
    ``repeats`` interleaved runs of the (scene, start state) ``scene_of(N, on)`` returns."""
    times, its = {False: np.inf, True: np.inf}, {}
    for _ in range(repeats):
        for on in (False, True):
            scene, state = scene_of(N, on)
            sim = Simulation(scene, state=state,
                             rates=None if state is None else np.zeros_like(state))
            t0 = time.perf_counter()
            sim.run()
            times[on] = min(times[on], (time.perf_counter() - t0) / sim.n_steps)
            its[on] = sim.n_newton / sim.n_steps
    print(f"| {N} | {1e3 * times[False]:.4f} | {1e3 * times[True]:.4f} | "
          f"{times[True] / times[False]:.3f} | {its[False]:.2f}, {its[True]:.2f} |")


def cost(repeats: int) -> None:
    header = ("| N | without gravity | with g = 9.81 m/s^2 | ratio | Newton/step without, with |\n"
              "|---|---|---|---|---|")
    beck = Scene.from_toml(ROOT / "rodfmu" / "scenes" / "cf_beck.toml")

    def beck_of(N, on):             # gravity across the rod: it falls and swings far
        loads = Loads(F=beck.loads.F, P_tip=beck.loads.P_tip,
                      gravity=(9.81, 0.0, 0.0) if on else (0.0, 0.0, 0.0))
        return beck.replace(loads=loads, numerics=Numerics(N=N, dt=2e-3),
                            perturbation=Perturbation(amplitude=0.05, duration=0.2),
                            outputs=Outputs(), t_end=1.0), None

    data = load_toml(ROOT / "rodfmu" / "scenes" / "ff_flapping.toml")
    slack = data.pop("base_state")["slack"]
    flap = Scene.from_dict(data)
    states = {}

    def flap_of(N, on):             # the paper's flapping, gravity across its plane, in water
        if N not in states:
            states[N] = base_state("FF", slack, N=N).state
        loads = dataclasses.replace(flap.loads, gravity=(0.0, 9.81, 0.0) if on else (0.0, 0.0, 0.0))
        return flap.replace(loads=loads, numerics=Numerics(N=N, dt=2e-3),
                            outputs=Outputs(), t_end=1.0), states[N]

    print("\nBeck's cantilever (cf_beck.toml), gravity across, 1 s: ms per step, best of", repeats)
    print(header)
    for N in (16, 32, 64):
        _cost_row(N, repeats, beck_of)
    print(f"\nFF flapping (ff_flapping.toml, slack {slack:g}), gravity normal to its plane, 1 s, "
          "best of", repeats)
    print(header)
    for N in (16, 32, 64):
        _cost_row(N, repeats, flap_of)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    pendulum()
    cantilever()
    cost(args.repeats)


if __name__ == "__main__":
    main()
