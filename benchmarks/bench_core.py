"""Core benchmark (issue 2): speed of the rod solver versus N and the cost of each effect.

For N = 16 … 256 cells on a 3D flapping scene with Morison drag and a follower
force, it measures steps per second and Newton iterations per step, then the
same scene with one effect switched off at a time (drag, rotary inertia, the
kinematics outputs, the energy outputs, and all of them), interleaved in one
run so that the ratios share the machine's state. It also reports

* the first-call cost (numba compilation) in a fresh process with an empty
  cache, and the cache-hit load time in a second fresh process;
* the exponent p of time per step ∝ N^p (least squares on log–log);
* where the time of one step goes (``--profile``), kernel by kernel;
* optionally the same steps with the band LU of another git revision
  (``--lu-from REV``): old versus new in one run.

Timings are CPU time of the (single) benchmark thread, the minimum over
``--repeats`` interleaved repetitions of the same ``--steps`` steps (the state
is rolled back with ``Simulation.set_state``), the usual way to filter out
other processes on a shared machine; the wall-clock rate is printed next to it.

Run (from the repository root)::

    .venv/bin/python benchmarks/bench_core.py --profile            # ≈ 3 min
    .venv/bin/python benchmarks/bench_core.py --quick              # smoke run, ≈ 30 s
    .venv/bin/python benchmarks/bench_core.py --lu-from e6c8c2f    # old vs new band LU
    .venv/bin/python benchmarks/bench_core.py --baseline a6519ca --ns 16 64 --no-compile
                                               # the whole package of a revision vs this tree

Writes ``results/benchmarks/bench_core.md`` (the tables), ``bench_core.png``
(log–log time per step versus N with a slope-1 guide) and ``bench_core.json``;
``bench_core_ff.*`` for ``--scene FF``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import rodfmu
from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation

HERE = Path(__file__).resolve().parent
RESULTS = Path("results") / "benchmarks"   # in the current folder (-o/--out: elsewhere)
REPO = HERE.parent
NS = (16, 32, 64, 128, 256)
DT = 1e-3                       # step [s]
TARGET_N, TARGET_RATE = 64, 1000.0
LEIPHOLZ = 40.05                # critical distributed follower load of a cantilever, F L³/EI
CF_LOAD = 2.0                   # benchmark load as a multiple of LEIPHOLZ: flutter grows
CF_BEND = 1.0                   # initial bend: κ2 = CF_BEND/L · (1 − s/L)
KICK = 0.5                      # out-of-plane pulse amplitude [N/m] over KICK_TIME [s]
KICK_TIME = 0.5
FF_SLACK = 0.3                  # clamped–clamped base state, once base states are wired
FF_LOAD = 5.0                   # FF follower load F L³/(4π² EI)
# CPU time of this thread: on a shared machine the wall clock also counts the time other
# processes hold the core; the step is single-threaded, so CPU time is its cost on one core.
CLOCK = time.thread_time

RESULT_STEM = {"CF": "bench_core", "FF": "bench_core_ff"}     # files in results/benchmarks/ (-o/--out)
SCENE_TEXT = {
    "CF": (f"cantilever, follower force F = {CF_LOAD:g} × {LEIPHOLZ} EI/L³ (twice Leipholz's "
           f"critical load), Morison drag, released from a bend κ2 = {CF_BEND:g}/L·(1 − s/L) "
           f"and "
           f"kicked out of plane ({KICK:g} N/m for {KICK_TIME:g} s): 3D flapping with twist"),
    "FF": (f"clamped–clamped base state of slack {FF_SLACK:g}, follower force "
           f"F L³/(4π² EI) = {FF_LOAD:g}, Morison drag, kicked out of plane"),
}

# One effect off per variant; "bare" has every optional effect off.
NO_KINEMATICS = Outputs(end_loads=False, follower_moment=False, shape=False)
VARIANTS = {
    "full": {},
    "no drag": {"drag": "none"},
    "no rotary inertia": {"rotary_inertia": False},
    "no kinematics outputs": {"outputs": NO_KINEMATICS},
    "no energies": {"outputs": Outputs(energies=False)},
    "bare": {"drag": "none", "rotary_inertia": False,
             "outputs": Outputs(energies=False, end_loads=False, omega3_mid=False)},
}


# --- the scene --------------------------------------------------------------------------------
def flapping_scene(N: int, kind: str = "CF", *, drag: str = "morison", rotary_inertia: bool = True,
                   outputs: Outputs | None = None, pkg=rodfmu):
    """(scene, initial state) of the benchmark: the one place where the scene is chosen.

    ``kind = "CF"``: a cantilever under a distributed follower force of twice
    Leipholz's critical load, released from a bend in the a1–a3 plane and kicked
    out of that plane, so that the motion is three-dimensional (bending about
    both axes, and twist) from the first steps. ``kind = "FF"``: the
    clamped–clamped base state of slack ``FF_SLACK`` from ``rodfmu.base_state``
    with the same kick. ``pkg`` is the package whose classes are used (a copy
    of rodfmu with another band LU, for ``--lu-from``).
    """
    rod = pkg.Rod()
    outputs = pkg.Outputs() if outputs is None else outputs
    fluid = pkg.Fluid(drag=drag)
    kick = pkg.Perturbation(amplitude=KICK, plane="out", duration=KICK_TIME)
    numerics = pkg.Numerics(N=N, dt=DT)
    if kind == "CF":
        s = np.linspace(0.0, rod.L, N + 1)
        state = np.zeros((N + 1, 12))
        state[:, 1] = CF_BEND / rod.L * (1.0 - s / rod.L)       # κ2: bent in the a1–a3 plane
        scene = pkg.Scene.with_ends("CF", rod=rod, fluid=fluid,
                                    loads=pkg.Loads(F=CF_LOAD * LEIPHOLZ * rod.EI / rod.L ** 3),
                                    perturbation=kick, numerics=numerics, outputs=outputs,
                                    rotary_inertia=rotary_inertia)
        return scene, state
    if kind == "FF":
        from rodfmu.base_state import base_state
        bs = base_state("FF", FF_SLACK, rod=rod, N=N)
        F = FF_LOAD * 4.0 * math.pi ** 2 * rod.EI / rod.L ** 3
        scene = pkg.Scene.with_ends("FF", rod=rod, fluid=fluid, loads=pkg.Loads(F=F),
                                    perturbation=kick, numerics=numerics, outputs=outputs,
                                    rotary_inertia=rotary_inertia)
        return scene, bs.state
    raise ValueError(f"scene kind must be 'CF' or 'FF', got {kind!r}")


# --- timing -----------------------------------------------------------------------------------
def _prepared(N, kind, warmup, pkg=rodfmu, **opts):
    """A simulation past its first ``warmup`` steps, and a snapshot to roll back to."""
    scene, state = flapping_scene(N, kind, pkg=pkg, **opts)
    sim = pkg.Simulation(scene, state=state)
    for _ in range(warmup):
        sim.step()
    return sim, sim.get_state()


def factorizations(sim) -> int:
    """Jacobians assembled and factored so far: the simplified Newton counts them
    (``rodfmu.core.newton.NS_FACTORIZATIONS``); a package without it does full Newton,
    one per iteration."""
    state = getattr(sim.stepper, "newton_state", None) if hasattr(sim, "stepper") else None
    return sim.n_newton if state is None else int(state[6])    # NS_FACTORIZATIONS


def _timed_steps(sim, snapshot, steps):
    """CPU time [s] of ``steps`` steps from ``snapshot``, Newton iterations per step, step cuts,
    the wall time [s] and factorizations per step."""
    sim.set_state(snapshot)
    n0, r0, f0 = sim.n_newton, sim.n_rejected, factorizations(sim)
    w0, t0 = time.perf_counter(), CLOCK()
    for _ in range(steps):
        sim.step()
    elapsed, wall = CLOCK() - t0, time.perf_counter() - w0
    return (elapsed, (sim.n_newton - n0) / steps, sim.n_rejected - r0, wall,
            (factorizations(sim) - f0) / steps)


def measure_variants(N, kind, steps, repeats, warmup):
    """{variant: dict(t_step [s], newton per step, rejections)} with variants interleaved."""
    runs = {name: _prepared(N, kind, warmup, **opts) for name, opts in VARIANTS.items()}
    best = {name: math.inf for name in runs}
    wall = dict(best)
    info = {}
    for _ in range(repeats):
        for name, (sim, snap) in runs.items():
            elapsed, its, rej, w, fac = _timed_steps(sim, snap, steps)
            best[name] = min(best[name], elapsed)
            wall[name] = min(wall[name], w)
            info[name] = (its, rej, fac)
    return {name: {"t_step": best[name] / steps, "wall_step": wall[name] / steps,
                   "newton": info[name][0], "rejected": info[name][1],
                   "factorizations": info[name][2]} for name in runs}


def fit_exponent(ns, times):
    """p of time ∝ N^p, least squares on log–log."""
    p, _ = np.polyfit(np.log(ns), np.log(times), 1)
    return float(p)


# --- compile time in fresh processes ----------------------------------------------------------
_PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {bench!r})
import rodfmu
from bench_core import flapping_scene
t1 = time.perf_counter()
scene, state = flapping_scene(16, {kind!r})
sim = rodfmu.Simulation(scene, state=state)
t2 = time.perf_counter()
sim.step()
t3 = time.perf_counter()
c3 = time.process_time()
for _ in range(50):
    sim.step()
t4 = time.perf_counter()
print(json.dumps({{"import": t1 - t0, "construct": t2 - t1, "first_step": t3 - t2,
                   "cpu_to_first_step": c3, "step": (t4 - t3) / 50}}))
"""


