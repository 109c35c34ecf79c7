"""Rotating waves and periodic orbits of the paper's scenes, computed directly (docs/orbits.md).

    python examples/paper/orbits_study.py swirl      # twisted FF swirl: Ω, stability vs N, Ω(F)
    python examples/paper/orbits_study.py cantilever # tip follower (Fig. 8): planar cycle, whirl
    python examples/paper/orbits_study.py flapping   # FF slack 0.3: the planar cycle's branch in F
    python examples/paper/orbits_study.py pinned     # PF ball joint vs hinge: out-of-plane multipliers
    python examples/paper/orbits_study.py diagram    # FF cycles A and B in one figure (from their figures)
    python examples/paper/orbits_study.py exponent --N 16 24 32   # ω(40)/ω(20) on cycle B vs N

Prints markdown tables; figures go to orbits_*.png in -o/--out (default results/; -o docs/img
regenerates the committed ones), branch data to results/.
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
from rodfmu.orbits.periodic import find_periodic_orbit, guess_by_recurrence, guess_from_run
from rodfmu.orbits.rotating import find_rotating_wave, omega_guess
from rodfmu.viz.figdata import figure_data, save_figure

IMG = Path("results")          # the figures' folder: -o/--out of main()
DT = 0.02
PRESTRESS = {0.8: 0.65, 1.0: 0.675}      # A → slack of the twisted base state (docs/paper.md)


def swirl_wave(A, N, F):
    """(step map, rotating wave) of the twisted FF swirl at A (its PRESTRESS slack), N, F."""
    bs = base_state("FF", PRESTRESS[A], rod=Rod(A=A), N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=DT)), state=bs.state)
    # a small 3D kick: from the exact equilibrium the swirl would grow from round-off
    y = bs.state.copy()
    y[:, lay.VEL:lay.VEL + 2] += 1e-3 * np.sin(np.pi * np.arange(N + 1) / N)[:, None]
    settle = 30.0 if A < 1.0 else 200.0        # A = 1.0 sits near its bifurcation: slow start
    xg, om = omega_guess(m, m.pack(y, np.zeros_like(y)), DT, settle)
    return m, find_rotating_wave(m, xg, om, DT)


def is_static(rw):
    """Whether the rotating wave ``rw`` is the twisted equilibrium rather than a swirl: its Ω is
    zero to within Newton's last update (|Ω| dt at most the scaled update)."""
    return abs(rw.Omega) * rw.dt <= rw.history[-1]["update"]


def twist(m, x):
    """The total twist ∫κ3 ds [rad] of the state ``x``: its sign is the handedness of the
    twisted shape, which the sense of the swirl (the sign of Ω) follows."""
    y, _ = m.unpack(x)
    return float(np.trapezoid(y[:, lay.KAP + 2], dx=m.scene.rod.L / m.N))


