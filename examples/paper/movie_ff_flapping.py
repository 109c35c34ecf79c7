"""Movie: planar flapping of a pre-stressed clamped-clamped rod (the paper's flapping movie).

FF rod buckled to slack 0.3 (planar base state), follower force F = 25 N/m (about twice the
onset 12.5 N/m, docs/paper.md Fig. 3a) switched on at t = 0 with a small in-plane kick, Morison
drag. The rod leaves its base state, snaps through its mirror image and settles into flapping.
Coloured by the curvature |κ|; below: the kinetic energy, the clamp's moment M0_y and the
curvature along the rod against time (the spatiotemporal view of the paper's ESM Movie 3).

    .venv/bin/python examples/paper/movie_ff_flapping.py            # N = 24, 40 s, real time
    .venv/bin/python examples/paper/movie_ff_flapping.py --stills docs/img   # + README frames
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import movie_common as mc  # noqa: E402
from common import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation, base_scene  # noqa: E402

SLACK, F = 0.3, 25.0


def simulate(N: int, dt: float, t_end: float) -> Simulation:
    """The movie's run to ``t_end`` (its samples do not depend on t_end: tests/test_figures.py
    recomputes a still from a shorter run)."""
    scene, state, rates = base_scene(
        "FF", SLACK, N=N, dt=dt, fluid=Fluid(drag="morison"), loads=Loads(F=F),
        perturbation=Perturbation(amplitude=0.01, plane="in", duration=0.5),
        outputs=Outputs(shape=True, every=max(1, round(0.04 / dt))), t_end=t_end)
    sim = Simulation(scene, state=state, rates=rates)
    sim.run()
    return sim


def main(argv=None):
    args = mc.parse(__doc__, argv)
    clock = mc.Clock()
    t_end = 8.0 if args.quick else 40.0
    sim = simulate(args.N, args.dt, t_end)
    args.out.mkdir(parents=True, exist_ok=True)
    h5 = args.out / "ff_flapping.h5"
    sim.save(h5)
    r = sim.results["r_mid"]
    print(f"FF slack {SLACK}, F = {F} N/m, N = {args.N}, dt = {args.dt} s: mid-span x in "
          f"[{r[:, 0].min():.3f}, {r[:, 0].max():.3f}] m, max E_kin {sim.results['E_kin'].max():.1f} J")
    clock.mark(f"simulation ({sim.n_steps} steps) and save")
    mc.movie(h5, "ff_flapping", args, clock, still_times=(0.0, 3.0, 6.0) if args.quick else (0.0, 3.0, 30.0),
             field="curvature", panel=["E_kin", "M0.y", "curvature"], speed=1.0,
             title=f"FF, slack {SLACK}, F = {F:g} N/m")
    clock.total()


if __name__ == "__main__":
    main()