def compile_times(kind):
    """First-call costs with an empty numba cache, then with that cache (two fresh processes)."""
    code = _PROBE.format(bench=str(HERE), kind=kind)
    out = {}
    with tempfile.TemporaryDirectory(prefix="rodfmu-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "cached"):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                  text=True, check=True)
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
            out[label]["process"] = time.perf_counter() - t0
    return out


# --- profile of one step ----------------------------------------------------------------------
def _best_of(fn, calls, repeats=40):
    """Least CPU time [s] per call of ``fn`` over ``repeats`` loops of ``calls`` calls."""
    fn()
    best = math.inf
    for _ in range(repeats):
        t0 = CLOCK()
        for _ in range(calls):
            fn()
        best = min(best, (CLOCK() - t0) / calls)
    return best


def profile_step(N, kind, steps, warmup, repeats):
    """Per-step time [s] of each kernel of a step and of the Python around them.

    The kernels are called on the state of the benchmark (after ``warmup`` steps)
    through the stepper's public parts (:class:`rodfmu.stepper.Stepper`: ``prepare``
    gives the history, the kick and the end values of a step, ``solve`` is its one
    Newton call), each in a loop of its own, and weighted by how often a step calls them
    (measured over the timed windows): the simplified Newton assembles the Jacobian and
    factors it ``f`` times per step, and does ``k`` iterations, each a solve, of which
    ``k − f`` assemble only the residual. The Python overhead is the measured step minus
    the sum.
    """
    from rodfmu.core.banded import band_lu, band_solve
    from rodfmu.core.diagnostics import load_powers
    from rodfmu.core.discretization import KL, KU, assemble, cell_history

    sim, snap = _prepared(N, kind, warmup)
    window = max(1, steps // 2)          # short windows, many of them: the least disturbed wins
    t_step = min(_timed_steps(sim, snap, window)[0] for _ in range(2 * repeats)) / window
    _, its, _, _, fac = _timed_steps(sim, snap, steps)
    sim.set_state(snap)
    st, m = sim.stepper, sim.model
    coef, _ = st.prepare(sim.y, sim.yd, sim.t, DT)    # history, kick, end values, predictor
    ab, res = np.empty_like(st.ab), np.empty_like(st.res)     # the stepper's factor kept intact
    ipiv, ext = np.empty_like(st.ipiv), np.empty((ab.shape[0], 2), dtype=np.int64)

    def do_assemble(jacobian):
        assemble(st.y_new, sim.y, sim.yd, st.hist, m.par, m.flags, st.fext_new, coef,
                 m.bc_idx, m.bc_val, m.rowscale, m.varscale, res, ab, jacobian)

    do_assemble(True)
    ab0, res0 = ab.copy(), res.copy()

    def do_lu():
        ab[:] = ab0
        band_lu(ab, KL, KU, ipiv, ext)

    def do_solve():
        res[:] = res0
        band_solve(ab, KL, KU, ipiv, res, ext)

    copy_ab = _best_of(lambda: ab.__setitem__(slice(None), ab0), 200)
    copy_res = _best_of(lambda: res.__setitem__(slice(None), res0), 200)
    kern = {
        "cell_history": _best_of(lambda: cell_history(sim.y, sim.yd, st.strain_rates, m.par,
                                                      m.flags, st.fext_n, coef[2], coef[3],
                                                      st.hist), 50),
        "assemble (residual and Jacobian)": _best_of(lambda: do_assemble(True), 20),
        "assemble (residual only)": _best_of(lambda: do_assemble(False), 50),
        "band_lu (with the extents)": _best_of(do_lu, 20) - copy_ab,
    }
    do_lu()
    stored = {"entries": ab0.size, "nonzero before band_lu": int(np.count_nonzero(ab0)),
              "nonzero after band_lu": int(np.count_nonzero(ab)),
              "looped over by band_solve": int(ext.sum()) + ab.shape[0]}
    kern["band_solve (over the extents)"] = _best_of(do_solve, 50) - copy_res
    res[:] = res0
    kern["band_solve (whole band)"] = _best_of(
        lambda: (res.__setitem__(slice(None), res0), band_solve(ab, KL, KU, ipiv, res)), 50) \
        - copy_res
    pw = np.zeros(3)
    kern["load_powers"] = _best_of(lambda: load_powers(sim.y, m.par, m.flags, st.fext_n, pw), 200)

    def do_record():                     # as after a step: the frames are stale
        sim.pose.fresh = False
        sim.record()
    kern["record"] = _best_of(do_record, 200)
    # Python around the kernels: the pieces of Stepper.prepare that are not numba
    kern["applied_force"] = _best_of(lambda: m.applied_force(sim.t, st.fext_n), 200)
    kern["coefficients + end values"] = _best_of(
        lambda: (st.scheme.coefficients(DT), m.set_end_values(sim.t + DT)), 200)
    max_newton = st.max_newton

    def dispatch_only():                 # max_iter = 0: the call returns before any work
        st.max_newton = 0
        st.solve(sim.y, sim.yd, coef)
    kern["Stepper.solve call overhead"] = _best_of(dispatch_only, 500)
    st.max_newton = max_newton
    per_step = {
        "cell_history": kern["cell_history"],
        f"assemble with Jacobian ×{fac:.2g}": fac * kern["assemble (residual and Jacobian)"],
        f"band_lu ×{fac:.2g}": fac * kern["band_lu (with the extents)"],
        f"assemble residual only ×{its - fac:.2g}": (its - fac) * kern["assemble (residual only)"],
        f"band_solve ×{its:.2g}": its * kern["band_solve (over the extents)"],
    }
    per_step["load_powers ×2 (work integrals)"] = 2 * kern["load_powers"]
    per_step["record (outputs + append)"] = kern["record"]
    per_step["applied_force ×2 (kick active)"] = 2 * kern["applied_force"]
    per_step["coefficients, set_end_values"] = kern["coefficients + end values"]
    per_step["remainder: Python glue, Newton's updates and norms, small kernels, cache misses"] = \
        max(0.0, t_step - sum(per_step.values()))
    sim.set_state(snap)
    return {"N": N, "t_step": t_step, "newton": its, "factorizations": fac, "parts": per_step,
            "kernels": kern, "band": stored}


# --- old versus new band LU in one run --------------------------------------------------------
def shadow_package(rev, folder):
    """A copy of rodfmu named ``rodfmu_lu_<rev>`` whose core/banded.py is the one of git ``rev``."""
    name = "rodfmu_lu_" + "".join(ch if ch.isalnum() else "_" for ch in rev)
    dest = Path(folder) / name
    shutil.copytree(REPO / "rodfmu", dest, ignore=shutil.ignore_patterns("__pycache__"))
    old = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:rodfmu/core/banded.py"],
                         capture_output=True, text=True, check=True).stdout
    (dest / "core" / "banded.py").write_text(old)
    sys.path.insert(0, str(folder))
    return importlib.import_module(name)


def compare_lu(rev, kind, ns, steps, repeats, warmup):
    """Steps/s and band_lu time with this tree's band LU and with ``rev``'s, interleaved."""
    from rodfmu.core.banded import band_lu as lu_new
    from rodfmu.core.discretization import KL, KU
    out = []
    with tempfile.TemporaryDirectory(prefix="rodfmu-shadow-") as folder:
        old = shadow_package(rev, folder)
        lu_old = importlib.import_module(old.__name__ + ".core.banded").band_lu
        for N in ns:
            runs = {"new": _prepared(N, kind, warmup), "old": _prepared(N, kind, warmup, pkg=old)}
            best = {k: math.inf for k in runs}
            for _ in range(repeats):
                for k, (sim, snap) in runs.items():
                    best[k] = min(best[k], _timed_steps(sim, snap, steps)[0])
            same = bool(np.array_equal(runs["new"][0].y, runs["old"][0].y))   # same steps done
            sim = runs["new"][0]
            ab0 = sim.stepper.ab.copy()     # the last Jacobian the new run assembled
            lu = {}
            for k, fn in (("new", lu_new), ("old", lu_old)):
                ab, ipiv = ab0.copy(), np.empty(ab0.shape[0], dtype=np.int64)

                def factor():
                    ab[:] = ab0
                    fn(ab, KL, KU, ipiv)
                lu[k] = _best_of(factor, 50)
            out.append({"N": N, "step_new": best["new"] / steps, "step_old": best["old"] / steps,
                        "lu_new": lu["new"], "lu_old": lu["old"], "same_state": same})
            print(f"  N = {N:4d}: step {1e6 * out[-1]['step_old']:8.1f} -> "
                  f"{1e6 * out[-1]['step_new']:8.1f} us, band_lu+copy {1e6 * lu['old']:7.1f} -> "
                  f"{1e6 * lu['new']:7.1f} us", flush=True)
    return out


# --- another revision of the whole package versus this tree, in one run ----------------------
def baseline_package(rev, folder):
    """A copy of git ``rev``'s rodfmu named ``rodfmu_rev_<rev>`` (rodfmu imports itself relatively)."""
    name = "rodfmu_rev_" + "".join(ch if ch.isalnum() else "_" for ch in rev)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "rodfmu"],
                             capture_output=True, check=True).stdout
    import io
    import tarfile
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder)
    (Path(folder) / "rodfmu").rename(Path(folder) / name)
    sys.path.insert(0, str(folder))
    return importlib.import_module(name)


