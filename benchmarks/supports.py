"""Supports held at position level (docs/supports.md): what the projection corrects, what it
does to the energy balance, and how well the supports hold in a long violent run.

    .venv/bin/python benchmarks/supports.py            # table + 10⁵-step hold run (≈ 5 min)
    .venv/bin/python benchmarks/supports.py --quick    # table only, fewer cases

Table: FF flapping (slack 0.3, F = 25 N/m, Morison, 10 s) for the box and the geometric
compatibility rows at N = 16, 32 and dt = 0.01, 0.005 s: mean and largest scaled pose
correction per step, and the largest |E_balance|. Hold run: the same scene for 10⁵ steps of
dt = 0.01 s at N = 24 (1000 s of flapping): the largest support error left after any step.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation
from rodfmu.base_state import base_state


def flapping(N, dt, rows, t_end):
    bs = base_state("FF", 0.3, N=N)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=dt, compatibility=rows), t_end=t_end,
                     perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=max(1, int(0.05 / dt))))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def table(cases):
    print("rows       N   dt      correction/step mean  max       max|E_balance| [J]  W_supports [J]  W_drag [J]")
    for rows, N, dt in cases:
        sim = flapping(N, dt, rows, 10.0)
        corr = []
        while sim.t < 10.0 - 1e-9:
            sim.step()
            corr.append(sim.support_correction)
        r = sim.results
        print(f"{rows:<10s} {N:<3d} {dt:<7g} {np.mean(corr):.2e}              {np.max(corr):.2e}  "
              f"{np.abs(r['E_balance']).max():.3g}               {r['W_supports'][-1]:.3g}"
              f"          {r['W_drag'][-1]:.0f}", flush=True)


def hold(N=24, dt=0.01, steps=100_000):
    sim = flapping(N, dt, "box", steps * dt)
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
    cases = [(rows, N, dt) for rows in ("box", "geometric") for N, dt in
             ((16, 0.01), (16, 0.005), (32, 0.01))]
    table(cases[:1] + cases[3:4] if args.quick else cases)
    if not args.quick:
        hold()


if __name__ == "__main__":
    main()