def swirl(Ns=(12, 16, 24), F=2.0):
    print("| A | slack | N | Ω [rad/s] | twist ∫κ3 ds [rad] | leading exponent [1/s] | stable | "
          "state | Newton | CPU [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    waves = {}
    for A, slack in PRESTRESS.items():
        for N in Ns:
            t0 = time.process_time()
            m, rw = swirl_wave(A, N, F)
            waves[(A, N)] = (m, rw)
            lam = rw.leading
            state = "static" if is_static(rw) else "swirl"
            print(f"| {A} | {slack} | {N} | {rw.Omega:+.6f} | {twist(m, rw.x):+.4f} | "
                  f"{lam.real:.4f} ± {abs(lam.imag):.3f}i | "
                  f"{rw.stable} | {state} | {rw.iterations} | {time.process_time() - t0:.1f} |",
                  flush=True)
    print()
    print("| A | N | F [N/m] | Ω [rad/s] | leading Re λ [1/s] |")
    print("|---|---|---|---|---|")
    curves = {}
    for A in PRESTRESS:
        # the branch of the coarsest N that swirls (a static state is no swirl to follow)
        N = next((N for N in Ns if not is_static(waves[(A, N)][1])), None)
        if N is None:
            print(f"A = {A}: no swirl at N = {Ns}: no branch")
            continue
        m, rw = waves[(A, N)]
        legs = []
        for p_end in (0.5, 4.0):
            m.set("F", F)
            br = wave_branch(m, rw, "F", p_end, ds=0.1, ds_max=0.5, max_points=25)
            legs.append([(pt.p, pt.data["Omega"], pt.data["growth"]) for pt in br.points])
            for ev in br.events:
                print(f"event on the A = {A} branch: {ev['kind']} at F = {ev['p']:.5g} "
                      f"({ev.get('type', '')})")
        # one sequence in arclength order (both legs start at the wave itself), not sorted in
        # F: a branch may turn back in F (A = 1.0 passes Ω = 0 and returns as the other sense)
        pts = legs[0][::-1] + legs[1][1:]
        curves[A] = (N, np.array(pts))
        for p, om, g in pts[::3]:
            print(f"| {A} | {N} | {p:.3f} | {om:+.5f} | {g:.4f} |")
    _plot_swirl(curves, F)


def _plot_swirl(curves, F):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for A, (N, c) in curves.items():
        stable = c[:, 2] < 0
        line, = ax.plot(c[:, 0], np.abs(c[:, 1]), "--", lw=1, label=f"A = {A}, N = {N}")
        ax.plot(c[:, 0], np.where(stable, np.abs(c[:, 1]), np.nan), "-", color=line.get_color())
    ax.set_xlabel("F [N/m]")
    ax.set_ylabel("|Ω| [rad/s]")
    ax.set_title("twisted FF swirl as a rotating wave\nsolid: stable, dashed: unstable",
                 fontsize=10)
    ax.legend()
    fig.tight_layout()
    # the numbers plotted: (F, Ω, leading Re λ) of each branch in arclength order, followed
    # both ways from the wave at F_start
    save_figure(fig, IMG / "orbits_swirl_branch.png",
                {"dt": DT, "F_start": F,
                 "branches": [{"A": A, "N": N, "slack": PRESTRESS[A], "F": c[:, 0],
                               "Omega": c[:, 1], "growth": c[:, 2]}
                              for A, (N, c) in curves.items()]}, dpi=120)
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


def flapping_orbit(N, F0, slack=0.3):
    """(step map, periodic orbit) of the planar FF cycle at slack, F0, from an in-plane kick:
    the first point of :func:`flapping`'s branches."""
    bs = base_state("FF", slack, N=N)
    m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F0),
                         numerics=Numerics(N=N, dt=DT)), state=bs.state)
    y = bs.state.copy()
    y[:, lay.VEL] = 1e-2 * np.sin(np.pi * np.arange(N + 1) / N)
    xg, T = guess_from_run(m, m.pack(y, np.zeros_like(y)), DT, 60.0,
                           lambda x: m.unpack(x)[0][N // 2, lay.VEL])
    return m, find_periodic_orbit(m, xg, T, int(round(T / DT)))


def flapping(Ns=(16, 24), F0=12.0, F_low=2.0, F_high=40.0, slack=0.3, max_points=40,
             tag=""):
    """The planar flapping cycle of FF slack 0.3 followed in F both ways from F0."""
    branches = {}
    for N in Ns:
        t0 = time.process_time()
        m, po = flapping_orbit(N, F0, slack)
        rows = []
        for p_end in (F_low, F_high):
            m.set("F", F0)
            br = orbit_branch(m, po, "F", p_end, ds=0.05, ds_max=0.4, max_points=max_points)
            rows += [(pt.p, pt.data["T"], pt.data["amplitude"], abs(pt.data["in_plane"]),
                      abs(pt.data["out_of_plane"])) for pt in br.points]
            print(f"N = {N}, towards F = {p_end}: {len(br.points)} points, stopped: {br.stopped}")
            for ev in br.events:
                print(f"  event {ev['kind']} at F = {ev['p']:.6g} N/m ({ev.get('type', '')}), "
                      f"T = {ev['data']['T']:.6f} s")
        rows = np.array(sorted(set(rows)))
        branches[N] = rows
        print(f"N = {N}: CPU {time.process_time() - t0:.0f} s")
        print("| F [N/m] | T [s] | ω [rad/s] | max speed [m/s] | in-plane |μ| | out-of-plane |μ| |")
        print("|---|---|---|---|---|---|")
        for F, T, a, mi, mo in rows[::2]:
            print(f"| {F:.4g} | {T:.6f} | {2 * np.pi / T:.5f} | {a:.4f} | {mi:.4f} | {mo:.4f} |")
        high = rows[:, 0] >= 20.0
        if high.sum() >= 3:
            k = np.polyfit(np.log(rows[high, 0]), np.log(2 * np.pi / rows[high, 1]), 1)[0]
            print(f"N = {N}: ω ∝ F^{k:.4f} over F = {rows[high, 0].min():.3g}…"
                  f"{rows[high, 0].max():.3g} N/m (5/6 = 0.8333)", flush=True)
    _plot_flapping(branches, tag, {"slack": slack, "F0": F0, "F_low": F_low, "F_high": F_high,
                                   "max_points": max_points, "dt": DT})
    out = Path("results")
    out.mkdir(exist_ok=True)
    np.savez(out / f"orbits_flapping{tag}.npz", **{f"N{N}": r for N, r in branches.items()})


BRANCH_COLUMNS = ("F", "T", "amplitude", "in_plane", "out_of_plane")   # rows of flapping()


def _plot_flapping(branches, tag, setup):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.5))
    for N, r in branches.items():
        planar_stable = r[:, 3] < 1.0
        stable3d = planar_stable & (r[:, 4] < 1.0)
        line, = ax.plot(r[:, 0], r[:, 2], "--", lw=1, label=f"N = {N}")
        ax.plot(np.where(planar_stable, r[:, 0], np.nan), r[:, 2], "-", color=line.get_color())
        ax.plot(r[stable3d, 0], r[stable3d, 2], "o", ms=3, color=line.get_color())
        bx.loglog(r[:, 0], 2 * np.pi / r[:, 1], "-", color=line.get_color(), label=f"N = {N}")
    F = np.array([20.0, 40.0])
    bx.loglog(F, 4.0 * (F / 20.0) ** (5 / 6), "k:", label="∝ F^(5/6)")
    ax.set_xlabel("F [N/m]")
    ax.set_ylabel("largest speed on the orbit [m/s]")
    ax.set_title("planar flapping cycle, FF slack 0.3\nsolid: stable in plane, dots: stable in 3D")
    bx.set_xlabel("F [N/m]")
    bx.set_ylabel("ω = 2π/T [rad/s]")
    for a in (ax, bx):
        a.legend(fontsize=8)
    fig.tight_layout()
    # the numbers plotted: every branch's rows (BRANCH_COLUMNS) and how it was made
    save_figure(fig, IMG / f"orbits_flapping_branch{tag}.png",
                {**setup, "tag": tag, "columns": BRANCH_COLUMNS,
                 "branches": [{"N": N, "rows": r} for N, r in branches.items()]}, dpi=120)
    print(f"wrote {IMG / f'orbits_flapping_branch{tag}.png'}")