def compare_baseline(rev, kinds, ns, steps, repeats, warmup):
    """Time per step of this tree and of ``rev`` on the same scenes, interleaved."""
    out = []
    with tempfile.TemporaryDirectory(prefix="rodfmu-baseline-") as folder:
        old = baseline_package(rev, folder)
        for kind in kinds:
            for N in ns:
                runs = {"new": _prepared(N, kind, warmup), "old": _prepared(N, kind, warmup, pkg=old)}
                best = {k: math.inf for k in runs}
                its, fac = {}, {}
                for _ in range(repeats):
                    for k, (sim, snap) in runs.items():
                        elapsed, it, _, _, f = _timed_steps(sim, snap, steps)
                        best[k] = min(best[k], elapsed)
                        its[k], fac[k] = it, f
                # the same steps from the same state: how far apart the two solvers' answers are
                scaled = np.max(np.abs(runs["new"][0].y - runs["old"][0].y)
                                / runs["new"][0].model.varscale)
                row = {"scene": kind, "N": N, "step_old": best["old"] / steps,
                       "step_new": best["new"] / steps, "newton_old": its["old"],
                       "newton_new": its["new"], "factor_old": fac["old"],
                       "factor_new": fac["new"], "state_gap": float(scaled)}
                out.append(row)
                print(f"  {kind} N = {N:4d}: {1e6 * row['step_old']:8.1f} us ({its['old']:.2f} Newton, "
                      f"{fac['old']:.2f} LU) -> {1e6 * row['step_new']:8.1f} us ({its['new']:.2f} "
                      f"Newton, {fac['new']:.2f} LU): x{row['step_new'] / row['step_old']:.3f}, "
                      f"state gap {scaled:.1e}", flush=True)
    return out


