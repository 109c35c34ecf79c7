"""The flapping FF scene through the FMU: build RodFMU.fmu if needed, simulate it with fmpy.

The scene of examples/demo.py (FF base state at slack 0.3, follower force F = 25 N/m,
Morison drag in water, a 0.5 s kick), driven through the FMI 2.0 co-simulation
interface. With the default in-plane kick the rod flaps in its plane (the mid-span swings
to and fro, strain and kinetic energy trade every half period); ``--plane out`` turns the
motion three-dimensional (a whirl: the mid-span circles, ω3 moves, the energies settle).
Writes results/fmu_flapping.csv, .h5 and .png (ω3_mid, energies, end moments).

``--swirl``: the paper's Fig. 8 cantilever instead (bc = CF, tip follower force
P_tip = 22.8 N, 2.5× Beck's load), started by a turning kick (perturbation_angle = π/4,
perturbation_lag = 0.5 s: a push along a1, then one along a2), so that it swirls about its
axis; writes results/fmu_swirl.* with the mid-span's path seen along the axis.

    .venv/bin/python examples/fmu_flapping.py [--F 25] [--t-end 20] [--plane out|in] [--swirl]
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from fmpy import read_model_description, simulate_fmu

ROOT = Path(__file__).resolve().parents[1]
from rodfmu.fmu.build import ensure_fmu  # noqa: E402
DEFAULT_DEST = ROOT / "build" / "RodFMU.fmu"

from rodfmu.io import atomic_h5  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--F", type=float, default=25.0, help="follower force density [N/m]")
    p.add_argument("--slack", type=float, default=0.3, help="pre-stress 1 - L_ee/L")
    p.add_argument("--plane", choices=("in", "out"), default="in",
                   help="kick plane (default: in, the planar flapping)")
    p.add_argument("--t-end", type=float, default=20.0, help="simulated time [s]")
    p.add_argument("--interval", type=float, default=0.05, help="communication step [s]")
    p.add_argument("--N", type=int, default=32)
    p.add_argument("--dt", type=float, default=0.01, help="internal step [s]")
    p.add_argument("--swirl", action="store_true",
                   help="Beck's column swirling after a turning kick (paper Fig. 8)")
    p.add_argument("--fmu", type=Path, default=DEFAULT_DEST)
    p.add_argument("--out", type=Path, default=Path("results"))
    return p.parse_args(argv)


def enumerated(md, values: dict) -> dict:
    """``values`` with Enumeration item names ("FF") replaced by their numbers (1), which is
    what fmi2SetInteger and fmpy's start_values take; read from the model description."""
    items = {v.name: {i.name: int(i.value) for i in v.declaredType.items}
             for v in md.modelVariables if v.type == "Enumeration"}
    return {k: items[k][v] if k in items and isinstance(v, str) else v for k, v in values.items()}


def simulate(args) -> tuple[np.ndarray, dict]:
    """fmpy run of the scene; returns the result table and the parameters used."""
    params = {"ends": "FF", "base_state.slack": args.slack, "loads.F": args.F,
              "fluid.drag": "morison", "perturbation.amplitude": 0.05,
              "perturbation.plane": args.plane, "perturbation.duration": 0.5,
              "numerics.N": args.N, "numerics.dt": args.dt}
    if args.swirl:
        params |= {"ends": "CF", "base_state.slack": 0.0, "loads.F": 0.0, "loads.P_tip": 22.8,
                   "perturbation.plane": "in", "perturbation.angle": math.pi / 4,
                   "perturbation.lag": 0.5}
    md = read_model_description(args.fmu)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    result = simulate_fmu(args.fmu, start_values=enumerated(md, params), stop_time=args.t_end,
                          output_interval=args.interval, output=outputs)
    if result["time"][-1] < args.t_end - 1e-9:
        raise RuntimeError(f"the FMU stopped at t = {result['time'][-1]:.3f} s (Newton "
                           "failure: rerun with a smaller --dt or a larger --N)")
    return result, params


