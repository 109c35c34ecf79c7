"""A co-simulation master: a PI controller modulates the follower force F of RodFMU.

The rod (FF, slack 0.3, Morison drag, in-plane kick) flaps once F is past onset
(about 12.5 N/m at N = 32); its mean kinetic energy grows with F (about 1.4 J per
N/m near F = 20). The controller holds a low-pass filtered E_kin at a set-point by
writing the input F between doStep calls, the way a system model would
drive an actuator. The master saves the FMU state before each step and, should the
rod's Newton solver give up (fmi2Discard), rolls back and retries with half the step.
Writes results/fmu_controller.csv and .png.

    .venv/bin/python examples/fmu_controller.py [--target 18] [--t-end 60]
"""
from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parents[1]
from rodfmu.fmu.build import ensure_fmu  # noqa: E402
DEFAULT_DEST = ROOT / "build" / "RodFMU.fmu"

FMI_DISCARD = 2
F_MIN, F_MAX = 13.0, 30.0      # [N/m]: keep the rod flapping, keep F sane
TAU = 3.0                      # [s] low-pass time constant of the measured E_kin
KP, KI = 0.3, 0.05             # [N/m per J], [N/m per J s]


class PIController:
    """F = F0 + KP e + KI ∫e dt on the filtered kinetic energy, clamped with anti-windup."""

    def __init__(self, target: float, F0: float):
        self.target, self.F0 = target, F0
        self.filtered = None
        self.integral = 0.0

    def update(self, e_kin: float, h: float) -> float:
        self.filtered = e_kin if self.filtered is None else (
            self.filtered + h / TAU * (e_kin - self.filtered))
        error = self.target - self.filtered
        F = self.F0 + KP * error + KI * (self.integral + error * h)
        if F_MIN < F < F_MAX:          # integrate only while not saturated
            self.integral += error * h
        return float(np.clip(F, F_MIN, F_MAX))


class Rod:
    """RodFMU through fmpy's low-level FMU2Slave: set F, step, read outputs, roll back."""

    def __init__(self, fmu: Path, params: dict, unzipped: str):
        md = read_model_description(fmu)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu, unzipdir=unzipped),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="rod")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        # Enumerations (ends, fluid.drag, perturbation.plane) are set by item number, read here
        items = {v.name: {i.name: int(i.value) for i in v.declaredType.items}
                 for v in md.modelVariables if v.type == "Enumeration"}
        for name, value in params.items():
            if name in items:
                self.fmu.setInteger([self.vr[name]], [items[name][value]])
            else:
                setter = {int: self.fmu.setInteger}.get(type(value), self.fmu.setReal)
                setter([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set_force(self, F: float) -> None:
        self.fmu.setReal([self.vr["loads.F"]], [F])

    def get(self, *names) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h: float) -> None:
        """Advance by h; on fmi2Discard roll back and take two half steps (down to h/64)."""
        saved = self.fmu.getFMUstate()
        try:
            self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
            self.t += h
        except FMICallException as err:
            if err.status != FMI_DISCARD or h < 1e-3:
                raise
            self.fmu.setFMUstate(saved)
            print(f"  t = {self.t:.3f} s: step discarded, retrying with h = {h / 2:g} s")
            self.step(h / 2)
            self.step(h / 2)
        finally:
            self.fmu.freeFMUstate(saved)

    def close(self) -> None:
        try:
            self.fmu.terminate()        # refused after a failed step: free the instance anyway
        finally:
            self.fmu.freeInstance()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--target", type=float, default=18.0, help="mean kinetic energy [J]")
    p.add_argument("--F0", type=float, default=14.0, help="initial follower force [N/m]")
    p.add_argument("--t-end", type=float, default=60.0, help="simulated time [s]")
    p.add_argument("--h", type=float, default=0.05, help="communication step [s]")
    p.add_argument("--fmu", type=Path, default=DEFAULT_DEST)
    p.add_argument("--out", type=Path, default=Path("results"))
    args = p.parse_args(argv)

    fmu = ensure_fmu(args.fmu)
    controller = PIController(args.target, args.F0)
    rows = []
    F = args.F0
    # the FMU unzips to about 300 MB (it carries its runtime): into a folder removed after
    with tempfile.TemporaryDirectory(prefix="rodfmu-unzipped-") as unzipped:
        rod = Rod(fmu, {"ends": "FF", "base_state.slack": 0.3, "loads.F": args.F0,
                        "fluid.drag": "morison", "perturbation.amplitude": 0.05,
                        "perturbation.plane": "in", "numerics.N": 32, "numerics.dt": 0.01},
                  unzipped)
        try:
            for _ in range(round(args.t_end / args.h)):
                rod.set_force(F)
                rod.step(args.h)
                e_kin, r_mid_x, w_follower = rod.get("E_kin", "r_mid_x", "W_follower")
                F = controller.update(e_kin, args.h)
                rows.append((rod.t, F, e_kin, controller.filtered, r_mid_x, w_follower))
        finally:
            rod.close()

    table = np.array(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "fmu_controller.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["time", "F", "E_kin", "E_kin_filtered", "r_mid_x", "W_follower"])
        writer.writerows(table.tolist())
    late = table[:, 0] > 0.75 * args.t_end
    print(f"set-point {args.target} J; last quarter: mean filtered E_kin "
          f"{table[late, 3].mean():.2f} J, F {table[late, 1].mean():.2f} "
          f"± {table[late, 1].std():.2f} N/m")

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(table[:, 0], table[:, 1])
    axes[0].set_ylabel("F [N/m]")
    axes[1].plot(table[:, 0], table[:, 2], lw=0.6, label="$E_K$")
    axes[1].plot(table[:, 0], table[:, 3], label=f"filtered ({TAU:g} s)")
    axes[1].axhline(args.target, color="k", ls=":", label="set-point")
    axes[1].set_ylabel("kinetic energy [J]")
    axes[1].legend(fontsize=8)
    axes[2].plot(table[:, 0], table[:, 4])
    axes[2].set_ylabel("$r_{mid,x}$ [m]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle("RodFMU under a PI controller on F (fmpy master)")
    fig.tight_layout()
    fig.savefig(args.out / "fmu_controller.png", dpi=120)
    print(f"wrote {args.out}/fmu_controller.csv and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
