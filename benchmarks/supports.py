"""Supports held at position level, in the step or projected (docs/supports.md).

Held in the step (the default) or by the projection after each step, with the box or the
geometric compatibility rows: what is left of the far pose after each step, the energy balance,
the support's work, and a long violent run.

    .venv/bin/python benchmarks/supports.py            # table + 10⁵-step hold run (≈ 3 min)
    .venv/bin/python benchmarks/supports.py --quick    # table only, fewer cases
    .venv/bin/python benchmarks/supports.py --controller   # the 'pi' controller (≈ 3 min)
    .venv/bin/python benchmarks/supports.py --cost         # CPU per step, step vs projection

Table: FF flapping (slack 0.3, F = 25 N/m, Morison, 10 s) at N = 16, 32 and dt = 0.01,
0.005 s: the largest scaled pose error left after a step (position/L, angle), the mean scaled
pose correction per step (the projection's; 0 in the step), the largest |E_balance|, W_supports
and the Newton iterations. Hold run: the same scene for 10⁵ steps of dt = 0.01 s at N = 24
(1000 s of flapping), default numerics: the largest support error left after any step.
Controller (docs/accuracy.md): the 'pi' controller with the support held in the step, 3 s of
the same scene at rtol = atol = 1e-2 … 1e-6 (N = 24 from a backward-Euler start, N = 32 from
zero rates): steps or where it was refused; and at N = 16, 2 s, zero rates, its global error
(RMS over nodes and the κ, v, ω columns of |y − y_ref| / (scale + |y_ref|) at 2 s) against a
fixed-step reference of dt = 1e-4 s.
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


def pi_run(bs, N, t_end, tol, rates, columns=None):
    """A 'pi' run; ``columns``: how many of (κ, v, ω) the error estimate reads (default: the
    controller's own, 9 with rotary inertia)."""
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=1e-3, controller="pi", rtol=tol, atol=tol),
                     t_end=t_end, perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene, state=bs.state, rates=rates)
    if columns is not None:
        sim.controller.error_columns = columns
    return sim


def fixed_run(bs, N, t_end, dt):
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=dt), t_end=t_end,
                     perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    sim.advance_to(t_end, max_steps=10 ** 7)
    return sim


def controller(tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6), columns=None):
    for N, start in ((24, "None"), (32, "zeros")):
        bs = base_state("FF", 0.3, N=N)
        for tol in tols:
            sim = pi_run(bs, N, 3.0, tol, None if start == "None" else np.zeros_like(bs.state),
                         columns)
            try:
                sim.advance_to(3.0, max_steps=10 ** 6)
                verdict = f"{sim.n_steps} steps, {sim.n_rejected} rejected"
            except Exception as err:            # noqa: BLE001 - the refusal is the result
                verdict = f"refused at t = {sim.t:.3g} s: {str(err)[:60]}"
            print(f"pi N = {N} rates {start:<5s} rtol {tol:g}: {verdict}", flush=True)
    N, t_end = 16, 2.0
    bs = base_state("FF", 0.3, N=N)
    ref, coarse = fixed_run(bs, N, t_end, 1e-4), fixed_run(bs, N, t_end, 2e-4)
    scale = ref.model.varscale[:9]

    def error(sim):
        d = (sim.y - ref.y)[:, :9] / (scale + np.abs(ref.y[:, :9]))
        return float(np.sqrt(np.mean(d ** 2)))
    print(f"\nreference dt = 1e-4 s (N = {N}, {t_end} s): its error from dt = 2e-4 s "
          f"{error(coarse):.3g}")
    for tol in tols[:4]:
        sim = pi_run(bs, N, t_end, tol, np.zeros_like(bs.state), columns)
        sim.advance_to(t_end, max_steps=10 ** 7)
        e = error(sim)
        print(f"pi rtol {tol:g}: global error {e:.3g} (error/rtol {e / tol:.3g}), "
              f"{sim.n_steps} steps", flush=True)


def cost(ns=(16, 64), repeats=3, t_end=5.0):
    """CPU µs per step and Newton iterations per step of the flapping scene (dt = 0.01 s),
    the support held in the step against projected, interleaved, best of ``repeats``."""
    for N in ns:
        best = {}
        for _ in range(repeats):
            for supports in ("step", "projection"):
                sim = flapping(N, 0.01, "box", supports, t_end)
                sim.step()                               # compiled, first factorization
                cpu = time.process_time()
                sim.advance_to(t_end)
                per_step = 1e6 * (time.process_time() - cpu) / (sim.n_steps - 1)
                old = best.get(supports, (float("inf"), 0.0))
                best[supports] = min(old, (per_step, sim.n_newton / sim.n_steps))
        ratio = best["step"][0] / best["projection"][0]
        print(f"N = {N}: step {best['step'][0]:.0f} µs/step ({best['step'][1]:.2f} Newton), "
              f"projection {best['projection'][0]:.0f} µs/step ({best['projection'][1]:.2f}); "
              f"ratio {ratio:.2f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--controller", action="store_true", help="the 'pi' controller only")
    ap.add_argument("--cost", action="store_true", help="CPU per step, step vs projection")
    ap.add_argument("--columns", type=int, choices=(6, 9), default=None,
                    help="with --controller: the estimate reads κ, v (6) or κ, v, ω (9)")
    args = ap.parse_args(argv)
    if args.controller:
        controller(columns=args.columns)
        return
    if args.cost:
        cost()
        return
    runs = ((16, 0.01), (16, 0.005), (32, 0.01))
    cases = [(sup, rows, N, dt) for sup, rows in (("step", "box"), ("projection", "box"),
                                                  ("projection", "geometric"))
             for N, dt in runs]
    table(cases[::3] if args.quick else cases)
    if not args.quick:
        hold()


if __name__ == "__main__":
    main()