def save(result, params, folder: Path, name: str = "fmu_flapping") -> None:
    """CSV (one column per output) and HDF5 (one dataset per output, parameters as JSON)."""
    folder.mkdir(parents=True, exist_ok=True)
    names = result.dtype.names
    with open(folder / f"{name}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        writer.writerows(result.tolist())
    with atomic_h5(folder / f"{name}.h5") as fh:
        for name in names:
            fh.create_dataset(name, data=result[name])
        fh.attrs["parameters"] = json.dumps(params)
        fh.attrs["source"] = "RodFMU.fmu via fmpy.simulate_fmu"


def plot(result, params, path: Path) -> None:
    t = result["time"]
    if params["ends"] == "CF":        # the swirl: the mid-span seen along the axis, and ω3
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
        axes[0].plot(result["r_mid_x"], result["r_mid_y"], lw=0.8)
        axes[0].set_aspect("equal")
        axes[0].set_xlabel("r_mid_x [m]")
        axes[0].set_ylabel("r_mid_y [m]")
        axes[1].plot(t, result["omega3_mid"])
        axes[1].set_xlabel("t [s]")
        axes[1].set_ylabel(r"$\omega_3(L/2)$ [rad/s]")
        fig.suptitle(f"RodFMU via fmpy: cantilever, P_tip = {params['loads.P_tip']} N, "
                     "turning kick")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(t, result["omega3_mid"])
    axes[0].set_ylabel(r"$\omega_3(L/2)$ [rad/s]")
    e0 = result["E_strain"][0] + result["E_kin"][0]
    net = result["W_follower"] + result["W_drag"] + result["W_applied"]
    axes[1].plot(t, result["E_strain"] - result["E_strain"][0], label="$E_S - E_{S,0}$")
    axes[1].plot(t, result["E_kin"], label="$E_K$")
    axes[1].plot(t, net, "--", label="$W_F + W_{drag} + W_{kick}$")
    axes[1].plot(t, result["E_strain"] + result["E_kin"] - e0 - net, "k:",
                 label="balance (should be ~0)")
    axes[1].set_ylabel("energy [J]")
    axes[1].legend(fontsize=8, ncol=3)
    for name in ("M0_x", "M0_y", "M0_z", "ML_y"):
        axes[2].plot(t, result[name], label=name)
    axes[2].set_ylabel("end moments [N m]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8, ncol=4)
    kick = "in-plane" if params["perturbation.plane"] == "in" else "out-of-plane"
    fig.suptitle(f"RodFMU via fmpy: FF, slack {params['base_state.slack']}, "
                 f"F = {params['loads.F']} N/m, {kick} kick")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    fmu = ensure_fmu(args.fmu)
    scene = ("Beck's column swirling after a turning kick" if args.swirl else
             f"FF rod at slack {args.slack}, F = {args.F} N/m, {args.plane}-plane kick")
    print(f"FMU: {fmu}\nsimulating {args.t_end:g} s of the {scene} through fmpy "
          f"(N = {args.N}, dt = {args.dt} s) ...",
          flush=True)
    start = time.perf_counter()
    result, params = simulate(args)
    wall = time.perf_counter() - start
    name = "fmu_swirl" if args.swirl else "fmu_flapping"
    save(result, params, args.out, name)
    plot(result, params, args.out / f"{name}.png")
    print(f"{'t [s]':>7} {'omega3_mid':>11} {'r_mid_x':>9} {'r_mid_y':>9} {'E_strain':>9} "
          f"{'E_kin':>8} {'M0_y':>8}")
    for i in np.linspace(0, len(result) - 1, 9).astype(int):
        row = result[i]
        print(f"{row['time']:7.2f} {row['omega3_mid']:11.4f} {row['r_mid_x']:9.4f} "
              f"{row['r_mid_y']:9.4f} {row['E_strain']:9.4f} {row['E_kin']:8.4f} "
              f"{row['M0_y']:8.3f}")
    steps = int(result["newton_iterations"][-1])
    print(f"{len(result) - 1} communication steps in {wall:.1f} s (init included); "
          f"Newton iterations {steps}, step cuts {int(result['step_rejections'][-1])}")
    if args.swirl:
        late = result["time"] > 0.5 * args.t_end
        azimuth = np.unwrap(np.arctan2(result["r_mid_y"][late], result["r_mid_x"][late]))
        rate = np.polyfit(result["time"][late], azimuth, 1)[0]
        print(f"second half: the mid-span turns about the axis at {rate:+.3f} rad/s, "
              f"{np.hypot(result['r_mid_x'][late], result['r_mid_y'][late]).min():.3f} m from "
              "it at least")
    print(f"wrote {args.out}/{name}.csv, .h5 and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
