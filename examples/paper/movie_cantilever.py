"""Movies: the cantilever with a tip follower force flaps in its plane, or whirls (paper Fig. 8a).

Beck's column in water: clamped at s = 0, free at s = L, the follower force P = 22.76 N at the
tip (the caption's 20.2 π² EI/(4L²), 2.5 × Beck's flutter load), Morison drag, from the straight
rod at rest (docs/paper.md, rows 25-26):

- ``cantilever_planar``: an in-plane kick (0.01 N/m along a1, 0.5 s) -> planar flapping;
- ``cantilever_whirl``: the same kick, then an out-of-plane one (along a2, 0.5 s) -> the tip
  whirls about e3 at a steady distance, without reversals. (The second kick is a new
  Simulation from the first's state; its clock, shown in the movie, restarts at 0.)

Coloured by the speed |v|; below: the kinetic energy and the mid-span position (x, y).

    .venv/bin/python examples/paper/movie_cantilever.py            # N = 24, 2 x 40 s, real time
    .venv/bin/python examples/paper/movie_cantilever.py --stills docs/img
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import movie_common as mc  # noqa: E402
from common import ROD, Loads, Numerics, Outputs, Perturbation, Scene, Simulation  # noqa: E402

P = 20.2 * math.pi ** 2 / 4.0 * ROD.EI / ROD.L ** 2      # [N] = 22.76
KICK = dict(amplitude=0.01, duration=0.5)


def scene(plane, t_end, args, every):
    return Scene.with_ends("CF", rod=ROD, loads=Loads(P_tip=P),
                           numerics=Numerics(N=args.N, dt=args.dt),
                           perturbation=Perturbation(plane=plane, **KICK),
                           outputs=Outputs(shape=True, every=every), t_end=t_end)


def main(argv=None):
    args = mc.parse(__doc__, argv)
    clock = mc.Clock()
    t_end = 15.0 if args.quick else 40.0
    every = max(1, round(0.04 / args.dt))
    args.out.mkdir(parents=True, exist_ok=True)
    runs = {}
    sim = Simulation(scene("in", t_end, args, every))
    sim.run()
    runs["cantilever_planar"] = sim
    first = Simulation(scene("in", KICK["duration"], args, every))
    first.run()
    sim = Simulation(scene("out", t_end - KICK["duration"], args, every), state=first.y,
                     rates=first.yd)
    sim.run()
    runs["cantilever_whirl"] = sim
    clock.mark("simulations")
    for name, sim in runs.items():
        h5 = args.out / f"{name}.h5"
        sim.save(h5)
        tip = sim.results["centerline"][:, -1, :]
        late = sim.results["t"] >= 0.5 * sim.results["t"][-1]
        print(f"{name}: P = {P:.2f} N, N = {args.N}, dt = {args.dt} s; second half: tip x in "
              f"[{tip[late, 0].min():+.2f}, {tip[late, 0].max():+.2f}] m, y in "
              f"[{tip[late, 1].min():+.2f}, {tip[late, 1].max():+.2f}] m, distance from e3 in "
              f"[{np.hypot(*tip[late, :2].T).min():.2f}, {np.hypot(*tip[late, :2].T).max():.2f}] m")
        mc.movie(h5, name, args, clock, still_times=(5.0, 10.0, 14.0) if args.quick else (20.0, 22.0, 24.0),
                 field="speed", panel=["E_kin", "r_mid.x", "r_mid.y"], speed=1.0,
                 title=f"CF, P = {P:.2f} N = 2.5 × Beck")
    clock.total()


if __name__ == "__main__":
    main()
