"""Movie: quasi-static buckling of a clamped-clamped rod to its base state (the paper's first movie).

As the paper makes its base states (and as rodfmu.base_state does, stage 1): the rod starts
straight but for a tiny first Euler mode (θ = 10⁻³ sin(2πs/L), in the e1-e3 plane), and the
clamp at s = 0 is driven along +e3 with the speed profile v(t) = v_max sin²(πt/τ) over
τ = 8 √(mL⁴/EI) = 42.6 s, so that the ends close in by ``slack · L``; a light linear drag
(c = 2 m/√(mL⁴/EI)) keeps the motion quasi-static. Then the clamp stops and the rod settles.
Coloured by the curvature; below: the compressive load P = −F0_z on the fixed clamp and the
bending energy. After a start-up transient of the seed (a bent shape with f = 0 is not an
equilibrium: P overshoots to ≈ 40 N for half a second), P sits at the Euler load
4π² EI/L² = 18.0 N and then rises along the post-buckling branch (21.66 N at slack 0.3, N = 24).

    .venv/bin/python examples/paper/movie_buckling.py                  # slack 0.3, N = 24
    .venv/bin/python examples/paper/movie_buckling.py --slack 0.5 --stills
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


def main(argv=None):
    T = ROD.time_scale
    args = mc.parse(__doc__, argv, dt=round(T / 100.0, 4), extra=[
        ("--slack", dict(type=float, default=0.3, help="1 - L_ee/L at the end (default 0.3)"))])
    clock = mc.Clock()
    slack = args.slack
    N = args.N
    s = np.linspace(0.0, ROD.L, N + 1)
    k = 2.0 * math.pi / ROD.L
    seed = np.zeros((N + 1, 12))
    seed[:, 1] = SEED * k * np.cos(k * s)             # κ2 of θ = a sin(ks): ends unchanged
    duration = (2.0 if args.quick else PERIODS) * T
    drag = Fluid(drag="linear", c_n=2.0 * ROD.m / T, c_t=2.0 * ROD.m / T)
    # the seed's own end-to-end shortening, from its centerline
    probe = Simulation(Scene.with_ends("CF", rod=ROD, numerics=Numerics(N=N, dt=args.dt),
                                       fluid=drag), state=seed)
    chord = probe.centerline()
    travel = (slack - (1.0 - np.linalg.norm(chord[-1] - chord[0]) / ROD.L)) * ROD.L
    peak = 2.0 * travel / duration                     # ∫ peak sin²(πt/τ) dt = peak τ/2

    def motion(t):
        return (0.0, 0.0, peak * math.sin(math.pi * min(t, duration) / duration) ** 2), (0.0, 0.0, 0.0)

    scene = Scene(rod=ROD, start=End("driven", motion=motion), end=End("clamped"), fluid=drag,
                  numerics=Numerics(N=N, dt=args.dt, rho_inf=0.5),
                  outputs=Outputs(shape=True, every=1), t_end=duration + SETTLE)
    sim = Simulation(scene, state=seed)
    sim.run()
    args.out.mkdir(parents=True, exist_ok=True)
    h5 = args.out / "buckling.h5"
    sim.save(h5)
    res = sim.results
    c = res["centerline"][-1]
    P = -res["F0"][:, 2]
    print(f"FF compressed to slack {1.0 - np.linalg.norm(c[-1] - c[0]) / ROD.L:.4f} (asked "
          f"{slack}) in {duration:.1f} s, N = {N}, dt = {args.dt} s: peak P = {P.max():.2f} N "
          f"(Euler load {4 * math.pi ** 2 * ROD.EI / ROD.L ** 2:.2f} N), final P = {P[-1]:.3f} N, "
          f"final E_kin = {res['E_kin'][-1]:.2e} J")
    clock.mark(f"simulation ({sim.n_steps} steps) and save")
    mc.movie(h5, "buckling", args, clock,
             still_times=tuple(np.array([0.3, 0.5, 1.0]) * duration),
             field="curvature", panel=["F0.z", "E_bend"], speed=SPEED,
             title=f"FF buckling to slack {slack:g}, ×{SPEED:g}")
    clock.total()


if __name__ == "__main__":
    main()
