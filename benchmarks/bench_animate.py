"""Cost of a movie (issue 14): seconds per 100 frames of ``rodfmu.viz.animate`` at N = 64.

A cantilever under a tip follower force at 2.5 × Beck's load (N = 64, dt = 0.01 s, Morison
drag, a planar kick) is run once for 20 s with the shape recorded every step (2001 samples) and
saved; then the same movie is rendered ``--repeats`` times, one frame per sample, 640 × 720 px,
coloured by the curvature, with the mid-span trace and a three-curve panel, as MP4 (H.264) and
as GIF. Printed: wall and CPU seconds per 100 frames (best of the repeats; CPU includes the
ffmpeg child that encodes, so it is the figure to trust on a shared machine) for each format, and
the time of the XDMF sidecar for the same file (``Simulation.save`` writes it when the shape is
recorded).

    .venv/bin/python benchmarks/bench_animate.py               # ≈ 1 min
    .venv/bin/python benchmarks/bench_animate.py --frames 200  # shorter movies
"""
from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from rodfmu import Loads, Numerics, Outputs, Perturbation, Scene, Simulation
from rodfmu.viz.animate import animate
from rodfmu.viz.xdmf import write_xdmf


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (ffmpeg encodes in a child)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--N", type=int, default=64)
    p.add_argument("--frames", type=int, default=500, help="frames per movie (default 500)")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    dt = 0.01
    t_end = 20.0
    scene = Scene.with_ends("CF", loads=Loads(P_tip=22.76), numerics=Numerics(N=args.N, dt=dt),
                            perturbation=Perturbation(amplitude=0.5, plane="in"),
                            outputs=Outputs(shape=True, every=1), t_end=t_end)
    with tempfile.TemporaryDirectory() as tmp:
        h5 = Path(tmp) / "run.h5"
        sim = Simulation(scene)
        sim.run()
        t0 = time.perf_counter()
        sim.save(h5, xdmf=False)
        t_save = time.perf_counter() - t0
        t_xdmf = c_xdmf = float("inf")
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), cpu_seconds()
            write_xdmf(h5)
            t_xdmf = min(t_xdmf, time.perf_counter() - t0)
            c_xdmf = min(c_xdmf, cpu_seconds() - c0)
        n = len(sim.results["t"])
        speed = dt * 25.0                                  # one frame per sample at 25 fps
        window = (args.frames - 1) * dt
        print(f"N = {args.N}, {n} samples; save {t_save:.2f} s; XDMF sidecar (best of "
              f"{args.repeats}) {t_xdmf:.2f} s wall, {c_xdmf:.2f} s CPU = {1e3 * c_xdmf / n:.2f} ms "
              f"CPU per sample")
        for fmt in ("mp4", "gif"):
            best = cpu = float("inf")
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), cpu_seconds()
                info = animate(h5, Path(tmp) / f"m.{fmt}", field="curvature", fps=25.0,
                               speed=speed, t_end=window, progress=False)
                best = min(best, time.perf_counter() - t0)   # the whole call: setup included
                cpu = min(cpu, cpu_seconds() - c0)
            print(f"{fmt}: {info.frames} frames {info.width}x{info.height} px, best of "
                  f"{args.repeats}: {100 * best / info.frames:.2f} s wall, {100 * cpu / info.frames:.2f} s "
                  f"CPU (rendering + ffmpeg) per 100 frames")


if __name__ == "__main__":
    main()
