"""Time to build base states at large N (docs/accuracy.md, "Static base state").

    .venv/bin/python benchmarks/base_states.py                 # N = 64, 128, 256
    .venv/bin/python benchmarks/base_states.py --ns 64 128 256 384

For each N: the twisted FF state of the swirl (slack 0.62, A = 0.8) and of the supports' tests
(slack 0.65, A = 0.8), and the planar FF state (slack 0.3), built from scratch
(``cache=None``): wall and CPU seconds, the branch, the scaled static residual, and the
slowest planar ω². Above N = DENSE_EIG_MAX_N the stability analysis is sparse (shift-invert
Arnoldi), below it dense QZ, whose O(N³) cost took 23 min at N = 192 before.
"""
from __future__ import annotations

import argparse
import time

from rodfmu import Rod
from rodfmu.base_state import DENSE_EIG_MAX_N, base_state

CASES = (("FF", 0.62, 0.8), ("FF", 0.65, 0.8), ("FF", 0.3, Rod().A))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ns", type=int, nargs="+", default=[64, 128, 256])
    args = ap.parse_args(argv)
    base_state("FF", 0.3, N=16, cache=None)          # compile the kernels outside the timing
    print(f"(stability analysis dense up to N = {DENSE_EIG_MAX_N}, sparse above)")
    print("ends slack  A    N     wall [s]  CPU [s]  branch    residual  slowest planar ω² [rad²/s²]")
    for N in args.ns:
        for ends, slack, A in CASES:
            wall, cpu = time.perf_counter(), time.process_time()
            bs = base_state(ends, slack, rod=Rod(A=A), N=N, cache=None)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            print(f"{ends:<4s} {slack:<5g} {A:<4g} {N:<5d} {wall:<9.1f} {cpu:<8.1f} "
                  f"{bs.branch:<9s} {bs.residual:.1e}   {bs.stability['planar'][0]:.6g}",
                  flush=True)


if __name__ == "__main__":
    main()
