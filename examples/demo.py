"""The default scene: a pre-stressed clamped–clamped rod driven by a follower force, flapping in water.

Builds (or loads from the cache) the FF base state at slack 0.3, applies a
follower force density F with Morison drag and a small in-plane kick, runs it
with the Python API, prints a table and writes results/demo.h5 and
results/demo.png. `make demo` runs this after building and simulating the FMU.

    .venv/bin/python examples/demo.py [--F 25] [--t-end 30] [--N 32]
"""
import argparse
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation
from rodfmu.analysis import dominant_frequency
from rodfmu.base_state import base_state


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--F", type=float, default=25.0, help="follower force density [N/m]")
    p.add_argument("--slack", type=float, default=0.3)
    p.add_argument("--t-end", type=float, default=30.0, help="simulated time [s]")
    p.add_argument("--N", type=int, default=32)
    p.add_argument("--dt", type=float, default=0.01)
    args = p.parse_args()

    bs = base_state("FF", args.slack, N=args.N)
    print(f"base state FF slack {args.slack}: {bs.branch}, f3(0) = {bs.end_loads['F0'][2]:.3f} N, "
          f"static residual {bs.residual:.1e}")
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=args.F),
                     numerics=Numerics(N=args.N, dt=args.dt),
                     perturbation=Perturbation(amplitude=0.05, plane="in", duration=0.5),
                     outputs=Outputs(every=1), t_end=args.t_end)
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    r = sim.run(progress=True)
    out = Path("results")
    out.mkdir(exist_ok=True)
    sim.save(out / "demo.h5")

    rows = np.searchsorted(r["t"], np.linspace(0.0, r["t"][-1], 13))   # 13 samples, not in step
    rows = np.minimum(rows, len(r["t"]) - 1)                           # with the flapping period
    print(f"\n{'t [s]':>7} {'r_mid_x [m]':>12} {'E_strain [J]':>13} {'E_kin [J]':>10} "
          f"{'W_F [J]':>9} {'W_drag [J]':>11} {'balance [J]':>12}")
    for i in rows:
        print(f"{r['t'][i]:7.2f} {r['r_mid'][i, 0]:12.4f} {r['E_strain'][i]:13.4f} "
              f"{r['E_kin'][i]:10.4f} {r['W_follower'][i]:9.3f} {r['W_drag'][i]:11.3f} "
              f"{r['E_balance'][i]:12.2e}")
    try:
        est = dominant_frequency(r["t"], r["r_mid"][:, 0])
        print(f"\nflapping: ω = {est.omega:.4f} rad/s (period {est.period:.4f} s), amplitude "
              f"{est.amplitude:.3f} m, FFT check {est.omega_fft:.4f} rad/s")
    except ValueError as err:
        print(f"\nno flapping frequency: {err}")
    print(f"steps {sim.n_steps}, Newton iterations {sim.n_newton} "
          f"({sim.n_newton / max(1, sim.n_steps):.2f}/step), step cuts {sim.n_rejected}")

    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(r["t"], r["r_mid"][:, 0], label="$r_{mid,1}$")
    axes[0].plot(r["t"], r["r_mid"][:, 2], label="$r_{mid,3}$")
    axes[0].set_ylabel("mid-span position [m]")
    axes[0].legend()
    axes[1].plot(r["t"], r["E_strain"] - r["E_strain"][0], label="$E_S - E_0$")
    axes[1].plot(r["t"], r["E_kin"], label="$E_K$")
    axes[1].plot(r["t"], r["W_follower"], label="$W_F$")
    axes[1].plot(r["t"], -r["W_drag"], label="$-W_{drag}$")
    axes[1].set_ylabel("energy [J]")
    axes[1].legend()
    axes[2].plot(r["t"], r["M0"][:, 1], label="$M_{0,2}$")
    axes[2].plot(r["t"], r["F0"][:, 2], label="$F_{0,3}$")
    axes[2].set_ylabel("loads on the s = 0 clamp")
    axes[2].set_xlabel("t [s]")
    axes[2].legend()
    fig.suptitle(f"FF rod, slack {args.slack}, F = {args.F} N/m, Morison drag")
    fig.tight_layout()
    fig.savefig(out / "demo.png", dpi=120)
    print("wrote results/demo.h5 and results/demo.png")


if __name__ == "__main__":
    main()
