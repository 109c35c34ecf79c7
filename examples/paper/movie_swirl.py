"""Movie: swirling of a bent and twisted clamped-clamped rod (the paper's swirling movie, Figs. 4-5).

FF rod at slack 0.60 (past the secondary bifurcation at 0.595: a bent *and twisted* base state
at N = 24), follower force F = 1 N/m switched on at t = 0, no kick, Morison drag. The shape
turns steadily about the end-to-end axis e3 (0.239 rad/s at N = 24, docs/paper.md); the
movie runs 10 times faster than real time. Coloured by the curvature |κ| (the twist κ3 is
nearly uniform along the rod); below: the two lateral components M1, M2 of the follower
moment, which turn with the shape a quarter period apart (paper Fig. 4), and the twisting
energy E_T.

    .venv/bin/python examples/paper/movie_swirl.py            # N = 24, 150 s shown in 15 s
    .venv/bin/python examples/paper/movie_swirl.py --stills docs/img   # + README frames
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import movie_common as mc  # noqa: E402
from common import Fluid, Loads, Outputs, Simulation, azimuth, base_scene  # noqa: E402

F = 1.0
SPEED = 10.0                 # simulated seconds per second of movie


def simulate(N: int, dt: float, t_end: float):
    """(slack, the movie's run to ``t_end``); its samples do not depend on t_end
    (tests/test_figures.py recomputes a still from a shorter run)."""
    slack = 0.62 if N <= 16 else 0.60    # at N = 16 the state at 0.60 is still planar
    scene, state, rates = base_scene(
        "FF", slack, N=N, dt=dt, fluid=Fluid(drag="morison"), loads=Loads(F=F),
        outputs=Outputs(shape=True, follower_moment=True, every=max(1, round(0.1 / dt))),
        t_end=t_end)
    sim = Simulation(scene, state=state, rates=rates)
    sim.run()
    return slack, sim


def main(argv=None):
    args = mc.parse(__doc__, argv, dt=0.02)
    clock = mc.Clock()
    t_end = 30.0 if args.quick else 150.0
    slack, sim = simulate(args.N, args.dt, t_end)
    args.out.mkdir(parents=True, exist_ok=True)
    h5 = args.out / "swirl.h5"
    sim.save(h5)
    res = sim.results
    phi = azimuth(res["r_mid"])
    late = res["t"] >= 20.0
    rate = np.polyfit(res["t"][late], phi[late], 1)[0] if late.sum() > 2 else float("nan")
    print(f"FF slack {slack}, F = {F} N/m, N = {args.N}, dt = {args.dt} s: E_T(0) = "
          f"{res['E_twist'][0]:.3f} J; the mid-span turns about e3 at {rate:+.4f} rad/s "
          f"(t >= 20 s), {abs(phi[-1] - phi[0]) / (2 * np.pi):.2f} turns in {t_end:g} s")
    clock.mark(f"simulation ({sim.n_steps} steps) and save")
    mc.movie(h5, "swirl", args, clock, still_times=(0.0, 10.0, 20.0) if args.quick else (20.0, 35.0, 50.0),
             field="curvature", panel=["Mf.x", "Mf.y", "E_twist"], speed=SPEED,
             title=f"FF, slack {slack}, F = {F:g} N/m, ×{SPEED:g}", elev=25.0)
    clock.total()


if __name__ == "__main__":
    main()
