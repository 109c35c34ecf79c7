"""Hard cases: the long refinement ladders of :mod:`rodfmu.scenes.hard_cases`, as the tables
of ``docs/hard_cases.md``.

The scenes, the ladders and the measurements are in :mod:`rodfmu.scenes.hard_cases` (the
tests run its short ladders, ``tests/test_hard_cases.py``); this script runs them and
writes the tables. Run from the repository root::

    .venv/bin/python benchmarks/hard_cases.py --write         # long ladders -> docs (≈ 16 min)
    .venv/bin/python benchmarks/hard_cases.py --short         # the ladders the tests run
    .venv/bin/python benchmarks/hard_cases.py --case beck-2x  # one case (repeatable)
    .venv/bin/python benchmarks/hard_cases.py --short --case rho1-strong-torsion --scheme generalized-alpha
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Scene, Simulation, SolverError
from rodfmu.scenes.hard_cases import (BY_ID, CASES, ROD, SWIRL_FLIPS_LONG, SWIRL_FLIPS_SHORT, Case,
                                      Diverged, differences, flips, observed_orders, run_level,
                                      swirl_flip_run, with_scheme)

HERE = Path(__file__).resolve().parent
REPORT = HERE.parent / "docs" / "hard_cases.md"


# --- report ------------------------------------------------------------------------------------
def _fmt(x):
    x = np.atleast_1d(x)
    return ", ".join(f"{v:.6g}" for v in x) if x.size > 1 else f"{x[0]:.7g}"


def ladder_table(case: Case, runs: list) -> list:
    lines = [f"| N | dt [s] | steps | Newton | rejections | wall [s] | E_balance [J] | "
             f"relative | support error [m] | L_ee error [m] | {case.key_label} |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r.N} | {r.dt:g} | {r.n_steps} | {r.n_newton} | {r.n_rejected} | "
                     f"{r.wall:.1f} | {r.balance:.3g} | {r.relative_balance:.2g} | "
                     f"{r.support_error:.3g} | {r.lee_error:.3g} | {_fmt(r.key)} |")
    d = differences([r.key for r in runs])
    if d.size:
        lines.append("")
        lines.append("differences of the key output between levels: "
                     + ", ".join(f"{x:.3g}" for x in d)
                     + ("; observed orders: " + ", ".join(f"{p:.2f}" for p in observed_orders(d))
                        if d.size > 1 else ""))
    return lines


def describe(levels) -> str:
    """'dt (N = 16)' or 'N and dt' for a ladder."""
    ns = {N for N, _ in levels}
    return f"dt (N = {ns.pop()})" if len(ns) == 1 else "N and dt"


def report_ladder(case: Case, levels, t_end) -> list:
    lines = [f"t_end = {t_end:g} s; refined: {describe(levels)}; key output: {case.key_label} "
             f"(claim: {case.claim}).", ""]
    runs, failed = [], []
    for N, dt in levels:
        try:
            runs.append(run_level(case, N, dt, t_end))
        except (SolverError, Diverged) as err:
            failed.append((N, dt, err))
        print(f"  {case.id}: N={N} dt={dt} done", file=sys.stderr, flush=True)
    lines += ladder_table(case, runs)
    for N, dt, err in failed:
        lines += ["", f"N = {N}, dt = {dt:g}: **failed** — {type(err).__name__}: {err}"]
    if case.balance_after > 0.0 and runs:
        lines += ["", f"E_balance above is counted from t = {case.balance_after:g} s; over the "
                  "whole run: " + ", ".join(f"{r.extra['balance_total']:.3g}" for r in runs)
                  + " J; its largest value: "
                  + ", ".join(f"{r.extra['balance_max']:.3g}" for r in runs) + " J."]
    if case.torsion_steps and runs:
        ratios = ["dt = " + f"{r.dt:g}: " + ", ".join(
            f"{x:.3g}" for x in r.extra["torsion_steps"][1:] / r.extra["torsion_steps"][0])
            for r in runs]
        lines += ["", f"torsional energy after k steps / initial, k = 1…{case.torsion_steps}: "
                  + "; ".join(ratios)]
    return lines + [""]


def report_case(case: Case, long: bool) -> list:
    lines = [f"### `{case.id}`: {case.title}", ""]
    if long:
        for levels in case.long:
            lines += report_ladder(case, levels, case.t_long)
    else:
        lines += report_ladder(case, case.short, case.t_short)
    return lines


def report_flips(long: bool) -> list:
    lines = ["### Swirl reversals (flips) of `ff-swirl-flips`", "",
             "| N | dt [s] | t_end [s] | steps | Newton | rejections | wall [s] | flip times [s] | "
             "swirl ω1 [rad/s] | geometric ω1 [rad/s] | E_balance [J] | support error [m] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for N, dt, t_end in (SWIRL_FLIPS_LONG if long else (SWIRL_FLIPS_SHORT,)):
        r = swirl_flip_run(N, dt, t_end)
        f = flips(r.results)
        shown = ", ".join(f"{x:.0f}" for x in f.flip_times[:4])
        if f.n_flips > 4:
            shown += f", … ({f.n_flips} in all)"
        lines.append(f"| {N} | {dt:g} | {t_end:g} | {r.n_steps} | {r.n_newton} | {r.n_rejected} | "
                     f"{r.wall:.0f} | {shown or 'none'} | "
                     f"{f.omega1:.4g} | {f.omega1_geometric:.4g} | {r.balance:.3g} | "
                     f"{r.support_error:.3g} |")
        print(f"  flips: N={N} dt={dt} done", file=sys.stderr, flush=True)
    return lines + [""]


BEGIN, END = "<!-- tables: begin -->", "<!-- tables: end -->"


def write_tables(text: str, path: Path = REPORT) -> None:
    """Replace the measured tables between BEGIN and END in ``path`` (the prose stays)."""
    doc = path.read_text() if path.exists() else f"{BEGIN}\n{END}\n"
    head, rest = doc.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def warm_up() -> None:
    """Compile the numba kernels (or load them from the cache) before anything is timed."""
    scene = Scene.with_ends("CF", rod=ROD, fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                            numerics=Numerics(N=4, dt=0.01))
    sim = Simulation(scene)
    sim.step()
    sim.outputs()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--short", action="store_true", help="the test ladders only")
    ap.add_argument("--case", action="append", help="case id (repeatable); default: all")
    ap.add_argument("--write", action="store_true",
                    help=f"put the tables into {REPORT.relative_to(REPORT.parents[1])}")
    ap.add_argument("--scheme", choices=("generalized-alpha", "midpoint"),
                    help="run the chosen cases with this numerics.scheme (rho1-strong-torsion "
                         "with generalized-alpha: the divergence the midpoint scheme removes)")
    args = ap.parse_args(argv)
    chosen = [BY_ID[c] for c in args.case] if args.case else CASES
    if args.scheme:
        chosen = [with_scheme(c, args.scheme) for c in chosen]
    long = not args.short
    command = ("benchmarks/hard_cases.py" + (" --short" if args.short else "")
               + "".join(f" --case {c.id}" for c in chosen if args.case)
               + (f" --scheme {args.scheme}" if args.scheme else ""))
    lines = [f"Measured by `.venv/bin/python {command}` on {platform.machine()}, Python "
             f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}; wall times are of a "
             "shared 2-core machine.", ""]
    print(lines[0], flush=True)
    warm_up()
    for case in chosen:
        part = report_case(case, long)
        print("\n".join(part), flush=True)
        lines += part
    if not args.case or "ff-swirl-flips" in args.case:
        part = report_flips(long)
        print("\n".join(part), flush=True)
        lines += part
    if args.write:
        write_tables("\n".join(lines))
        print(f"wrote the tables into {REPORT}", file=sys.stderr)


if __name__ == "__main__":
    main()
