"""Does the twisted FF swirl flip? The question of paper Figs. 6–7 asked again with the supports
held at position level (docs/supports.md).

Twisted clamped–clamped rod, slack 0.65 (L_ee/L = 0.35), A = 0.8, Morison drag, F = 2 N/m switched
on at t = 0 from the base state, 2000 s per run. Against N ∈ {16, 24, 32, 48, 64} at dt = 0.02 s,
ρ∞ = 0.5, and at N = 24 against dt (0.01, 0.04 s), ρ∞ (0.9, 1.0) and the compatibility rows. For
each run: the swirl rate (rotation rate of the mid-span point about e3, fitted over 100 s
windows) in the first and the last window, the number of reversals (sign changes between
windows), the mean ω3 at mid-span, the peak-to-peak of E_T over 20–520 s and over the last 500 s
(the modulation that used to end in a flip), the largest support error and the CPU time.

    .venv/bin/python examples/paper/flip_study.py                 # all runs, 2 processes (≈ 15 min)
    .venv/bin/python examples/paper/flip_study.py --t-end 300     # a short look
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROD, Fluid, Loads, Numerics, Outputs, base_scene  # noqa: E402

CASE = {"slack": 0.65, "F": 2.0}
WINDOW = 100.0          # [s] swirl-rate windows
T_SWIRL = 20.0          # [s] start-up transient left out
RUNS = ([{"N": n, "dt": 0.02, "rho_inf": 0.5, "rows": "box"} for n in (16, 24, 32)]
        + [{"N": 24, "dt": dt, "rho_inf": 0.5, "rows": "box"} for dt in (0.01, 0.04)]
        + [{"N": 24, "dt": 0.02, "rho_inf": r, "rows": "box"} for r in (0.9, 1.0)]
        + [{"N": 24, "dt": 0.02, "rho_inf": 0.5, "rows": "geometric"}]
        + [{"N": n, "dt": 0.02, "rho_inf": 0.5, "rows": "box"} for n in (48, 64)])


def one_run(run: dict, t_end: float) -> dict:
    from rodfmu import Simulation
    scene, state, rates = base_scene(
        "FF", CASE["slack"], N=run["N"], dt=run["dt"], rod=ROD, fluid=Fluid(drag="morison"),
        loads=Loads(F=CASE["F"]), numerics=Numerics(N=run["N"], dt=run["dt"], rho_inf=run["rho_inf"],
                                                  compatibility=run["rows"]),
        outputs=Outputs(energies=True, end_loads=True, omega3_mid=True,
                        every=max(1, int(round(0.1 / run["dt"])))), t_end=t_end)
    sim = Simulation(scene, state=state, rates=rates)
    worst, cpu = 0.0, time.process_time()
    try:
        while sim.t < t_end - 1e-9:
            sim.advance_to(min(t_end, sim.t + 50.0))
            worst = max(worst, sim.support_error)
    except Exception as err:                      # a failed run is a result too
        return {**run, "failed": f"at t = {sim.t:.3f} s: {str(err)[:120]}"}
    cpu = time.process_time() - cpu
    r = sim.results
    t, p = r["t"], r["r_mid"]
    phi = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    edges = np.arange(T_SWIRL, t_end + 1e-9, min(WINDOW, (t_end - T_SWIRL) / 4.0))
    rates_w = np.array([np.polyfit(t[(t >= a) & (t < b)], phi[(t >= a) & (t < b)], 1)[0]
                        for a, b in zip(edges[:-1], edges[1:])])
    et = r["E_twist"]
    span = min(500.0, 0.4 * t_end)
    return {**run, "failed": None, "first": rates_w[0], "last": rates_w[-1],
            "reversals": int(np.count_nonzero(np.sign(rates_w[1:]) != np.sign(rates_w[:-1]))),
            "omega3_mean": float(np.mean(r["omega3_mid"][t > T_SWIRL])),
            "ET_early": float(np.ptp(et[(t >= T_SWIRL) & (t < T_SWIRL + span)])),
            "ET_late": float(np.ptp(et[t >= t_end - span])), "support_error": worst, "cpu": cpu}


def _print_row(r):
    head = f"| {r['N']} | {r['dt']:g} | {r['rho_inf']:g} | {r['rows']} |"
    if r["failed"]:
        print(f"{head} failed {r['failed']} |", flush=True)
        return
    print(f"{head} {r['first']:+.5f}, {r['last']:+.5f} | {r['reversals']} | {r['omega3_mean']:+.4f} | "
          f"{r['ET_early']:.1e} / {r['ET_late']:.1e} | {r['support_error']:.1e} | {r['cpu']:.0f} |",
          flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=2000.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--part", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.part is not None:                     # one worker: every workers-th run, in turn
        for run in RUNS[args.part::args.workers]:
            _print_row(one_run(run, args.t_end))
        return
    print(f"slack {CASE['slack']}, F = {CASE['F']} N/m, A = {ROD.A}, Morison, {args.t_end:g} s\n")
    print("| N | dt [s] | ρ∞ | rows | swirl rate [rad/s], first and last window | reversals | "
          "⟨ω3_mid⟩ [rad/s] | E_T p-p [J] | support error | CPU [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|", flush=True)
    # separate processes rather than a multiprocessing pool: pool workers were measured to run
    # these long runs many times slower than the same code in a process of its own
    procs = [subprocess.Popen([sys.executable, __file__, "--t-end", str(args.t_end), "--workers",
                               str(args.workers), "--part", str(k)]) for k in range(args.workers)]
    for proc in procs:
        proc.wait()


if __name__ == "__main__":
    main()
