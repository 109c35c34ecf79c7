"""Where the adaptive controller's cost goes on the flapping limit cycle (docs/accuracy.md).

The scene of ``benchmarks/work_precision.py --scene flapping`` (FF, slack 0.3, A = 0.8,
F = 25 N/m, Morison, in-plane kick 0.01 N/m over 0.5 s, rates None, 25 s; the frequency is
read on 15–25 s) at N = 32: fixed steps and rtol = atol, the frequency error against the
Richardson extrapolation dt → 0 of dt = 1.25 and 0.625 ms, and per run what an attempt costs:

    PYTHONPATH=. nice .venv/bin/python benchmarks/controller_cost.py            # ≈ 3 min
    PYTHONPATH=. nice .venv/bin/python benchmarks/controller_cost.py --tols 1e-2 1e-3
    PYTHONPATH=. nice .venv/bin/python benchmarks/controller_cost.py --filter   # a study
    PYTHONPATH=. nice .venv/bin/python benchmarks/controller_cost.py --dts 0.01 0.005 0.0025 \
        --tols 1e-2 1e-3 --target 0.6                    # the law aimed lower (or --theta 0)

Printed per run: steps, rejections in the start (0–1 s) and on the cycle (5–25 s), steps per
simulated second in both, Newton iterations per attempt, Jacobian factorizations per step
(a kept factor is reused only if the step's c_rate changed by ≤ MAX_RATE_CHANGE and the
last contraction was fast, rodfmu.core.newton), the share of steps whose h changed by more
than MAX_RATE_CHANGE, the spread of h on the cycle, CPU; and for the adaptive runs the
attempts and CPU over the fixed curve's at equal frequency error (interpolated log–log).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import work_precision as wp  # noqa: E402

from rodfmu import Fluid, Loads, Outputs, Perturbation, Rod, Simulation  # noqa: E402
from rodfmu.base_state import base_state  # noqa: E402
from rodfmu.core.newton import MAX_RATE_CHANGE, NS_FACTORIZATIONS  # noqa: E402

N = 32
SPEC = wp.FLAPPING
START, CYCLE = (0.0, 1.0), (5.0, SPEC.t_end)     # [s] windows of the step statistics
FILTERED = False      # --filter: benchmarks/supports.py's filtered estimate drives the law


def run(dt, rtol):
    """One run of the scene (dt [s] fixed, or rtol = atol with the first step 1e-3 s):
    (frequency [1/s], CPU s, statistics dict)."""
    bs = base_state("FF", SPEC.slack, rod=Rod(A=0.8), N=N)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=SPEC.F),
                     perturbation=Perturbation(amplitude=SPEC.kick, plane="in"),
                     numerics=wp._numerics(N, dt if rtol is None else 1e-3, 0.5, rtol),
                     outputs=Outputs(end_loads=True), t_end=SPEC.t_end)
    sim = Simulation(scene, state=bs.state, rates=None)
    if FILTERED and rtol is not None:      # the estimate through the Newton matrix (a study)
        import supports
        supports.instrument(sim, True)
    rejected_at = []
    attempt = sim._attempt

    def counted(h):                       # the times of the rejected attempts
        result = attempt(h)
        if not result.accepted:
            rejected_at.append(sim.t)
        return result
    sim._attempt = counted
    cpu = time.process_time()
    sim.advance_to(SPEC.t_end)
    cpu = time.process_time() - cpu
    res = sim.results
    t = res["t"]
    omega = wp.frequency(t, res["r_mid"][:, 0], SPEC.window[0])
    h = np.diff(t)
    change = np.abs(h[1:] / h[:-1] - 1.0)
    on_cycle = t[1:] > CYCLE[0]
    rej = np.asarray(rejected_at)
    stats = {"steps": sim.n_steps, "rejected": sim.n_rejected,
             "rej_start": int(np.sum((rej >= START[0]) & (rej < START[1]))),
             "rej_cycle": int(np.sum(rej >= CYCLE[0])),
             "rate_start": np.sum(t[1:] < START[1]) / (START[1] - START[0]),
             "rate_cycle": np.sum(on_cycle) / (CYCLE[1] - CYCLE[0]),
             "newton": sim.n_newton / (sim.n_steps + sim.n_rejected),
             "factor": sim.stepper.newton_state[NS_FACTORIZATIONS] / sim.n_steps,
             "changed": float(np.mean(change > MAX_RATE_CHANGE)),
             "h_cycle": np.quantile(h[on_cycle], [0.05, 0.5, 0.95])}
    return omega, cpu, stats


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dts", type=float, nargs="+", default=[0.01, 0.005, 0.0025, 0.00125])
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-2, 3e-3, 1e-3, 1e-4])
    ap.add_argument("--target", type=float, help="the law's aim (controllers.TARGET)")
    ap.add_argument("--theta", type=float, help="the tolerance's exponent (controllers.THETA)")
    ap.add_argument("--filter", action="store_true", help="the estimate filtered through the "
                    "Newton matrix (benchmarks/supports.py filter_error)")
    args = ap.parse_args(argv)
    global FILTERED
    FILTERED = args.filter
    from rodfmu import controllers
    if args.target is not None:
        controllers.TARGET = args.target
    if args.theta is not None:
        controllers.THETA, controllers.K = args.theta, 3.0 - args.theta
    coarse, fine = (run(d, None)[0] for d in SPEC.dt_ref)
    ref = wp.richardson({"w": coarse}, {"w": fine}, SPEC.dt_ref[0] / SPEC.dt_ref[1])["w"]
    print(f"reference ω = {ref:.9g} 1/s (dt = {SPEC.dt_ref[0]:g}, {SPEC.dt_ref[1]:g} s differ "
          f"by {abs(fine / coarse - 1):.2g})")
    print("| run | frequency error | steps (rejected: start, cycle) | steps/s start, cycle | "
          "Newton/attempt | factorizations/step | share |Δh/h| > 0.1 | "
          "h on the cycle 5/50/95 % [s] "
          "| CPU s | attempts, CPU ÷ fixed at equal error |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    fixed = []
    for kind, values in (("fixed dt", args.dts), ("rtol", args.tols)):
        for x in values:
            omega, cpu, s = run(x, None) if kind == "fixed dt" else run(None, x)
            err = abs(omega / ref - 1.0)
            ratio = "—"
            if kind == "fixed dt":
                fixed.append((err, s["steps"], cpu))
            elif (at := wp.cost_at_error(err, fixed)) is not None:
                ratio = f"{(s['steps'] + s['rejected']) / at[0]:.2f}, {cpu / at[1]:.2f}"
            q = s["h_cycle"]
            print(f"| {kind} {x:g} | {err:.3g} | {s['steps']} ({s['rejected']}: {s['rej_start']}, "
                  f"{s['rej_cycle']}) | {s['rate_start']:.0f}, {s['rate_cycle']:.0f} | "
                  f"{s['newton']:.2f} | {s['factor']:.3f} | {s['changed']:.3f} | "
                  f"{q[0]:.3g}, {q[1]:.3g}, {q[2]:.3g} | {cpu:.2f} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