def _baseline_section(args, report):
    print(f"\n{args.baseline} (old) versus this tree (new), time per step:")
    rows = compare_baseline(args.baseline, ("CF", "FF"), args.ns, args.steps, args.repeats,
                            args.warmup)
    report["baseline"] = {"rev": args.baseline, "rows": rows}
    return [f"## `{args.baseline}` (old) versus this tree (new), one run", "",
            "Steps/s of one core; Newton iterations and Jacobian factorizations per step; the "
            "last column is the largest scaled difference of the two states after the same "
            f"{args.warmup} + {args.steps} steps from the same initial state (the Newton tolerance "
            "is on that scale).", "",
            "| scene | N | old steps/s | new steps/s | new/old speed | Newton/step old | new | "
            "factorizations/step old | new | state gap |",
            "|---|---|---|---|---|---|---|---|---|---|"] + [
        f"| {r['scene']} | {r['N']} | {1 / r['step_old']:.0f} | {1 / r['step_new']:.0f} | "
        f"{r['step_old'] / r['step_new']:.2f} | {r['newton_old']:.2f} | {r['newton_new']:.2f} | "
        f"{r['factor_old']:.2f} | {r['factor_new']:.2f} | {r['state_gap']:.1e} |"
        for r in rows] + [""]


# --- reporting --------------------------------------------------------------------------------
def _machine():
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or "unknown CPU"
    import numba
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} logical CPUs (the step is single-threaded), "
            f"Python {platform.python_version()}, numpy {np.__version__}, "
            f"numba {numba.__version__}, "
            f"load average {load:.2f} at start")


