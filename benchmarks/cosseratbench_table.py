"""rodfmu beside the other solvers of cosseratbench, on the scenarios without contact.

    PYTHONPATH=. .venv/bin/python benchmarks/cosseratbench_table.py \\
        [--solvers rodfmu,pyelastica] [--experiments cantilever,catenary,pendulum,twist] \\
        [--refine rodfmu]

Needs ``pip install 'rodfmu[cosseratbench,bench]'`` (cosseratbench and PyElastica). Every run
goes through the suite's own runner (cosseratbench.experiment.run: its warm-up, its timing,
its metrics), at the suite's default element count; ``--refine`` repeats the named solvers at
half and twice that count. A solver that is not installed is skipped, one that lacks a
capability is listed as unsupported. Last, for rodfmu's inextensible model, the part of the
catenary's and the pendulum's error that the model explains: their references with the
stretch taken out (EA → ∞), computed here (the elastic catenary's formula; the hanging rod's
first mode by collocation, scipy's solve_bvp), against the suite's.
"""
import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_bvp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosseratbench.experiment import run  # noqa: E402
from cosseratbench.experiments import catenary as cat  # noqa: E402
from cosseratbench.experiments import pendulum as pend  # noqa: E402
from cosseratbench.registry import load_experiment, load_solver  # noqa: E402


def _solver(name):
    try:
        return load_solver(name)
    except ImportError:
        return None


def table(experiments, solvers, refine):
    print("| experiment | solver | n | metrics | wall [s] |")
    print("|---|---|---|---|---|")
    for name in experiments:
        exp = load_experiment(name)
        for sname in solvers:
            solver = _solver(sname)
            if solver is None:
                print(f"| {name} | {sname} | – | not installed | – |")
                continue
            counts = [exp.n_elements]
            if sname in refine:
                counts = [exp.n_elements // 2, exp.n_elements, 2 * exp.n_elements]
            for n in counts:
                r = run(exp, solver, n_elements=n)
                if r.outcome != "completed":
                    what = (f"unsupported ({', '.join(r.missing)})" if r.missing
                            else f"diverged at t = {r.diverged_at}: {r.failure}")
                    print(f"| {name} | {sname} | {n} | {what} | – |")
                    break
                metrics = ", ".join(f"{k} {v:.3e}" for k, v in r.metrics.items()
                                    if v is not None)
                print(f"| {name} | {sname} | {n} | {metrics} | {r.wall_time:.2f} |", flush=True)


class _Inextensible:
    """A cosseratbench rod seen with EA → ∞: the catenary formula reads EA from it."""

    def __init__(self, rod):
        self.length, self.area = rod.length, rod.area
        self.material = type("M", (), {"youngs_modulus": 1e300, "density": rod.material.density})


def _catenary_model() -> None:
    scenario = load_experiment("catenary").scenario
    rod = scenario.rods[0]
    g = float(np.linalg.norm(scenario.gravity))
    span = rod.centerline[-1][0] - rod.centerline[0][0]
    elastic = cat.reference_curve(rod, g, span)
    stiff = cat.reference_curve(_Inextensible(rod), g, span)
    sag = abs(stiff[:, 2].min() - elastic[:, 2].min()) / abs(elastic[:, 2].min())
    shape = np.max(np.linalg.norm(stiff - elastic, axis=1)) / rod.length
    print(f"catenary: the inextensible catenary against the suite's elastic one: sag "
          f"{sag:.3e}, largest distance (same arc length) {shape:.3e} L")


def _hanging_rod_period(rod, g) -> float:
    """First mode of (EI u'')'' − (T u')' = m ω² u, T = m g (L − s), pinned at s = 0, free at
    s = L (EA → ∞), by collocation; returns the period [s]."""
    EI = rod.material.youngs_modulus * math.pi * rod.radius ** 4 / 4.0
    m = rod.material.density * rod.area
    L = rod.length

    def rhs(s, y, p):               # y = (u, u', M = EI u'', Q = M' − T u')
        T = m * g * (L - s)
        return np.vstack([y[1], y[2] / EI, y[3] + T * y[1], p[0] * m * y[0]])

    def bc(a, b, p):
        return np.array([a[0], a[2], b[2], b[3], a[1] - 1.0])

    s = np.linspace(0.0, L, 801)
    guess = np.vstack([s, np.ones_like(s), 0.0 * s, 0.0 * s])
    w0 = 1.2024 * math.sqrt(g / L)                  # the chain's: j_{0,1}/2 √(g/L)
    sol = solve_bvp(rhs, bc, s, guess, p=[w0 ** 2], tol=1e-10, max_nodes=200000)
    assert sol.success, sol.message
    return 2.0 * math.pi / math.sqrt(sol.p[0])


def _pendulum_model() -> None:
    scenario = load_experiment("pendulum").scenario
    rod = scenario.rods[0]
    g = float(np.linalg.norm(scenario.gravity))
    suite = pend.reference_period(scenario)
    stiff = _hanging_rod_period(rod, g)
    print(f"pendulum: the inextensible rod's period {stiff:.7f} s against the suite's "
          f"{suite:.7f} s: {stiff / suite - 1:+.3e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", default="rodfmu,pyelastica,mujoco")
    ap.add_argument("--experiments", default="cantilever,catenary,pendulum,twist")
    ap.add_argument("--refine", default="rodfmu")
    args = ap.parse_args()
    table(args.experiments.split(","), args.solvers.split(","), args.refine.split(","))
    print()
    _catenary_model()
    _pendulum_model()


if __name__ == "__main__":
    main()
