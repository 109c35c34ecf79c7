"""Does the twisted FF swirl flip? The question of paper Figs. 6–7 asked again with the supports
held at position level (docs/supports.md).

Twisted clamped–clamped rod, slack 0.65 (L_ee/L = 0.35), A = 0.8, Morison drag, F = 2 N/m switched
on at t = 0 from the base state, 2000 s per run. Against N ∈ {16, 24, 32, 48, 64} at dt = 0.02 s,
ρ∞ = 0.5, and at N = 24 against dt (0.01, 0.04 s) and ρ∞ (0.9, 1.0). For each run: the first
reversal of the shape's rotation about e3 (if any), the swirl rate (mid-span azimuth), the mean
ω3 at mid-span, the peak-to-peak of E_T over the last 500 s against the first 500 s (growth of
the modulation that used to end in a flip), the largest support error of the run and the CPU time.

    .venv/bin/python examples/paper/flip_study.py                 # all runs, 2 processes
    .venv/bin/python examples/paper/flip_study.py --t-end 300     # a short look
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import (ROD, SWIRL_T0, Fluid, Loads, Numerics, Outputs, base_scene, figure,  # noqa: E402
                    save, swirl_summary)

CASE = {"slack": 0.65, "F": 2.0}
RUNS = ([{"N": n, "dt": 0.02, "rho_inf": 0.5, "rows": "box"} for n in (64, 48, 32, 24, 16)]
        + [{"N": 24, "dt": dt, "rho_inf": 0.5, "rows": "box"} for dt in (0.01, 0.04)]
        + [{"N": 24, "dt": 0.02, "rho_inf": r, "rows": "box"} for r in (0.9, 1.0)]
        + [{"N": n, "dt": 0.02, "rho_inf": 0.5, "rows": "geometric"} for n in (24, 48)])


def one_run(run: dict, t_end: float) -> dict:
    from rodfmu import Simulation
    scene, state, rates = base_scene(
        "FF", CASE["slack"], N=run["N"], dt=run["dt"], rod=ROD, fluid=Fluid(drag="morison"),
        loads=Loads(F=CASE["F"]), numerics=Numerics(N=run["N"], dt=run["dt"], rho_inf=run["rho_inf"],
                                                  compatibility=run["rows"]),
        outputs=Outputs(energies=True, end_loads=True, omega3_mid=True,
                        every=max(1, int(round(0.1 / run["dt"])))),
        t_end=t_end)
    sim = Simulation(scene, state=state, rates=rates)
    worst = 0.0
    cpu = time.process_time()
    while sim.t < t_end - 1e-9:
        sim.advance_to(min(t_end, sim.t + 10.0))
        worst = max(worst, sim.support_error)
    cpu = time.process_time() - cpu
    res = sim.results
    s = swirl_summary(res, t_swirl=(SWIRL_T0, min(300.0, t_end)))
    t, et = res["t"], res["E_twist"]
    span = min(500.0, 0.4 * t_end)
    early = np.ptp(et[(t >= SWIRL_T0) & (t < SWIRL_T0 + span)])
    late = np.ptp(et[t >= t_end - span])
    return {**run, "t_end": t_end, "first_reversal": float(s["reversals"][0]) if s["reversals"].size
            else math.nan, "reversals": int(s["reversals"].size), "rate": s["omega1_geometric"],
            "sign": s["swirl_sign"], "late_rate": s["late_rate"], "omega3_mean": s["omega3_mean"],
            "ET_ptp_early": float(early), "ET_ptp_late": float(late), "support_error": worst,
            "cpu": cpu, "regime": s["regime"], "t": t[::10], "phi_rate": None,
            "ET": et[::10]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=2000.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from rodfmu.base_state import base_state
    for n in sorted({r["N"] for r in RUNS}):        # build (and cache) the base states once
        base_state("FF", CASE["slack"], rod=ROD, N=n)
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(one_run, RUNS, [args.t_end] * len(RUNS)))
    print(f"\nslack {CASE['slack']}, F = {CASE['F']} N/m, A = {ROD.A}, Morison, {args.t_end:g} s")
    print("rows       N   dt    rho_inf  first reversal [s]  reversals  swirl rate [rad/s]  late rate  "
          "<omega3_mid>  E_T p-p first/last 500 s [J]  max support error  regime  CPU [s]")
    for r in rows:
        print(f"{r['rows']:<10s} {r['N']:<3d} {r['dt']:<5g} {r['rho_inf']:<7g}  {r['first_reversal']:>10.1f}        "
              f"{r['reversals']:>3d}       {r['sign'] * r['rate']:+.4f}          {r['late_rate']:+.4f}   "
              f"{r['omega3_mean']:+.4f}      {r['ET_ptp_early']:.4f} / {r['ET_ptp_late']:.4f}"
              f"          {r['support_error']:.1e}    {r['regime']:<7s}  {r['cpu']:.0f}")
    fig, ax = figure(1, 2, size=(12.0, 4.0))
    for r in rows:
        if r["dt"] == 0.02 and r["rho_inf"] == 0.5 and r["rows"] == "box":
            ax[0, 0].plot(r["t"], r["ET"], lw=0.6, label=f"N = {r['N']}")
    ax[0, 0].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("E_T [J]")
    ax[0, 0].set_title("twist energy (dt = 0.02 s, ρ∞ = 0.5)", fontsize=9)
    ax[0, 0].legend(fontsize=7)
    base = sorted((r for r in rows if r["dt"] == 0.02 and r["rho_inf"] == 0.5 and r["rows"] == "box"),
                  key=lambda r: r["N"])
    ax[0, 1].plot([r["N"] for r in base], [r["rate"] for r in base], "ko-")
    ax[0, 1].set_xlabel("N (cells)")
    ax[0, 1].set_ylabel("swirl rate [rad/s]")
    ax[0, 1].set_title("rotation rate of the shape about e3", fontsize=9)
    save(fig, "flip_study")


if __name__ == "__main__":
    main()