def pinned(Ns=(16,), F=20.0, slack=0.3):
    """Planar flapping of a rod clamped at s = 0 and held at s = L by a ball joint (PF) or a
    hinge (HF, axis normal to the plane of the base state): which one keeps it planar."""
    from rodfmu.scene import END_CODES
    codes = [c for c in ("PF", "HF") if c in END_CODES]
    print("| ends | N | T [s] | in-plane |μ| | out-of-plane μ (leading) | rotation μ | 3D stable |")
    print("|---|---|---|---|---|---|---|")
    for ends in codes:
        for N in Ns:
            bs = base_state(ends, slack, N=N)
            m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                                 numerics=Numerics(N=N, dt=DT)), state=bs.state)
            y = bs.state.copy()
            plane = lay.VEL if abs(bs.state[:, lay.KAP + 1]).max() > 0 else lay.VEL + 1
            y[:, plane] = 1e-2 * np.sin(np.pi * np.arange(N + 1) / N)
            xg, T = guess_by_recurrence(m, m.pack(y, np.zeros_like(y)), DT, 200.0, 5.0)
            po = find_periodic_orbit(m, xg, T, int(round(T / DT)))
            out = po.out_of_plane[0]
            neutral = "—" if po.neutral is None else f"{po.neutral.real:.10f}"
            print(f"| {ends} | {N} | {po.T:.6f} | {abs(po.in_plane[0]):.5f} | {out:.5f} "
                  f"(|μ| = {abs(out):.5f}) | {neutral} | {po.stable} |", flush=True)


