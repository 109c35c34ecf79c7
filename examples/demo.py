"""The default scene: a pre-stressed clamped–clamped rod driven by a follower force, flapping in water.

Builds (or loads from the cache) the FF base state at slack 0.3 (the rod buckled by pushing
its ends 30 % closer), switches on a follower force density F with Morison drag and a small
in-plane kick, runs it with the Python API, prints a table and writes demo.h5 and demo.png
into -o (default results/ in the current folder).

    .venv/bin/python examples/demo.py [--F 25] [--t-end 30] [--N 32] [-o results]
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


def parse():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--F", type=float, default=25.0, help="follower force density [N/m]")
    p.add_argument("--slack", type=float, default=0.3, help="1 - L_ee/L of the base state [1]")
    p.add_argument("--t-end", type=float, default=30.0, help="simulated time [s]")
    p.add_argument("--N", type=int, default=32, help="cells")
    p.add_argument("--dt", type=float, default=0.01, help="time step [s]")
    p.add_argument("-o", "--out", type=Path, default=Path("results"),
                   help="folder of demo.h5 and demo.png (default %(default)s)")
    return p.parse_args()


def simulate(args):
    """(results, simulation) of the flapping run; says what it does as it goes."""
    print(f"1/3 base state: FF rod buckled to slack {args.slack} (cached after the first time)")
    bs = base_state("FF", args.slack, N=args.N)
    print(f"    {bs.branch}, end load f3(0) = {bs.end_loads['F0'][2]:.3f} N, "
          f"static residual {bs.residual:.1e}")
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=args.F),
                     numerics=Numerics(N=args.N, dt=args.dt),
                     perturbation=Perturbation(amplitude=0.05, plane="in", duration=0.5),
                     outputs=Outputs(every=1, shape=True), t_end=args.t_end)
    print(f"2/3 flapping: F = {args.F} N/m switched on at t = 0, Morison drag, in-plane kick; "
          f"{args.t_end} s of simulated time")
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    return sim.run(progress=True), sim


def table(r, sim):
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
        period = est.period
    except ValueError as err:
        print(f"\nno flapping frequency: {err}")
        period = None
    print(f"steps {sim.n_steps}, Newton iterations {sim.n_newton} "
          f"({sim.n_newton / max(1, sim.n_steps):.2f}/step), step cuts {sim.n_rejected}")
    return period


def plot(r, args, period, path):
    """Shapes over one period, mid-span motion, energies and the clamp's loads, with units."""
    t = r["t"]
    fig = plt.figure(figsize=(10, 8))
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.6))
    shapes = fig.add_subplot(grid[:, 0])
    span = period if period else min(t[-1], 2.0)
    late = np.searchsorted(t, np.linspace(max(t[0], t[-1] - span), t[-1], 9))
    for k, i in enumerate(np.minimum(late, len(t) - 1)):
        c = r["centerline"][i]
        shapes.plot(c[:, 0], c[:, 2], color=plt.cm.viridis(k / 8), lw=1.5)
    shapes.set_aspect("equal")
    shapes.set_xlabel("x (e1) [m]")
    shapes.set_ylabel("z (e3, end-to-end axis) [m]")
    shapes.set_title(f"rod shape over the last {span:.2f} s\n(dark → light in time)", fontsize=9)

    ax = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    ax[0].plot(t, r["r_mid"][:, 0], label="$x_{mid}$ (across the axis)")
    ax[0].plot(t, r["r_mid"][:, 2], label="$z_{mid}$ (along the axis)")
    ax[0].set_ylabel("mid-span position [m]")
    ax[1].plot(t, r["E_strain"] - r["E_strain"][0], label="strain energy $E_S - E_S(0)$")
    ax[1].plot(t, r["E_kin"], label="kinetic energy $E_K$")
    ax[1].plot(t, r["W_follower"] + r["W_drag"], "k:", lw=1,
               label="net work $W_F + W_{drag}$ (= sum of the two above)")
    ax[1].set_ylabel("energy [J]")
    ax[2].plot(t, r["M0"][:, 1], label="clamp moment $M_{0,2}$ [N m]")
    ax[2].plot(t, r["F0"][:, 2], label="clamp force $F_{0,3}$ [N]")
    ax[2].set_ylabel("loads at s = 0 [N m], [N]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.legend(fontsize=7, loc="upper right")
        a.grid(alpha=0.3)
    fig.suptitle(f"FF rod, slack {args.slack}, follower force F = {args.F} N/m, in water "
                 f"(Morison drag), N = {args.N}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    args = parse()
    r, sim = simulate(args)
    args.out.mkdir(parents=True, exist_ok=True)
    sim.save(args.out / "demo.h5")
    period = table(r, sim)
    print("3/3 plot")
    plot(r, args, period, args.out / "demo.png")
    print(f"wrote {args.out / 'demo.h5'} and {args.out / 'demo.png'}")


if __name__ == "__main__":
    main()
