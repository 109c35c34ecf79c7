"""Supports held at position level (docs/supports.md): held in the step (the default) or by the
projection after each step, with the box or the geometric compatibility rows; what is left of
the far pose after each step, the energy balance, the support's work, and a long violent run.

    .venv/bin/python benchmarks/supports.py            # table + 10⁵-step hold run (≈ 3 min)
    .venv/bin/python benchmarks/supports.py --quick    # table only, fewer cases

Table: FF flapping (slack 0.3, F = 25 N/m, Morison, 10 s) at N = 16, 32 and dt = 0.01,
0.005 s: the largest scaled pose error left after a step (position/L, angle), the mean scaled
pose correction per step (the projection's; 0 in the step), the largest |E_balance|, W_supports
and the Newton iterations. Hold run: the same scene for 10⁵ steps of dt = 0.01 s at N = 24
(1000 s of flapping), default numerics: the largest support error left after any step.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation
from rodfmu.base_state import base_state


def flapping(N, dt, rows, supports, t_end):
    bs = base_state("FF", 0.3, N=N)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=dt, compatibility=rows, supports=supports),
                     t_end=t_end, perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=max(1, int(0.05 / dt))))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def table(cases):
    print("supports    rows       N   dt      pose error after step  correction/step  "
          "max|E_balance| [J]  W_supports [J]  W_drag [J]  Newton")
    for supports, rows, N, dt in cases:
        sim = flapping(N, dt, rows, supports, 10.0)
        corr, left = [], 0.0
        while sim.t < 10.0 - 1e-9:
            sim.step()
            corr.append(sim.support_correction)
            left = max(left, sim.support_error)
        r = sim.results
        print(f"{supports:<11s} {rows:<10s} {N:<3d} {dt:<7g} {left:.1e}                {np.mean(corr):.2e}"
              f"         {np.abs(r['E_balance']).max():.3g}               {r['W_supports'][-1]:.3g}"
              f"           {r['W_drag'][-1]:.0f}       {sim.n_newton}", flush=True)


def hold(N=24, dt=0.01, steps=100_000):
    sim = flapping(N, dt, "auto", "auto", steps * dt)
    worst, cpu = 0.0, time.process_time()
    for _ in range(steps):
        sim.step()
        worst = max(worst, sim.support_error)
    cpu = time.process_time() - cpu
    cl = sim.centerline()
    print(f"\nhold: {steps} steps of FF flapping (N = {N}, dt = {dt} s, {steps * dt:g} s): largest "
          f"scaled support error after a step {worst:.1e}; far end now {cl[-1] - cl[0]} m "
          f"(nominal [0, 0, {0.7 * sim.scene.rod.L:g}]); E_kin {sim.outputs()['E_kin']:.2f} J; "
          f"CPU {cpu:.0f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    runs = ((16, 0.01), (16, 0.005), (32, 0.01))
    cases = [(sup, rows, N, dt) for sup, rows in (("step", "box"), ("projection", "box"),
                                                  ("projection", "geometric"))
             for N, dt in runs]
    table(cases[::3] if args.quick else cases)
    if not args.quick:
        hold()


if __name__ == "__main__":
    main()