def diagram(N=16, static_fold=13.138, divergence=12.995):
    """Families A and B and the static fold in one bifurcation diagram
    (orbits_flapping_diagram.png), drawn from the numbers the branch figures
    orbits_flapping_branch_A.png and _B.png in the same folder carry."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
    data = {"N": N, "static_fold": static_fold, "divergence": divergence,
            "columns": BRANCH_COLUMNS}
    for tag, color in (("A", "C0"), ("B", "C3")):
        branch = figure_data(IMG / f"orbits_flapping_branch_{tag}.png")
        r = np.asarray(next(b["rows"] for b in branch["branches"] if b["N"] == N))
        r = r[np.argsort(r[:, 0])]
        data[tag] = r
        inplane = r[:, 3] < 1.0
        both = inplane & (r[:, 4] < 1.0)
        for a, y in ((ax, r[:, 2]), (bx, 2 * np.pi / r[:, 1])):
            a.plot(r[:, 0], y, "--", color=color, lw=1)
            a.plot(np.where(inplane, r[:, 0], np.nan), y, "-", color=color, lw=2,
                   label=f"cycle {tag}: solid stable in plane")
            a.plot(r[both, 0], y[both], "o", color=color, ms=3, label=f"cycle {tag}: stable in 3D")
    for a in (ax, bx):
        a.axvline(static_fold, color="k", lw=0.8, ls=":")
        a.axvline(divergence, color="0.5", lw=0.8, ls=":")
        a.set_xlabel("F [N/m]")
    ax.plot([0, static_fold], [0, 0], "k-", lw=2, label="static state (stable in plane)")
    ax.set_ylabel("largest speed on the orbit [m/s]")
    bx.set_ylabel("ω = 2π/T [rad/s]")
    ax.set_title(f"FF slack 0.3, N = {N}: planar cycles; dotted: static fold, divergence",
                 fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, IMG / "orbits_flapping_diagram.png", data, dpi=120)
    print(f"wrote {IMG / 'orbits_flapping_diagram.png'}")


def exponent(Ns=(16, 24, 32), loads=(20.0, 40.0), slack=0.3, dt=DT):
    """The flapping cycle (B) at two loads by shooting, at each N: the exponent of ω ∝ F^k
    between them, k = ln(ω2/ω1)/ln(F2/F1), and its convergence in N."""
    print(f"dt = {dt} s")
    print("| N | F [N/m] | T [s] | ω [rad/s] | in-plane |μ| |")
    print("|---|---|---|---|---|")
    ks = []
    for N in Ns:
        bs = base_state("FF", slack, N=N)
        om = []
        for F in loads:
            m = StepMap(bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                                 numerics=Numerics(N=N, dt=dt)), state=bs.state)
            y = bs.state.copy()
            y[:, lay.VEL] = 1e-2 * np.sin(np.pi * np.arange(N + 1) / N)
            x = m.pack(y, np.zeros_like(y))
            xg, T = guess_by_recurrence(m, x, dt, 60.0, 4.0)
            po = find_periodic_orbit(m, xg, T, int(round(T / dt)))
            om.append(2 * np.pi / po.T)
            print(f"| {N} | {F:g} | {po.T:.6f} | {om[-1]:.5f} | {abs(po.in_plane[0]):.5f} |",
                  flush=True)
        ks.append(np.log(om[1] / om[0]) / np.log(loads[1] / loads[0]))
        print(f"N = {N}: k = {ks[-1]:.4f}", flush=True)
    print("exponents:", ", ".join(f"{k:.4f}" for k in ks), "(5/6 = 0.8333)")


def main():
    global IMG
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("swirl", "cantilever", "flapping", "pinned", "diagram",
                                     "exponent"))
    ap.add_argument("--N", type=int, nargs="+", help="resolutions (flapping, pinned)")
    ap.add_argument("--F0", type=float, help="load of the first orbit [N/m] (flapping)")
    ap.add_argument("--F-low", type=float, help="follow the branch down to this F (flapping)")
    ap.add_argument("--F-high", type=float, help="follow the branch up to this F (flapping)")
    ap.add_argument("--max-points", type=int, help="points per direction (flapping)")
    ap.add_argument("--tag", default="", help="suffix of the figure and data files (flapping)")
    ap.add_argument("--dt", type=float, default=DT, help="time step [s] (exponent)")
    ap.add_argument("-o", "--out", type=Path, default=IMG,
                    help="folder of the figures (default %(default)s; docs/img: the committed ones)")
    args = ap.parse_args()
    IMG = args.out
    if args.what == "flapping":
        opts = {k: v for k, v in (("Ns", args.N), ("F0", args.F0), ("F_low", args.F_low),
                                  ("F_high", args.F_high), ("max_points", args.max_points))
                if v is not None}
        flapping(tag=args.tag, **opts)
    elif args.what == "pinned" and args.N:
        pinned(Ns=tuple(args.N))
    elif args.what == "exponent":
        exponent(Ns=tuple(args.N) if args.N else (16, 24, 32), dt=args.dt)
    elif args.what == "cantilever" and args.N:
        for N in args.N:
            cantilever(N=N)
    else:
        {"swirl": swirl, "cantilever": cantilever, "pinned": pinned, "diagram": diagram}[args.what]()


if __name__ == "__main__":
    main()
