"""``rodfmu orbit``: a periodic orbit or rotating wave of a scene, its stability, its branch.

Registered by :func:`rodfmu.cli.build_parser` like the other subcommands; calls only
the public API of :mod:`rodfmu.orbits`.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from .. import Fluid, Loads, Numerics, Rod, Scene
from ..base_state import base_state
from ..core import layout as lay
from ..errors import CliError
from ..scene import check_slack
from .branches import orbit_branch, wave_branch
from .flow import StepMap
from .periodic import find_periodic_orbit, guess_from_run
from .rotating import find_rotating_wave, omega_guess

EXAMPLES = (
    "  rodfmu orbit --ends FF --slack 0.3 --F 12 --N 16            planar flapping cycle\n"
    "  rodfmu orbit --ends FF --slack 0.65 --F 2 --N 12 --kind wave  the twisted swirl\n"
    "  rodfmu orbit --ends CF --P-tip 11.42 --N 12 --kind wave       a cantilever's whirl\n"
    "  rodfmu orbit --ends FF --slack 0.65 --F 2 --kind wave --continue-to 4 --json swirl.json\n")


def add_subcommands(sub, subparser):
    """Add ``orbit`` to the CLI's sub-parsers (``subparser`` is the CLI's helper)."""
    p = subparser(sub, "orbit", cmd_orbit,
                  "find a flapping cycle or a swirl/whirl directly, with its stability",
                  EXAMPLES)
    p.add_argument("--ends", choices=("FF", "PF", "CF"), required=True)
    p.add_argument("--slack", type=float, help="1 - L_ee/L of the base state (FF, PF)")
    p.add_argument("--A", type=float, default=0.8, help="GJ/EI (default 0.8)")
    p.add_argument("--F", type=float, default=0.0, help="follower force density [N/m]")
    p.add_argument("--P-tip", type=float, default=0.0, help="tip follower force [N] (CF)")
    p.add_argument("--N", type=int, default=16, help="cells (default 16)")
    p.add_argument("--dt", type=float, default=0.02, help="time step [s] (default 0.02)")
    p.add_argument("--kind", choices=("cycle", "wave"), default="cycle",
                   help="cycle: planar periodic orbit (in-plane kick); wave: rotating wave "
                   "(swirl, whirl: 3D start)")
    p.add_argument("--settle", type=float, default=60.0,
                   help="time stepped for the first guess [s] (default 60)")
    p.add_argument("--continue-to", type=float,
                   help="follow the solution in the load (F, or P_tip for CF) to this value")
    p.add_argument("--json", help="write the result (and the branch) to this JSON file")


def _map(args):
    rod = Rod(A=args.A)
    fluid = Fluid(drag="morison")
    numerics = Numerics(N=args.N, dt=args.dt)
    if args.ends == "CF":
        scene = Scene.with_ends("CF", rod=rod, fluid=fluid, numerics=numerics,
                                loads=Loads(F=args.F, P_tip=args.P_tip))
        return StepMap(scene), np.zeros((args.N + 1, lay.NVAR))
    if args.slack is None:
        raise CliError(f"--slack is needed for --ends {args.ends} (the base state's 1 - L_ee/L)")
    bs = base_state(args.ends, check_slack(args.slack), rod=rod, N=args.N)
    scene = bs.scene(fluid=fluid, numerics=numerics, loads=Loads(F=args.F))
    return StepMap(scene, state=bs.state), bs.state.copy()


def cmd_orbit(args: argparse.Namespace) -> int:
    try:
        m, y = _map(args)
    except ValueError as exc:            # ParameterError: the field and its range are named
        raise CliError(str(exc)) from None
    try:
        return _solve(args, m, y)
    except RuntimeError as exc:          # Newton of the orbit or of a step did not converge
        raise CliError(f"{exc}; try a longer --settle, a smaller --dt or another load") from None


def _solve(args, m, y) -> int:
    N, dt = args.N, args.dt
    shape = np.sin(0.5 * np.pi * np.arange(N + 1) / N)
    y[:, lay.VEL] += 1e-2 * shape
    if args.kind == "wave":
        y[:, lay.VEL + 1] += 1e-2 * shape
    x = m.pack(y, np.zeros_like(y))
    parameter = "P_tip" if args.ends == "CF" and args.P_tip else "F"
    out = {"ends": args.ends, "slack": args.slack, "A": args.A, "N": N, "dt": dt,
           parameter: m.get(parameter)}
    if args.kind == "cycle":
        node = N if args.ends == "CF" else N // 2
        xg, T = guess_from_run(m, x, dt, args.settle, lambda z: m.unpack(z)[0][node, lay.VEL])
        po = find_periodic_orbit(m, xg, T, int(round(T / dt)), progress=True)
        print(f"periodic orbit: T = {po.T:.9g} s (ω = {2 * np.pi / po.T:.6g} rad/s), "
              f"{po.steps} steps, stable: {po.stable}")
        print(f"  leading multiplier {po.leading:.6g} (|μ| = {abs(po.leading):.6g}); "
              f"time shift {po.trivial:.6g}, rotation {po.neutral}")
        if po.in_plane is not None:
            print(f"  in plane |μ| = {abs(po.in_plane[0]):.6g}, out of plane "
                  f"|μ| = {abs(po.out_of_plane[0]):.6g}")
        out.update(T=po.T, steps=po.steps, stable=po.stable,
                   multipliers=_complex_list(po.multipliers[:12]))
        branch = orbit_branch(m, po, parameter, args.continue_to) if args.continue_to else None
    else:
        xg, om = omega_guess(m, x, dt, args.settle)
        rw = find_rotating_wave(m, xg, om, dt, progress=True)
        print(f"rotating wave: Ω = {rw.Omega:.9g} rad/s, stable: {rw.stable}, leading exponent "
              f"{rw.leading:.6g} 1/s")
        out.update(Omega=rw.Omega, stable=rw.stable, exponents=_complex_list(rw.exponents[:12]))
        branch = wave_branch(m, rw, parameter, args.continue_to) if args.continue_to else None
    if branch is not None:
        key = "T" if args.kind == "cycle" else "Omega"
        print(f"branch to {parameter} = {args.continue_to}: {len(branch.points)} points, "
              f"stopped: {branch.stopped}")
        for ev in branch.events:
            print(f"  {ev['kind']} at {parameter} = {ev['p']:.6g} ({ev.get('type', '')})")
        out["branch"] = {parameter: branch.p().tolist(), key: branch.values(key).tolist(),
                         "events": [{"kind": e["kind"], parameter: e["p"],
                                     "type": e.get("type", "")} for e in branch.events]}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


def _complex_list(values):
    return [[float(np.real(v)), float(np.imag(v))] for v in values]
