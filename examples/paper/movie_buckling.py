"""Movie: quasi-static buckling of a clamped-clamped (or clamped-pinned) rod (the paper's ESM Movies 1-2).

As the paper makes its base states (and as rodfmu.base_state does, stage 1): the rod starts
straight but for a tiny first Euler mode (10⁻³ rad, in the e1-e3 plane; ``--seed-out`` adds one
out of it), and the clamp at s = 0 is driven along +e3 with the speed profile
v(t) = v_max sin²(πt/τ) over τ = ``--periods`` · √(mL⁴/EI) (default 8: 42.6 s), so that the ends
close in by ``slack · L``; a light linear drag (c = 2 m/√(mL⁴/EI)) keeps the motion
quasi-static. Then the clamp stops and the rod settles for 15 s. Coloured by the curvature;
below: the load on the fixed support, F0_z = −P, and the bending (or twisting) energy.

FF to slack 0.3 (the default): after a start-up transient of the seed (a bent shape with f = 0 is
not an equilibrium: P overshoots to ≈ 40 N for half a second), P sits at the Euler load
4π² EI/L² = 18.0 N, then rises along the post-buckling branch (21.66 N at slack 0.3, N = 24).

FF to slack 0.7 with an out-of-plane seed (``--slack 0.7 --seed-out 1e-3 --periods 16``): the
planar shape outlives the secondary bifurcation (slack 0.595) because the out-of-plane mode grows
slowly near it, and at slack ≈ 0.68 the rod snaps into the bent-and-twisted state (E_T from 0 to
21.8 J) while P drops from 28.8 to 18.0 N (the drop of Fig. 1(iv)).

    .venv/bin/python examples/paper/movie_buckling.py                  # FF, slack 0.3, N = 24
    .venv/bin/python examples/paper/movie_buckling.py --slack 0.7 --seed-out 1e-3 --periods 16
    .venv/bin/python examples/paper/movie_buckling.py --ends PF --slack 0.5
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import movie_common as mc  # noqa: E402
from common import ROD, Fluid, Numerics, Outputs, Scene, Simulation  # noqa: E402

from rodfmu import End  # noqa: E402

SEED = 1e-3                       # [rad] amplitude of the first Euler mode θ = a sin(2πs/L)
PERIODS = 8.0                     # compression time in bending time scales
SETTLE = 15.0                     # [s] after the clamp stops
SPEED = 4.0                       # simulated seconds per second of movie
EULER = {"FF": 4.0 * math.pi ** 2, "PF": 20.19}   # buckling loads [EI/L²]


def main(argv=None):
    T = ROD.time_scale
    args = mc.parse(__doc__, argv, dt=round(T / 100.0, 4), extra=[
        ("--slack", dict(type=float, default=0.3, help="1 - L_ee/L at the end (default 0.3)")),
        ("--ends", dict(choices=("FF", "PF"), default="FF", help="clamped-clamped or -pinned")),
        ("--periods", dict(type=float, default=PERIODS, help="compression time in sqrt(mL^4/EI)")),
        ("--seed-out", dict(type=float, default=0.0,
                            help="out-of-plane seed amplitude [rad] (lets FF twist past slack 0.6)"))])
    clock = mc.Clock()
    slack = args.slack
    N = args.N
    s = np.linspace(0.0, ROD.L, N + 1)
    k = 2.0 * math.pi / ROD.L
    seed = np.zeros((N + 1, 12))
    if args.ends == "FF":      # θ = a sin(ks): the end frames and the axis are unchanged
        shape = k * np.cos(k * s)
    else:                      # θ = a [sin(3qs) − sin(qs)/3], q = π/2L: θ(0) = 0, κ(L) = 0
        q = math.pi / (2.0 * ROD.L)
        shape = q * (3.0 * np.cos(3.0 * q * s) - np.cos(q * s) / 3.0)
    seed[:, 1] = SEED * shape                          # κ2: in the e1-e3 plane
    seed[:, 0] = args.seed_out * shape                 # κ1: out of it
    duration = (2.0 if args.quick else args.periods) * T
    drag = Fluid(drag="linear", c_n=2.0 * ROD.m / T, c_t=2.0 * ROD.m / T)
    # the seed's own end-to-end shortening, from its centerline
    probe = Simulation(Scene.with_ends("CF", rod=ROD, numerics=Numerics(N=N, dt=args.dt),
                                       fluid=drag), state=seed)
    chord = probe.centerline()
    travel = (slack - (1.0 - np.linalg.norm(chord[-1] - chord[0]) / ROD.L)) * ROD.L
    peak = 2.0 * travel / duration                     # ∫ peak sin²(πt/τ) dt = peak τ/2

    def motion(t):
        return (0.0, 0.0, peak * math.sin(math.pi * min(t, duration) / duration) ** 2), (0.0, 0.0, 0.0)

    scene = Scene(rod=ROD, start=End("driven", motion=motion), end=End("clamped" if args.ends == "FF" else "pinned"),
                  fluid=drag,
                  numerics=Numerics(N=N, dt=args.dt, rho_inf=0.5),
                  outputs=Outputs(shape=True, every=1), t_end=duration + SETTLE)
    sim = Simulation(scene, state=seed)
    sim.run()
    args.out.mkdir(parents=True, exist_ok=True)
    name = "buckling" if (args.ends, slack) == ("FF", 0.3) else f"buckling_{args.ends}_{slack:g}"
    h5 = args.out / f"{name}.h5"
    sim.save(h5)
    res = sim.results
    c = res["centerline"][-1]
    P = -res["F0"][:, 2]
    print(f"E_twist at the end {res['E_twist'][-1]:.4g} J (max {res['E_twist'].max():.4g} J)")
    print(f"{args.ends} compressed to slack {1.0 - np.linalg.norm(c[-1] - c[0]) / ROD.L:.4f} (asked "
          f"{slack}) in {duration:.1f} s, N = {N}, dt = {args.dt} s: peak P = {P.max():.2f} N "
          f"(Euler load {EULER[args.ends] * ROD.EI / ROD.L ** 2:.2f} N), final P = {P[-1]:.3f} N, "
          f"final E_kin = {res['E_kin'][-1]:.2e} J")
    clock.mark(f"simulation ({sim.n_steps} steps) and save")
    mc.movie(h5, name, args, clock,
             still_times=tuple(np.array([0.3, 0.5, 1.0]) * duration),
             field="curvature", panel=["F0.z", "E_twist" if args.seed_out else "E_bend"],
             speed=SPEED,
             title=f"{args.ends} buckling to slack {slack:g}, ×{SPEED:g}")
    clock.total()


if __name__ == "__main__":
    main()
