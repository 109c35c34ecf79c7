"""The CLI's ``animate``, ``plot`` and ``export-xdmf`` subcommands (hooked into
:func:`rodfmu.cli.build_parser`). Errors become :class:`rodfmu.errors.CliError`: one line
``rodfmu: error: …`` and exit status 2."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CliError
from .results import FIELDS, ResultsError


def _cli_error(exc: Exception) -> CliError:
    return CliError(str(exc))


def cmd_animate(args: argparse.Namespace) -> int:
    """Write a movie of a results file (the rod in 3D, supports, trace, time, a panel)."""
    from .animate import animate
    output = Path(args.output) if args.output else Path(args.results).with_suffix(".mp4")
    panel = None if args.panel is None else [p for p in args.panel.split(",") if p]
    try:
        size = tuple(float(x) for x in args.size.lower().split("x"))
        if len(size) != 2:
            raise ValueError
    except ValueError:
        raise _cli_error(ValueError(f"--size must be WIDTHxHEIGHT in pixels, got {args.size!r}"))
    try:
        info = animate(args.results, output, field=args.color, fps=args.fps, speed=args.speed,
                       t_start=args.t_start, t_end=args.t_end, panel=panel,
                       trace=not args.no_trace, size=(size[0] / args.dpi, size[1] / args.dpi),
                       dpi=args.dpi, title=args.title, progress=not args.quiet,
                       elev=args.elev, azim=args.azim, verify=not args.no_verify)
    except (ResultsError, OSError) as exc:
        raise _cli_error(exc) from None
    print(f"{info.path}: {info.frames} frames, {info.width}x{info.height} px, "
          f"{info.frames / info.fps:.1f} s at {info.fps:g} fps (rendered in {info.seconds:.1f} s)")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Plot recorded outputs against time, or a phase portrait."""
    from .plots import plot_results
    output = Path(args.output) if args.output else Path(args.results).with_suffix(".png")
    try:
        path = plot_results(args.results, output, args.names or None,
                            sets=args.set or None, phase=args.phase, t_start=args.t_start,
                            t_end=args.t_end, verify=not args.no_verify)
    except (ResultsError, OSError) as exc:
        raise _cli_error(exc) from None
    print(path)
    return 0


def cmd_export_xdmf(args: argparse.Namespace) -> int:
    """Write the XDMF sidecar (ParaView, VisIt) of a results file with a recorded shape."""
    from .xdmf import write_xdmf
    try:
        path = write_xdmf(args.results, args.output, verify=not args.no_verify)
    except ResultsError as exc:
        raise _cli_error(exc) from None
    except OSError as exc:
        raise _cli_error(OSError(f"cannot write the XDMF views into {args.results}: {exc}"))
    except ValueError as exc:             # an output name refused (rodfmu.io)
        raise _cli_error(exc) from None
    print(path)
    return 0


_NO_VERIFY = ("read the results file even if its data do not match their checksum (or it "
              "has none); its structure is checked all the same")


def add_subcommands(sub, subparser) -> None:
    """Register the three commands; ``subparser`` is :func:`rodfmu.cli._subparser`."""
    p = subparser(sub, "animate", cmd_animate,
                  "make a movie (.mp4 or .gif) of a results file with a recorded shape",
                  "  rodfmu animate ff_flapping.h5 -o ff.mp4 --color curvature\n"
                  "  rodfmu animate ff_twisted.h5 -o swirl.gif --speed 10 --fps 15 --size 480x540\n"
                  "  rodfmu animate cf_beck.h5 --t-start 20 --t-end 40 --panel E_kin,F0.z\n"
                  "  rodfmu animate ff_flapping.h5 --panel E_kin,curvature    with a space-time map\n")
    p.add_argument("results", help="HDF5 results file (rodfmu run, Simulation.save) with "
                   "outputs.shape = true")
    p.add_argument("-o", "--output", help="movie file, .mp4 or .gif (default: <results>.mp4)")
    p.add_argument("--color", choices=tuple(FIELDS), help="colour the rod by a per-node field")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second of movie (default 1: real time)")
    p.add_argument("--t-start", type=float, help="first time shown [s] (default: the record's)")
    p.add_argument("--t-end", type=float, help="last time shown [s] (default: the record's)")
    p.add_argument("--panel", help="comma-separated outputs drawn below, '' for none (default: "
                   "E_kin,E_strain,omega3_mid when recorded); a field name (curvature, twist, "
                   "speed, tension) draws it along s against t")
    p.add_argument("--no-trace", action="store_true", help="no trace of the mid-span point")
    p.add_argument("--size", default="640x720", help="frame size in pixels, even (default 640x720)")
    p.add_argument("--dpi", type=int, default=100, help="dots per inch (default 100)")
    p.add_argument("--elev", type=float, default=20.0, help="view elevation [deg] (default 20)")
    p.add_argument("--azim", type=float, default=-60.0, help="view azimuth [deg] (default -60)")
    p.add_argument("--title", help="a title in the top right corner")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-verify", action="store_true", help=_NO_VERIFY)

    p = subparser(sub, "plot", cmd_plot, "plot recorded outputs of a results file (PNG or SVG)",
                  "  rodfmu plot run.h5                        energies + work, end loads, ω3_mid\n"
                  "  rodfmu plot run.h5 E_kin F0.z -o f.svg    chosen outputs (components: F0[2], "
                  "F0.z, F0_z)\n"
                  "  rodfmu plot run.h5 --set end-loads\n"
                  "  rodfmu plot run.h5 --phase r_mid.x        d(r_mid.x)/dt against r_mid.x\n"
                  "  rodfmu plot run.h5 --phase r_mid.x r_mid.y --t-start 30\n")
    p.add_argument("results", help="HDF5 results file")
    p.add_argument("names", nargs="*", help="outputs to plot (default: the default sets)")
    p.add_argument("-o", "--output", help="image file, .png or .svg (default: <results>.png)")
    p.add_argument("--set", action="append", choices=("energies", "end-loads", "omega3"),
                   help="a default set (repeatable): energies (+ work), end-loads, omega3")
    p.add_argument("--phase", nargs="+", metavar="X [Y]",
                   help="phase portrait: Y against X, or dX/dt against X")
    p.add_argument("--t-start", type=float, help="first time [s]")
    p.add_argument("--t-end", type=float, help="last time [s]")
    p.add_argument("--no-verify", action="store_true", help=_NO_VERIFY)

    p = subparser(sub, "export-xdmf", cmd_export_xdmf,
                  "write the XDMF sidecar (ParaView, VisIt) of a results file",
                  "  rodfmu export-xdmf run.h5                 writes run.xmf beside it\n")
    p.add_argument("results", help="HDF5 results file with outputs.shape = true (it gains an "
                   "'xdmf' group of views and derived fields)")
    p.add_argument("-o", "--output", help="sidecar file (default: <results>.xmf)")
    p.add_argument("--no-verify", action="store_true", help=_NO_VERIFY)
