"""Shared pieces of the movie scripts (examples/paper/movie_*.py).

Each script runs one of the paper's supplementary scenes with the shape recorded, saves the
results (HDF5 + XDMF sidecar for ParaView) and renders an MP4 with ``rodfmu.viz.animate``.
Results and movies go to ``-o/--out`` (default ``results/movies`` in the current folder);
``--stills DIR`` also writes the PNG frames shown in the README as DIR/movie_<name>_<k>.png
(``--stills docs/img`` regenerates the committed ones).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from rodfmu.viz.animate import animate, stills


def parse(doc: str, argv=None, extra=(), **defaults) -> argparse.Namespace:
    """The shared options, ``extra`` (flag, kwargs) pairs, and defaults (``dt=...``)."""
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    for flag, kwargs in extra:
        p.add_argument(flag, **kwargs)
    p.add_argument("--N", type=int, default=24, help="cells (default %(default)s)")
    p.add_argument("--dt", type=float, default=defaults.pop("dt", 0.01),
                   help="time step [s] (default %(default)s)")
    p.add_argument("-o", "--out", type=Path, default=Path("results") / "movies",
                   help="folder for the results and the movie (default %(default)s)")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    p.add_argument("--format", choices=("mp4", "gif"), default="mp4")
    p.add_argument("--stills", type=Path, metavar="DIR",
                   help="also write the README's PNG frames into DIR (docs/img: the committed "
                   "ones)")
    p.add_argument("--quick", action="store_true", help="a short version (smoke test)")
    p.set_defaults(**defaults)
    return p.parse_args(argv)


class Clock:
    """Wall times of the stages of a script, printed at the end."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.marks = []

    def mark(self, label):
        now = time.perf_counter()
        last = self.marks[-1][1] if self.marks else self.t0
        self.marks.append((label, now))
        print(f"[wall] {label}: {now - last:.1f} s", flush=True)

    def total(self):
        print(f"[wall] total: {time.perf_counter() - self.t0:.1f} s", flush=True)


def movie(results: Path, name: str, args, clock: Clock, still_times=(), **kwargs) -> Path:
    """Render ``results`` to ``<out>/<name>.<format>`` (and the README stills if asked)."""
    out = args.out / f"{name}.{args.format}"
    info = animate(results, out, fps=args.fps, progress=False, **kwargs)
    print(f"[movie] {info.path}: {info.frames} frames, {info.width}x{info.height} px, "
          f"{info.frames / info.fps:.1f} s of movie, rendered in {info.seconds:.1f} s "
          f"({1000 * info.seconds / max(info.frames, 1):.1f} ms/frame)", flush=True)
    clock.mark(f"movie {name}")
    if args.stills and still_times:
        keep = {k: v for k, v in kwargs.items() if k in ("field", "panel", "trace", "title",
                                                          "elev", "azim")}
        paths = stills(results, still_times, str(args.stills / f"movie_{name}_{{t:05.1f}}s.png"),
                       size=(4.8, 5.4), dpi=100, **keep)
        for p in paths:
            print(f"[still] {p}")
    return out
