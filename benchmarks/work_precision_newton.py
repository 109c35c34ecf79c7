"""Work–precision of two Newton solvers: the rodfmu of a git revision against this tree.

The points of README's "What accuracy costs" table on the flapping scene of
:mod:`work_precision` (FF, slack 0.3, F = 25 N/m, Morison drag, ρ∞ = 0.5, window
[15, 25] s): fixed steps (N, dt) = (24, 0.04 s), (48, 0.02 s), (128, 0.0025 s) and the PI
controller (N, rtol = atol) = (24, 1e-2), (48, 1e-3), (128, 1e-5), each run with the
package of revision REV (before the simplified Newton, say) and with this tree, one
after the other in the same process, so that the two CPU times share the machine's
state. Errors are relative, against the space reference of :mod:`work_precision`
(Richardson extrapolation of N = 128 and 256 at dt = 0.005 s, computed with this tree);
the last columns compare the two solvers' answers directly, which the Newton tolerance
bounds far below the discretization error.

Run (from the repository root, ≈ 4 min of which ≈ 1 min compiles REV's kernels)::

    nice .venv/bin/python benchmarks/work_precision_newton.py --baseline REV

Writes ``results/benchmarks/work_precision_newton.{md,json}``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import rodfmu                                                      # noqa: E402
from rodfmu.base_state import base_state                          # noqa: E402
from bench_core import baseline_package                           # noqa: E402
from work_precision import (FLAPPING, RESULTS, flapping_values, rel_err,  # noqa: E402
                            richardson)

FIXED = ((24, 0.04), (48, 0.02), (128, 0.0025))         # (N, dt [s]) of README's table
ADAPTIVE = ((24, 1e-2), (48, 1e-3), (128, 1e-5))        # (N, rtol = atol)
REFERENCE_N = (128, 256)                                # space reference at FLAPPING.dt_fine


def run(pkg, N, dt, rtol=None, spec=FLAPPING):
    """Integrate the flapping scene with package ``pkg``: (values, CPU s per simulated s,
    steps, Newton iterations, factorizations or None when the package does not count them)."""
    bs = base_state("FF", spec.slack, rod=rodfmu.Rod(A=0.8), N=N)  # the same state for both
    num = (pkg.Numerics(N=N, dt=dt, rho_inf=0.5) if rtol is None else
           pkg.Numerics(N=N, dt=1e-3, rho_inf=0.5, controller="pi", rtol=rtol, atol=rtol))
    sc = pkg.Scene.with_ends("FF", rod=pkg.Rod(A=0.8), fluid=pkg.Fluid(drag="morison"),
                             loads=pkg.Loads(F=spec.F),
                             perturbation=pkg.Perturbation(amplitude=spec.kick, plane="in"),
                             numerics=num, t_end=spec.t_end,
                             outputs=pkg.Outputs(energies=True, end_loads=True, omega3_mid=True))
    sim = pkg.Simulation(sc, state=bs.state, rates=None)
    c0 = time.process_time()
    try:
        sim.advance_to(spec.t_end)
    except pkg.SolverError as err:               # reported in the table, not an abort
        return str(err).split(" with the step")[0], math.nan, sim.n_steps, sim.n_newton, None
    cpu = time.process_time() - c0
    newton = getattr(sim.stepper, "newton_state", None)
    factors = None
    if newton is not None:
        from rodfmu.core.newton import NS_FACTORIZATIONS
        factors = int(newton[NS_FACTORIZATIONS])
    return (flapping_values(sim.results, spec), cpu / sim.t, sim.n_steps, sim.n_newton, factors)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", metavar="REV", required=True,
                    help="git revision whose rodfmu is the old solver")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    folder = Path(tempfile.gettempdir()) / f"rodfmu-wp-baseline-{args.baseline}"
    folder.mkdir(exist_ok=True)                  # kept: REV's numba cache survives a rerun
    name = "rodfmu_rev_" + "".join(ch if ch.isalnum() else "_" for ch in args.baseline)
    if (folder / name).is_dir():
        sys.path.insert(0, str(folder))
        import importlib
        old = importlib.import_module(name)
    else:
        old = baseline_package(args.baseline, folder)
    pkgs = {"old": old, "new": rodfmu}
    for pkg in pkgs.values():                    # compile / load both packages' kernels
        for rtol in (None, 1e-3):
            num = (pkg.Numerics(N=12, dt=0.01) if rtol is None else
                   pkg.Numerics(N=12, dt=0.01, controller="pi", rtol=rtol, atol=rtol))
            sc = pkg.Scene.with_ends("FF", rod=pkg.Rod(A=0.8), numerics=num, t_end=0.05)
            pkg.Simulation(sc, state=base_state("FF", 0.3, rod=rodfmu.Rod(A=0.8), N=12).state,
                           rates=None).run()
    print("reference (this tree): N =", REFERENCE_N, "dt =", FLAPPING.dt_fine, flush=True)
    refs = [run(rodfmu, n, FLAPPING.dt_fine)[0] for n in REFERENCE_N]
    ref = richardson(refs[0], refs[1], REFERENCE_N[1] / REFERENCE_N[0])
    rows = []
    for N, x in [(n, dt) for n, dt in FIXED] + [(n, -rt) for n, rt in ADAPTIVE]:
        dt, rtol = (x, None) if x > 0 else (None, -x)
        row = {"N": N, "dt": dt, "rtol": rtol}
        for key, pkg in pkgs.items():
            values, cost, steps, newton, factors = run(pkg, N, dt, rtol)
            failed = isinstance(values, str)
            row[key] = {"values": {} if failed else values, "failure": values if failed else "",
                        "cpu_per_s": cost, "steps": steps, "newton": newton,
                        "factorizations": factors,
                        "error": {q: math.nan for q in ref} if failed else rel_err(values, ref)}
        o, n = row["old"], row["new"]
        row["old_vs_new"] = ({q: math.nan for q in ref} if o["failure"] or n["failure"] else
                             rel_err(n["values"], o["values"]))
        rows.append(row)
        if o["failure"] or n["failure"]:
            print(f"N={N} rtol={rtol}: old: {o['failure'] or 'ran'}; new: {n['failure'] or 'ran'}",
                  flush=True)
            continue
        print(f"N={N} {'dt=' + format(dt, 'g') if dt else 'PI rtol=' + format(rtol, 'g')}: "
              f"error ω {o['error']['omega']:.2e} -> {n['error']['omega']:.2e}, CPU/s "
              f"{o['cpu_per_s']:.4f} -> {n['cpu_per_s']:.4f} (x{o['cpu_per_s'] / n['cpu_per_s']:.2f})"
              f", |ω_new/ω_old − 1| = {row['old_vs_new']['omega']:.1e}", flush=True)
    lines = ["## Work–precision: the Newton of `%s` (old) against this tree (new)" % args.baseline,
             "", f"Command: `nice .venv/bin/python benchmarks/work_precision_newton.py "
             f"--baseline {args.baseline}`", "",
             "Flapping scene of work_precision.py; error against the space reference "
             f"(Richardson, N = {REFERENCE_N[0]} and {REFERENCE_N[1]}, dt = {FLAPPING.dt_fine:g} s): "
             + ", ".join(f"{q} = {v:.8g}" for q, v in ref.items()) + ". CPU s of this process "
             "per simulated second; old and new run one after the other.", "",
             "| configuration | error ω old | error ω new | error M0_y RMS old | new | "
             "CPU s / sim s old | new | old / new | Newton it./step old | new | "
             "factorizations/step new | \\|new/old − 1\\| ω | M0_y RMS |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        o, n = r["old"], r["new"]
        cfg = f"N = {r['N']}, " + (f"dt = {r['dt']:g} s" if r["dt"] else f"PI rtol = {r['rtol']:g}")
        if o["failure"] or n["failure"]:
            lines.append(f"| {cfg} | old: {o['failure'] or 'ran'}; new: {n['failure'] or 'ran'} |"
                         + " |" * 12)
            continue
        fac = f"{n['factorizations'] / n['steps']:.2f}" if n["factorizations"] is not None else "—"
        lines.append(
            f"| {cfg} | {o['error']['omega']:.2e} | {n['error']['omega']:.2e} | "
            f"{o['error']['M0y_rms']:.2e} | {n['error']['M0y_rms']:.2e} | "
            f"{o['cpu_per_s']:.4f} | {n['cpu_per_s']:.4f} | {o['cpu_per_s'] / n['cpu_per_s']:.2f} | "
            f"{o['newton'] / o['steps']:.2f} | {n['newton'] / n['steps']:.2f} | {fac} | "
            f"{r['old_vs_new']['omega']:.1e} | {r['old_vs_new']['M0y_rms']:.1e} |")
    lines += ["", f"Total wall time of this invocation: {time.perf_counter() - t0:.0f} s."]
    text = "\n".join(lines)
    print("\n" + text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "work_precision_newton.md").write_text(text + "\n")
    (RESULTS / "work_precision_newton.json").write_text(
        json.dumps({"baseline": args.baseline, "reference": ref, "rows": rows}, indent=1,
                   default=float))


if __name__ == "__main__":
    main()
