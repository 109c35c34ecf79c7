"""Rotating waves and periodic orbits of the paper's scenes, computed directly (docs/orbits.md).

    python examples/paper/orbits_study.py swirl      # twisted FF swirl: Ω, stability vs N, Ω(F)
    python examples/paper/orbits_study.py cantilever # tip follower (Fig. 8): planar cycle, whirl

Prints markdown tables; figures go to docs/img/orbits_*.png.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Rod, Scene
from rodfmu.base_state import base_state
from rodfmu.core import layout as lay
from rodfmu.orbits import StepMap
from rodfmu.orbits.branches import orbit_branch, wave_branch
from rodfmu.orbits.periodic import find_periodic_orbit, guess_from_run
from rodfmu.orbits.rotating import find_rotating_wave, omega_guess

IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
DT = 0.02
PRESTRESS = {0.8: 0.65, 1.0: 0.675}      # A → slack of the twisted base state (docs/paper.md)


def swirl(Ns=(12, 16, 24), F=2.0):
    print("| A | slack | N | Ω [rad/s] | leading exponent [1/s] | stable | Newton | CPU [s] |")
    print("|---|---|---|---|---|---|---|---|")
    waves = {}
    for A, slack in PRESTRESS.items():
        for N in Ns:
            t0 = time.process_time()
            bs = base_state("FF", slack, rod=Rod(A=A), N=N)
            m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                                 numerics=Numerics(N=N, dt=DT)), state=bs.state)
            settle = 30.0 if A < 1.0 else 200.0        # A = 1.0 sits near its bifurcation: slow start
            xg, om = omega_guess(m, m.pack(bs.state, np.zeros_like(bs.state)), DT, settle)
            rw = find_rotating_wave(m, xg, om, DT)
            waves[(A, N)] = (m, rw)
            lam = rw.leading
            print(f"| {A} | {slack} | {N} | {rw.Omega:+.6f} | {lam.real:.4f} ± {abs(lam.imag):.3f}i | "
                  f"{rw.stable} | {rw.iterations} | {time.process_time() - t0:.1f} |", flush=True)
    print()
    print("| A | N | F [N/m] | Ω [rad/s] | leading Re λ [1/s] |")
    print("|---|---|---|---|---|")
    curves = {}
    for A in PRESTRESS:
        m, rw = waves[(A, Ns[0])]
        pts = []
        for p_end in (0.5, 4.0):
            m.set("F", F)
            br = wave_branch(m, rw, "F", p_end, ds=0.1, ds_max=0.5, max_points=25)
            pts += [(pt.p, pt.data["Omega"], pt.data["growth"]) for pt in br.points]
            for ev in br.events:
                print(f"event on the A = {A} branch: {ev['kind']} at F = {ev['p']:.5g} "
                      f"({ev.get('type', '')})")
        pts.sort()
        curves[A] = np.array(pts)
        for p, om, g in pts[::3]:
            print(f"| {A} | {Ns[0]} | {p:.3f} | {om:+.5f} | {g:.4f} |")
    _plot_swirl(curves, Ns[0])


def _plot_swirl(curves, N):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for A, c in curves.items():
        stable = c[:, 2] < 0
        ax.plot(c[stable, 0], np.abs(c[stable, 1]), "-", label=f"A = {A} (stable)")
        if (~stable).any():
            ax.plot(c[~stable, 0], np.abs(c[~stable, 1]), "--", label=f"A = {A} (unstable)")
    ax.set_xlabel("F [N/m]")
    ax.set_ylabel("|Ω| [rad/s]")
    ax.set_title(f"twisted FF swirl as a rotating wave, N = {N}")
    ax.legend()
    fig.tight_layout()
    IMG.mkdir(parents=True, exist_ok=True)
    fig.savefig(IMG / "orbits_swirl_branch.png", dpi=120)
    print(f"wrote {IMG / 'orbits_swirl_branch.png'}")


def cantilever(N=12, P_scaled=25.0):
    """CF rod, tip follower P = P_scaled EI/L² (Beck's load is 20.05), Morison drag."""
    rod = Rod()
    P = P_scaled * rod.EI / rod.L ** 2
    scene = Scene.with_ends("CF", rod=rod, fluid=Fluid(drag="morison"), loads=Loads(P_tip=P),
                            numerics=Numerics(N=N, dt=DT))
    m = StepMap(scene)
    s_nodes = np.arange(N + 1) / N
    print(f"cantilever N = {N}, P = {P_scaled} EI/L² = {P:.4g} N, dt = {DT} s")
    # planar: an in-plane kick
    y = np.zeros((N + 1, 12))
    y[:, lay.VEL] = 1e-2 * s_nodes ** 2
    t0 = time.process_time()
    xg, T = guess_from_run(m, m.pack(y, np.zeros_like(y)), DT, 60.0,
                           lambda x: m.unpack(x)[0][N, lay.VEL])
    po = find_periodic_orbit(m, xg, T, int(round(T / DT)))
    print(f"planar cycle: T = {po.T:.6f} s (ω = {2 * np.pi / po.T:.5f} rad/s), in-plane |μ| = "
          f"{abs(po.in_plane[0]):.5f}, out-of-plane μ = {po.out_of_plane[0]:.5f} "
          f"(|μ| = {abs(po.out_of_plane[0]):.5f}), CPU {time.process_time() - t0:.1f} s")
    # whirl: a 3D kick
    y[:, lay.VEL + 1] = 1e-2 * s_nodes ** 2
    y[:, lay.VEL] = 0.0
    x3 = m.pack(y, np.zeros_like(y))
    x3[m.ny + lay.VEL::12] = 0.0
    y3, _ = m.unpack(x3)
    y3[:, lay.VEL] = 1e-2 * s_nodes ** 2
    t0 = time.process_time()
    try:
        xg, om = omega_guess(m, x3, DT, 120.0)
        rw = find_rotating_wave(m, xg, om, DT)
        print(f"whirl: Ω = {rw.Omega:+.6f} rad/s, leading exponent {rw.leading:.4f} 1/s, "
              f"stable {rw.stable}, CPU {time.process_time() - t0:.1f} s")
    except Exception as err:                       # noqa: BLE001 — report, the planar part stands
        print(f"whirl: not found from the 3D kick ({err})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("swirl", "cantilever"))
    args = ap.parse_args()
    {"swirl": swirl, "cantilever": cantilever}[args.what]()


if __name__ == "__main__":
    main()