def table_rows(results):
    """Rows of the main table: per N, the full scene and the cost ratio of each effect."""
    rows = []
    for N, res in results.items():
        full = res["full"]
        row = {"N": N, "steps/s": 1.0 / full["t_step"], "wall steps/s": 1.0 / full["wall_step"],
               "us/step": 1e6 * full["t_step"],
               "Newton/step": full["newton"],
               "factorizations/step": full["factorizations"],
               "us/Newton": 1e6 * full["t_step"] / full["newton"]}
        for name in VARIANTS:
            if name != "full":
                row[f"full / {name}"] = full["t_step"] / res[name]["t_step"]
        rows.append(row)
    return rows


def markdown_table(rows, fmt=None):
    keys = list(rows[0])
    fmt = fmt or {}
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = []
        for k in keys:
            v = r[k]
            cells.append(fmt.get(k, "{:.3g}" if isinstance(v, float) else "{}").format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


FMT = {"steps/s": "{:.0f}", "wall steps/s": "{:.0f}", "us/step": "{:.0f}",
       "Newton/step": "{:.2f}", "factorizations/step": "{:.2f}", "us/Newton": "{:.0f}"}


def variant_table(results):
    rows = []
    for name in VARIANTS:
        row = {"variant": name}
        for N, res in results.items():
            row[f"N={N} steps/s"] = 1.0 / res[name]["t_step"]
            row[f"N={N} Newton/step"] = res[name]["newton"]
        rows.append(row)
    return rows


def profile_table(prof):
    total = prof["t_step"]
    rows = [{"part of one step": k, "us": 1e6 * v, "%": 100 * v / total}
            for k, v in prof["parts"].items()]
    rows.append({"part of one step": "measured step", "us": 1e6 * total, "%": 100.0})
    return rows


def save_plot(results, kind, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ns = np.array(list(results))
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for name in VARIANTS:
        t = np.array([results[N][name]["t_step"] for N in ns]) * 1e6
        full = name == "full"
        ax.loglog(ns, t, "o-" if full else ".--", label=name, lw=2 if full else 1)
    t_full = np.array([results[N]["full"]["t_step"] for N in ns]) * 1e6
    i = int(np.argmin(abs(ns - TARGET_N)))
    ax.loglog(ns, t_full[i] * ns / ns[i], "k:", label="slope 1 (linear in N)")
    ax.axhline(1e6 / TARGET_RATE, color="grey", lw=0.8)
    ax.text(ns[0], 1e6 / TARGET_RATE * 1.05, f"{TARGET_RATE:.0f} steps/s", color="grey", fontsize=8)
    ax.set_xticks(ns, [str(n) for n in ns])
    ticks = [v for v in (50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000)
             if 0.7 * t_full.min() <= v <= 1.4 * t_full.max()]
    ax.set_yticks(ticks, [str(v) for v in ticks])
    ax.minorticks_off()
    ax.set_xlabel("N (cells)")
    ax.set_ylabel("CPU time per step [µs] (one core)")
    what = {"CF": "cantilever", "FF": "clamped–clamped"}[kind]
    ax.set_title(f"rodfmu core: 3D flapping {what}, dt = {DT * 1e3:g} ms")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _compile_section(args, report):
    ct = compile_times(args.scene)
    report["compile"] = ct
    rows = [{"process": k, "import [s]": v["import"], "Simulation() [s]": v["construct"],
             "first step [s]": v["first_step"], "CPU to first step [s]": v["cpu_to_first_step"],
             "later steps [ms]": 1e3 * v["step"], "whole process [s]": v["process"]}
            for k, v in ct.items()]
    tab = markdown_table(rows)
    print("\nFirst call, N = 16, fresh processes (numba cache empty, then filled):\n" + tab)
    return ["## First call (compilation) and cache hits", "",
            "Fresh processes with `NUMBA_CACHE_DIR` set to an empty folder (cold: numba compiles "
            "every kernel), then to the same folder again (cached: kernels load from the cache). "
            "Run time is separate: later steps. Wall-clock seconds, and the CPU seconds of the "
            "process up to the end of its first step.", "", tab, ""]


def _speed_section(args, report):
    results = {}
    for N in args.ns:
        print(f"N = {N} ...", flush=True)
        results[N] = measure_variants(N, args.scene, args.steps, args.repeats, args.warmup)
    report["results"] = {str(k): v for k, v in results.items()}
    rows = table_rows(results)
    ns = np.array(list(results))
    t_full = np.array([results[N]["full"]["t_step"] for N in ns])
    fits = {"all N": fit_exponent(ns, t_full)}
    if (ns >= 64).sum() >= 2:
        fits["N ≥ 64"] = fit_exponent(ns[ns >= 64], t_full[ns >= 64])
    report["exponent"] = fits
    fmt = dict(FMT, **{k: "{:.2f}" for k in rows[0] if k.startswith("full /")})
    tab = markdown_table(rows, fmt)
    fit_line = ("Time per step ∝ " + ", ".join(f"N^{p:.2f} ({k})" for k, p in fits.items())
                + ", least squares on log–log.")
    print("\n" + tab + "\n\n" + fit_line)
    md = ["## Steps per second and the cost of each effect", "",
          "`full / X` is the time per step of the full scene over that of the scene with X "
          "(1.25 = X costs 25 % of the reduced scene's time). Newton iterations differ between "
          "variants when the dynamics differ (drag, rotary inertia); `us/Newton` is per "
          "iteration.", "", tab, "", fit_line, ""]
    if TARGET_N in results:
        rate = 1.0 / results[TARGET_N]["full"]["t_step"]
        line = (f"N = {TARGET_N}: {rate:.0f} steps/s, "
                f"{'meets' if rate >= TARGET_RATE else 'misses'} the target of "
                f"{TARGET_RATE:.0f} steps/s on one core.")
        print(line)
        report["target"] = {"N": TARGET_N, "steps_per_s": rate, "met": rate >= TARGET_RATE}
        md += [line, ""]
    vt = variant_table(results)
    md += ["Every variant (steps/s and Newton iterations per step):", "",
           markdown_table(vt, {k: "{:.0f}" if k.endswith("steps/s") else "{:.2f}"
                               for k in vt[0] if k != "variant"}), "",
           f"![time per step]({RESULT_STEM[args.scene]}.png)", ""]
    save_plot(results, args.scene, (args.out / RESULT_STEM[args.scene]).with_suffix(".png"))
    return md


def _profile_section(args, report):
    md = ["## Where the time of one step goes", ""]
    report["profile"] = []
    for N in sorted({n for n in (TARGET_N, max(args.ns)) if n in args.ns}):
        prof = profile_step(N, args.scene, args.steps, args.warmup, args.repeats)
        report["profile"].append(prof)
        tab = markdown_table(profile_table(prof), {"us": "{:.1f}", "%": "{:.0f}"})
        calls = markdown_table([{"call": k, "us": 1e6 * v} for k, v in prof["kernels"].items()],
                               {"us": "{:.1f}"})
        print(f"\nProfile, N = {N} (full scene, {prof['newton']:.2f} Newton iterations and "
              f"{prof['factorizations']:.2f} factorizations per step):\n"
              + tab + "\n" + calls)
        band = ", ".join(f"{k} {v}" for k, v in prof["band"].items())
        print("band storage: " + band)
        md += [f"N = {N}, full scene, {prof['newton']:.2f} Newton iterations and "
               f"{prof['factorizations']:.2f} factorizations per step; kernels "
               "timed one by one on the benchmark's state, the remainder is the measured step "
               "minus their sum:", "", tab, "", "Time per call:", "", calls, "",
               f"Band storage of the Jacobian: {band}.", ""]
    return md


def _lu_section(args, report):
    print(f"\nBand LU of {args.lu_from} (old) versus this tree (new), full scene:")
    cmp_rows = compare_lu(args.lu_from, args.scene, args.ns, args.steps, args.repeats,
                          args.warmup)
    report["lu_compare"] = {"rev": args.lu_from, "rows": cmp_rows}
    rows = [{"N": r["N"], "old steps/s": 1 / r["step_old"], "new steps/s": 1 / r["step_new"],
             "step speedup": r["step_old"] / r["step_new"],
             "old band_lu [us]": 1e6 * r["lu_old"], "new band_lu [us]": 1e6 * r["lu_new"],
             "band_lu speedup": r["lu_old"] / r["lu_new"],
             "final states bitwise equal": r["same_state"]} for r in cmp_rows]
    tab = markdown_table(rows, {"old steps/s": "{:.0f}", "new steps/s": "{:.0f}",
                                "old band_lu [us]": "{:.1f}", "new band_lu [us]": "{:.1f}",
                                "step speedup": "{:.2f}", "band_lu speedup": "{:.2f}"})
    print(tab)
    return [f"## Band LU: `{args.lu_from}` (old) versus this tree (new), one run", "",
            "Same scene, same steps, the two interleaved; band_lu timed on the same Jacobian "
            "(including a copy of the band, as a Newton iteration has it). The last column "
            "compares the states the two reach after the same steps.", "", tab, ""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="CF", choices=("CF", "FF"))
    ap.add_argument("--ns", type=int, nargs="+", default=list(NS))
    ap.add_argument("--steps", type=int, default=100, help="timed steps per repetition")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=100, help="steps before the timed window")
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    ap.add_argument("--profile", action="store_true", help="per-kernel breakdown of one step")
    ap.add_argument("--no-compile", action="store_true", help="skip the fresh-process probes")
    ap.add_argument("--lu-from", metavar="REV", help="also time the band LU of git revision REV")
    ap.add_argument("--baseline", metavar="REV",
                    help="also time the whole package of git revision REV on the CF and FF scenes")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.repeats, args.warmup = 60, 2, 20
    args.out.mkdir(parents=True, exist_ok=True)
    machine = _machine()
    print(machine, flush=True)
    report = {"machine": machine, "scene": args.scene, "steps": args.steps,
              "repeats": args.repeats, "warmup": args.warmup, "dt": DT}
    command = " ".join(["benchmarks/bench_core.py"] + list(sys.argv[1:] if argv is None else argv))
    md = [f"# Core benchmark ({args.scene} scene)", "", f"Command: `.venv/bin/python {command}`",
          "", f"Machine: {machine}.", "",
          f"Scene: {SCENE_TEXT[args.scene]} (`flapping_scene`); dt = {DT * 1e3:g} ms, "
          f"{args.steps} timed steps after {args.warmup}, best of {args.repeats} interleaved "
          "repetitions, CPU time of the benchmark thread.", ""]
    if not args.no_compile:
        md += _compile_section(args, report)
    md += _speed_section(args, report)
    if args.profile:
        md += _profile_section(args, report)
    if args.lu_from:
        md += _lu_section(args, report)
    if args.baseline:
        md += _baseline_section(args, report)
    stem = args.out / RESULT_STEM[args.scene]
    stem.with_suffix(".md").write_text("\n".join(md))
    stem.with_suffix(".json").write_text(json.dumps(report, indent=1, default=float))
    print(f"\nwrote {stem}.md, .png, .json")


if __name__ == "__main__":
    main()
