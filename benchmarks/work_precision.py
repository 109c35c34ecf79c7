"""Work–precision diagrams (issue 5): what accuracy costs in time.

Three scenes, each measured in one invocation (ratios within one run):

* ``flapping``: clamped–clamped (FF) planar base state of slack 0.3, follower force
  F = 25 N/m ≈ 2 F_cr, Morison drag, an in-plane kick of 0.01 N/m over 0.5 s; quantities
  read over the window [15, 25] s on the flapping limit cycle. F_cr ≈ 12.4 N/m was bracketed
  with the time stepper (N = 24, dt = 0.01 s, ρ∞ = 1, same kick, 30–40 s): the kick decays at
  F = 12.25 N/m (envelope rate −0.06 1/s) and grows into flapping at F = 12.5 N/m.
  The PyElastica peer (:mod:`pyelastica_peer`) runs the same scene in the same invocation.
* ``swirling``: twisted FF base state at slack 0.62, A = 0.8, F = 1 N/m, Morison drag,
  no kick; window [20, 120] s (about six swirl periods).

Every run starts from the base state at rest with ``rates=None`` (a backward-Euler first
step; see :func:`measure`).
* ``static``: the planar FF base state at slack 0.3 against the exact elastica
  (P L²/EI = 16 K(m)², slack = 2(1 − E(m)/K(m)), M0 = 2 EI λ √m, E_B = 8 EI λ (E − (1 − m) K),
  λ = 4K/L); work = the time of ``base_state(..., cache=None)``.

Errors are relative, in quantities users read: the flapping frequency (zero crossings of
the mid-span x, :func:`rodfmu.analysis.dominant_frequency`), the RMS of the clamp moment
M0_y, the mean bending energy and the mean clamp force F0_z (flapping); the swirl frequency
(of the clamp moment M0_x, which turns with the shape), the mean |ω3| at mid-span, the mean
twist energy and the mean clamp torque |M0_z| (swirling). Means and RMS are Hann-weighted
over the window, so that a partial cycle at its ends does not leak into them.

Curves: N at a fixed fine dt (space error against the Richardson extrapolation of the two
finest N), N at a fixed coarse dt, fixed dt at N = 32 for ρ∞ ∈ {0, 0.5, 1} and the PI
controller for several rtol (time error against the Richardson extrapolation dt → 0 at
N = 32). Work is CPU seconds per simulated second of this (single-threaded) process; on a
shared machine wall time adds other processes' time, so it is reported next to it. For the
user table, the cheapest (N, dt) and (N, rtol) whose space-error bound plus time-error bound
is within the target are picked from the curves, then run and measured against the full
reference.

Run (from the repository root)::

    nice .venv/bin/python benchmarks/work_precision.py --scene flapping   # ≈ 12 min, with PyElastica
    nice .venv/bin/python benchmarks/work_precision.py --scene swirling   # ≈ 8 min
    nice .venv/bin/python benchmarks/work_precision.py --scene static     # 0.5–4 min
    nice .venv/bin/python benchmarks/work_precision.py --scene flapping --quick   # smoke run
    nice .venv/bin/python benchmarks/work_precision.py --scene flapping --midpoint  # 2–5 min

Writes work_precision_<scene>.{md,json} into -o/--out (default results/benchmarks in the current
folder) and wp_<scene>.png into --img (default the same; --img docs/img: the committed figures).
``--midpoint`` runs only the implicit midpoint scheme's dt curve at N = 32 beside
generalized-α ρ∞ = 0.5 and 1 (:func:`midpoint_scene`; ..._<scene>_midpoint.md, no figure).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Simulation, SolverError
from rodfmu.analysis import NoOscillationError, dominant_frequency
from rodfmu.base_state import base_state

HERE = Path(__file__).resolve().parent
RESULTS = Path("results") / "benchmarks"   # in the current folder (-o/--out: elsewhere)
IMG = RESULTS                         # the figures' folder (--img docs/img: the committed ones)
TARGETS = (1e-2, 1e-3, 1e-4)          # relative frequency errors of the user table
RHOS = (0.0, 0.5, 1.0)
N_TIME = 32                           # N of the time-error curves
SAMPLE_DT = 0.005                     # [s] even grid the window statistics are taken on


@dataclass(frozen=True)
class SceneSpec:
    """One benchmark scene: base state, loads, window, and the grids of the curves."""
    name: str
    slack: float
    F: float                       # [N/m]
    kick: float                    # [N/m], in plane
    t_end: float                   # [s]
    window: tuple                  # [s] quantities are read over window[0] ≤ t ≤ t_end
    n_fine_dt: tuple               # N of the space-error curve
    dt_fine: float                 # [s] its step
    n_coarse_dt: tuple             # N of the cheap curve
    dt_coarse: float               # [s]
    dts: tuple                     # [s] fixed-dt curve at N_TIME
    dt_ref: tuple                  # [s] two steps for the dt → 0 Richardson reference
    rtols: tuple
    quantities: tuple              # (key, label) pairs; the first is the frequency
    snapshot_at: float = None      # [s] keep the finest run's state here (PyElastica start)
    order_ns: tuple = ()           # three N of the space curve for the observed order


FLAPPING = SceneSpec(
    "flapping", 0.3, 25.0, 0.01, 25.0, (15.0, 25.0),
    n_fine_dt=(12, 16, 24, 32, 48, 64, 96, 128, 256), dt_fine=0.005,
    n_coarse_dt=(8, 12, 16, 24, 32, 48, 64), dt_coarse=0.02,
    dts=(0.04, 0.02, 0.01, 0.005, 0.0025), dt_ref=(0.00125, 0.000625),
    rtols=(1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5),
    quantities=(("omega", "flapping frequency"), ("M0y_rms", "RMS clamp moment M0_y"),
                ("E_bend", "mean bending energy"), ("F0z", "mean clamp force F0_z")),
    snapshot_at=15.0, order_ns=(64, 128, 256))
SWIRLING = SceneSpec(
    "swirling", 0.62, 1.0, 0.0, 120.0, (20.0, 120.0),
    n_fine_dt=(16, 24, 32, 48, 64, 96, 128, 192, 256, 384), dt_fine=0.02,
    n_coarse_dt=(16, 24, 32, 48, 64, 96), dt_coarse=0.1,
    dts=(0.2, 0.1, 0.05, 0.025, 0.0125), dt_ref=(0.00625, 0.003125),
    rtols=(1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6),
    quantities=(("omega", "swirl frequency (of M0_x)"), ("w3", "mean |ω3| at mid-span"),
                ("E_twist", "mean twist energy"), ("M0z", "mean clamp torque |M0_z|")),
    order_ns=(96, 192, 384))
SCENES = {"flapping": FLAPPING, "swirling": SWIRLING}


@dataclass
class Run:
    """One measured configuration: its label, cost and the quantities it produced."""
    curve: str
    N: int
    dt: float
    rho_inf: float = 0.5
    rtol: float = None
    cpu: float = math.nan          # [s] process CPU time of the integration
    wall: float = math.nan         # [s]
    sim_time: float = math.nan     # [s] simulated
    steps: int = 0
    newton: int = 0
    rejected: int = 0
    ee_drift: float = math.nan     # [m] change of the end-to-end distance over the run
    values: dict = field(default_factory=dict)
    failure: str = ""
    scheme: str = "generalized-alpha"   # Numerics.scheme ('midpoint' ignores rho_inf)

    @property
    def cpu_per_s(self) -> float:
        return self.cpu / self.sim_time

    @property
    def wall_per_s(self) -> float:
        return self.wall / self.sim_time

    def label(self) -> str:
        ctl = f"PI rtol={self.rtol:g}" if self.rtol is not None else f"dt={self.dt:g}"
        if self.scheme == "midpoint":
            return f"N={self.N} {ctl} midpoint"
        return f"N={self.N} {ctl} ρ∞={self.rho_inf:g}"


# --- window statistics ----------------------------------------------------------------------
def _on_grid(t, x, t0, t1):
    """x linearly interpolated on an even grid of SAMPLE_DT over [t0, t1]."""
    tg = np.arange(t0, t1 + 1e-9, SAMPLE_DT)
    return tg, np.interp(tg, t, x)


def hann_mean(t, x, t0, t1, power=1):
    """Hann-weighted mean of x**power over [t0, t1] (partial cycles at the ends barely count)."""
    tg, xg = _on_grid(t, x, t0, t1)
    w = np.hanning(tg.size)
    return float(np.sum(w * xg ** power) / np.sum(w))


def frequency(t, x, t0):
    """dominant_frequency's ω after t0; if the amplitude has not settled to its default 2 %,
    once more with 10 % (slowly drifting cycles still have a well-defined period); else nan."""
    for settle in (0.02, 0.1):
        try:
            return dominant_frequency(t, x, t_start=t0, settle_rtol=settle).omega
        except NoOscillationError:
            pass
    return math.nan


def flapping_values(res, spec):
    t, (a, b) = res["t"], (spec.window[0], spec.t_end)
    return {"omega": frequency(t, res["r_mid"][:, 0], a),
            "M0y_rms": math.sqrt(hann_mean(t, res["M0"][:, 1], a, b, power=2)),
            "E_bend": hann_mean(t, res["E_bend"], a, b),
            "F0z": hann_mean(t, res["F0"][:, 2], a, b)}


def swirling_values(res, spec):
    """Absolute values: the handedness of the swirl is a broken symmetry (it differs with N)."""
    t, (a, b) = res["t"], (spec.window[0], spec.t_end)
    return {"omega": frequency(t, res["M0"][:, 0], a),
            "w3": abs(hann_mean(t, res["omega3_mid"], a, b)),
            "E_twist": hann_mean(t, res["E_twist"], a, b),
            "M0z": abs(hann_mean(t, res["M0"][:, 2], a, b))}


VALUES = {"flapping": flapping_values, "swirling": swirling_values}


# --- one run --------------------------------------------------------------------------------
def _numerics(N, dt, rho_inf, rtol, scheme="generalized-alpha"):
    if rtol is None:
        return Numerics(N=N, dt=dt, rho_inf=rho_inf, scheme=scheme)
    return Numerics(N=N, dt=dt, rho_inf=rho_inf, controller="pi", rtol=rtol, atol=rtol)


def measure(spec: SceneSpec, run: Run, snapshot: dict = None) -> Run:
    """Integrate the scene for ``run``'s numerics; fill cost, drift and the quantities in.
    If ``snapshot`` is a dict, the state at ``spec.snapshot_at`` is stored in it."""
    bs = base_state("FF", spec.slack, rod=Rod(A=0.8), N=run.N)
    sc = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=spec.F),
                  perturbation=Perturbation(amplitude=spec.kick, plane="in"),
                  numerics=_numerics(run.N, run.dt, run.rho_inf, run.rtol, run.scheme),
                  outputs=Outputs(energies=True, end_loads=True, omega3_mid=True),
                  t_end=spec.t_end)
    # rates=None: the first step is backward Euler, which makes the rates consistent with the
    # loads switched on at t = 0. With rates = 0 the PI controller's error estimate sees the
    # inconsistent start: ~2200 steps in the first second at rtol 1e-3 (835 with None), and
    # rtol ≤ 3e-5 fails at t = 1e-3 s ("the local error test failed", N = 32).
    sim = Simulation(sc, state=bs.state, rates=None)
    ee0 = np.linalg.norm(np.diff(sim.centerline()[[0, -1]], axis=0))
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        if snapshot is not None:
            sim.advance_to(spec.snapshot_at)
            snapshot.update(t=sim.t, y=sim.y.copy(), quaternions=sim.frames(),
                            centerline=sim.centerline(), L=sc.rod.L, scene=sc)
        sim.advance_to(spec.t_end)
    except SolverError as err:
        run.failure = str(err).split(". Try")[0]
    run.cpu, run.wall = time.process_time() - c0, time.perf_counter() - w0
    run.sim_time = sim.t
    run.steps, run.newton, run.rejected = sim.n_steps, sim.n_newton, sim.n_rejected
    run.ee_drift = float(np.linalg.norm(np.diff(sim.centerline()[[0, -1]], axis=0)) - ee0)
    if not run.failure:
        run.values = VALUES[spec.name](sim.results, spec)
    return run


def log(msg):
    print(msg, flush=True)


def measure_all(spec, runs, snapshot=None):
    for r in runs:
        measure(spec, r, snapshot if (snapshot is not None and r is runs[-1]) else None)
        vals = " ".join(f"{k}={v:.8g}" for k, v in r.values.items())
        log(f"  {r.curve:>12} {r.label():<28} cpu/s={r.cpu_per_s:8.3f} wall/s={r.wall_per_s:8.3f} "
            f"steps={r.steps} newton={r.newton} rej={r.rejected} ΔLee={r.ee_drift:+.2e} "
            f"{vals} {r.failure}")
    return runs


# --- references and errors ------------------------------------------------------------------
def richardson(coarse: dict, fine: dict, ratio: float, order: float = 2.0) -> dict:
    """Second-order Richardson extrapolation of each quantity from two refinements."""
    k = ratio ** order
    return {q: fine[q] + (fine[q] - coarse[q]) / (k - 1.0) for q in fine}


def cost_at_error(err: float, fixed) -> tuple:
    """(steps, CPU s) of the fixed-step curve ``fixed`` — (error, steps, CPU s) per run — at
    the error ``err``, interpolated log–log; None outside the curve."""
    fixed = sorted(fixed)
    le = np.log([f[0] for f in fixed])
    if not le[0] <= math.log(err) <= le[-1]:
        return None
    return tuple(math.exp(np.interp(math.log(err), le, np.log([f[k] for f in fixed])))
                 for k in (1, 2))


def observed_order(runs) -> dict:
    """p of error ∝ N^−p from the last three runs of a curve (any refinement ratios):
    (q1 − q2)/(q2 − q3) = (N1^−p − N2^−p)/(N2^−p − N3^−p); nan where that has no root."""
    from scipy.optimize import brentq
    (n1, a), (n2, b), (n3, c) = [(r.N, r.values) for r in runs[-3:]]
    out = {}
    for q in c:
        ratio = (a[q] - b[q]) / (b[q] - c[q]) if b[q] != c[q] else math.nan

        def g(p):
            return (n1 ** -p - n2 ** -p) / (n2 ** -p - n3 ** -p) - ratio
        try:
            out[q] = brentq(g, 0.05, 8.0)
        except ValueError:
            out[q] = math.nan
    return out


def rel_err(values: dict, ref: dict) -> dict:
    return {q: abs(values.get(q, math.nan) / ref[q] - 1.0) for q in ref}


# --- table: which N, dt, rtol for a target error --------------------------------------------
def envelope(runs, errs, key, finest_first):
    """{key value: the largest error of this run and of every finer one} (a safe bound when
    the error is not monotone); failed runs are left out."""
    out, worst = {}, 0.0
    for r, e in sorted(zip(runs, errs), key=lambda p: getattr(p[0], key), reverse=finest_first):
        if np.isfinite(e):
            worst = max(worst, e)
            out[getattr(r, key)] = worst
    return out


def cheapest_pair(space_env, time_env, cost, target):
    """(N, dt or rtol, bound) of least predicted cost with space + time error bound ≤ target."""
    best = None
    for n, en in space_env.items():
        for x, et in time_env.items():
            if en + et <= target and (best is None or cost(n, x) < cost(*best[:2])):
                best = (n, x, en + et)
    return best


# --- output ---------------------------------------------------------------------------------
def fmt(x, spec=".2e"):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def runs_table(spec, runs, errors, title):
    qs = [q for q, _ in spec.quantities]
    head = ("| curve | configuration | CPU s / sim s | wall s / sim s | steps | Newton | rejected | "
            "ΔL_ee [m] | " + " | ".join(f"err {q}" for q in qs) + " |")
    lines = [f"### {title}", "", head, "|" + "---|" * (8 + len(qs))]
    for r, e in zip(runs, errors):
        lines.append(f"| {r.curve} | {r.label()} | {r.cpu_per_s:.3f} | {r.wall_per_s:.3f} | {r.steps} | "
                     f"{r.newton} | {r.rejected} | {r.ee_drift:+.1e} | "
                     + " | ".join(fmt(e[q]) for q in qs) + (f" | {r.failure}" if r.failure else " |"))
    return lines


def plot(spec, groups, path, peer=None):
    """One panel per quantity: relative error against CPU seconds per simulated second."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    qs = spec.quantities
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    for ax, (q, label) in zip(axes.flat, qs):
        for name, runs, errs, style in groups:
            pts = [(r.cpu_per_s, e[q]) for r, e in zip(runs, errs) if e[q] > 0 and np.isfinite(e[q])]
            if pts:
                x, y = zip(*pts)
                ax.loglog(x, y, style, label=name, ms=4)
        if peer and q == "omega":
            for lab, cost, err in peer:
                ax.loglog([cost], [err], "k*", ms=9)
                ax.annotate(lab, (cost, err), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("CPU s per simulated s")
        ax.set_ylabel("relative error")
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"work–precision, {spec.name} scene (benchmarks/work_precision.py --scene {spec.name})",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- the dynamic scenes ---------------------------------------------------------------------
def quick(spec: SceneSpec) -> SceneSpec:
    from dataclasses import replace
    return replace(spec, n_fine_dt=spec.n_fine_dt[:2] + spec.n_fine_dt[3:4],
                   n_coarse_dt=spec.n_coarse_dt[:2], dts=spec.dts[:2],
                   dt_ref=tuple(4 * d for d in spec.dt_ref), rtols=spec.rtols[:2])


def warm_up(spec):
    """Load numba's compiled kernels (both controllers) before anything is timed."""
    from dataclasses import replace
    short = replace(spec, t_end=0.05)
    for rtol in (None, 1e-3):
        r = Run("warm-up", spec.n_fine_dt[0], 0.01, 0.5, rtol)
        bs = base_state("FF", spec.slack, rod=Rod(A=0.8), N=r.N)
        sc = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=spec.F),
                      numerics=_numerics(r.N, r.dt, r.rho_inf, r.rtol), t_end=short.t_end)
        Simulation(sc, state=bs.state, rates=None).run()


def dynamic_scene(spec: SceneSpec, args) -> dict:
    snap = {} if spec.snapshot_at is not None and args.peer else None
    warm_up(spec)
    log(f"[{spec.name}] space curve, dt = {spec.dt_fine:g} s (the last two N give the reference)")
    space = measure_all(spec, [Run("N, fine dt", n, spec.dt_fine) for n in spec.n_fine_dt], snap)
    ref = richardson(space[-2].values, space[-1].values, space[-1].N / space[-2].N)
    order_n = observed_order([r for r in space if r.N in spec.order_ns] or space)
    log(f"  reference {ref}  observed order in N {order_n}")
    log(f"[{spec.name}] coarse-dt curve, dt = {spec.dt_coarse:g} s")
    coarse = measure_all(spec, [Run("N, coarse dt", n, spec.dt_coarse) for n in spec.n_coarse_dt])
    log(f"[{spec.name}] time reference at N = {N_TIME}: dt = {spec.dt_ref}")
    tref_runs = measure_all(spec, [Run("dt ref", N_TIME, d) for d in spec.dt_ref])
    tref = richardson(tref_runs[0].values, tref_runs[1].values, spec.dt_ref[0] / spec.dt_ref[1])
    log(f"[{spec.name}] fixed dt at N = {N_TIME}, ρ∞ = {RHOS}")
    fixed = {rho: measure_all(spec, [Run(f"dt, ρ∞={rho:g}", N_TIME, d, rho) for d in spec.dts])
             for rho in RHOS}
    log(f"[{spec.name}] PI controller at N = {N_TIME}, rtol = atol = {spec.rtols}")
    pi = measure_all(spec, [Run("PI", N_TIME, 1e-3, 0.5, rt) for rt in spec.rtols])
    out = {"spec": spec, "space": space, "ref": ref, "order_n": order_n, "coarse": coarse,
           "tref_runs": tref_runs, "tref": tref, "fixed": fixed, "pi": pi}
    out["table"] = user_table(spec, out)
    if snap:
        out["peer"] = peer_runs(spec, snap, ref, args)
    return out


def user_table(spec, d) -> list:
    """For each target: the (N, dt) and (N, rtol) of least predicted cost whose space-error
    bound (N curve) plus time-error bound (dt or rtol curve at N_TIME) is ≤ the target; both
    are then measured against the full reference. Predicted cost: steps ∝ 1/dt, cost per
    step from the N curve (and, for PI, the PI run's cost relative to fixed dt_fine at N_TIME)."""
    cands = d["space"][:-1]                          # the finest N is in the reference itself
    space_env = envelope(cands, [rel_err(r.values, d["ref"])["omega"] for r in cands], "N", True)
    dt_env = envelope(d["fixed"][0.5], [rel_err(r.values, d["tref"])["omega"] for r in d["fixed"][0.5]],
                      "dt", False)
    pi_env = envelope(d["pi"], [rel_err(r.values, d["tref"])["omega"] for r in d["pi"]], "rtol", False)
    per_n = {r.N: r.cpu_per_s for r in cands}
    at_ntime = per_n.get(N_TIME, math.nan)
    pi_cost = {r.rtol: r.cpu_per_s for r in d["pi"]}
    rows = []
    for target in TARGETS:
        row = {"target": target}
        fixed = cheapest_pair(space_env, dt_env, lambda n, dt: per_n[n] * spec.dt_fine / dt, target)
        pi = cheapest_pair(space_env, pi_env, lambda n, rt: per_n[n] / at_ntime * pi_cost[rt], target)
        if fixed:
            row.update(N=fixed[0], dt=fixed[1], bound=fixed[2])
            log(f"[{spec.name}] table, target {target:g}: N = {fixed[0]}, dt = {fixed[1]:g} (bound {fixed[2]:.2e})")
            row["fixed"] = measure_all(spec, [Run(f"table {target:g}", fixed[0], fixed[1])])[0]
        if pi:
            row.update(N_pi=pi[0], rtol=pi[1], bound_pi=pi[2])
            log(f"[{spec.name}] table, target {target:g}: N = {pi[0]}, PI rtol = {pi[1]:g} (bound {pi[2]:.2e})")
            row["pi"] = measure_all(spec, [Run(f"table {target:g}", pi[0], 1e-3, 0.5, pi[1])])[0]
        rows.append(row)
    return rows


def peer_runs(spec, snap, ref, args) -> list:
    """PyElastica on the same scene from the reference state at ``spec.snapshot_at``."""
    import pyelastica_peer as pe
    sc = snap.pop("scene")
    configs = [(16, 0.01), (32, 0.01), (64, 0.01), (32, 0.1)] if not args.quick else [(16, 0.01)]
    out = []
    for n, stiff in configs:
        est = pe.stiff_dt_estimate(sc.rod, stiff)
        dt_ok, dt_bad, probes = pe.largest_stable_dt(snap, sc, n, stiff, 0.5 * est, est)
        dt = 0.9 * dt_ok
        res = pe.run(snap, sc, n, stiff, dt, spec.t_end)
        if not res["stable"]:
            dt *= 0.7
            res = pe.run(snap, sc, n, stiff, dt, spec.t_end)
        om = frequency(res["t"], res["x_mid"], spec.window[0]) if res["stable"] else math.nan
        row = {"n_elems": n, "stiffness": stiff, "dt_stable": dt_ok, "dt_unstable": dt_bad,
               "dt": dt, "steps": res["steps"], "cpu": res["cpu"], "wall": res["wall"],
               "sim_time": spec.t_end - snap["t"], "omega": om, "err": abs(om / ref["omega"] - 1),
               "us_per_step": 1e6 * res["cpu"] / res["steps"], "stable": res["stable"]}
        log(f"  PyElastica n={n} stiffness×{stiff:g}: dt stable {dt_ok:.3g} (unstable {dt_bad:.3g}), "
            f"run dt {dt:.3g}, {row['us_per_step']:.0f} µs/step, CPU/s {row['cpu'] / row['sim_time']:.1f}, "
            f"ω = {om:.7g}, error {row['err']:.2e}")
        out.append(row)
    if not args.quick:
        # The real section (stiffness × 1): only its stable step and cost per step (a 10 s run
        # would take ≈ 3.5 min of CPU); its extensibility error is below that of ×0.01 and ×0.1.
        est = pe.stiff_dt_estimate(sc.rod, 1.0)
        dt_ok, dt_bad, probes = pe.largest_stable_dt(snap, sc, 32, 1.0, 0.5 * est, est,
                                                     probe_time=0.02)
        us = 1e6 * min(p[2] for p in probes)
        out.append({"n_elems": 32, "stiffness": 1.0, "dt_stable": dt_ok, "dt_unstable": dt_bad,
                    "dt": dt_ok, "us_per_step": us, "omega": math.nan, "err": math.nan,
                    "cpu": math.nan, "sim_time": math.nan, "cost_estimate": us * 1e-6 / (0.9 * dt_ok)})
        log(f"  PyElastica n=32 stiffness×1: dt stable {dt_ok:.3g} (unstable {dt_bad:.3g}), "
            f"{us:.0f} µs/step → ≈ {us * 1e-6 / (0.9 * dt_ok):.0f} CPU s per simulated s at 0.9×")
    return out


def midpoint_scene(spec: SceneSpec) -> list:
    """The midpoint scheme's rows: its fixed-dt curve at N_TIME next to generalized-α
    (ρ∞ = 0.5 and 1) on the same steps, in one invocation (cost ratios are within one run).
    Time errors against the dt → 0 Richardson reference of each scheme (dt_ref): both
    integrate the same semi-discrete system, so the two references must agree (their gap is
    printed), and each curve is measured against both. No PyElastica, no N curves."""
    warm_up(spec)
    log(f"[{spec.name}] midpoint rows at N = {N_TIME}, dt = {spec.dts}, references dt = {spec.dt_ref}")
    refs = {}
    for scheme in ("generalized-alpha", "midpoint"):
        pair = measure_all(spec, [Run("dt ref", N_TIME, d, 0.5, scheme=scheme) for d in spec.dt_ref])
        refs[scheme] = richardson(pair[0].values, pair[1].values, spec.dt_ref[0] / spec.dt_ref[1])
    gap = rel_err(refs["midpoint"], refs["generalized-alpha"])
    curves = [("midpoint", 1.0)] + [("generalized-alpha", rho) for rho in (0.5, 1.0)]
    runs = []
    for scheme, rho in curves:
        name = "dt, midpoint" if scheme == "midpoint" else f"dt, ρ∞={rho:g}"
        runs += measure_all(spec, [Run(name, N_TIME, d, rho, scheme=scheme) for d in spec.dts])
    lines = [f"## Midpoint scheme: {spec.name}", "",
             f"Command: `nice .venv/bin/python benchmarks/work_precision.py --scene {spec.name} "
             "--midpoint`", "",
             "dt → 0 references at N = {} (Richardson, dt = {}): generalized-α ρ∞ = 0.5: {}; "
             "midpoint: {}; relative gap: {}".format(
                 N_TIME, spec.dt_ref,
                 ", ".join(f"{q} = {v:.8g}" for q, v in refs["generalized-alpha"].items()),
                 ", ".join(f"{q} = {v:.8g}" for q, v in refs["midpoint"].items()),
                 ", ".join(f"{q} {v:.1e}" for q, v in gap.items())), ""]
    for scheme in ("generalized-alpha", "midpoint"):
        ref = refs[scheme]
        label = "generalized-α ρ∞ = 0.5" if scheme == "generalized-alpha" else "midpoint"
        lines += runs_table(spec, runs, [rel_err(r.values, ref) for r in runs],
                            f"time error at N = {N_TIME} against the {label} reference") + [""]
    return lines


def all_rodfmu_runs(d):
    runs = d["space"] + d["coarse"] + d["tref_runs"] + sum(d["fixed"].values(), []) + d["pi"]
    for row in d["table"]:
        runs += [row[k] for k in ("fixed", "pi") if k in row]
    return runs


def cheapest_at(d, err):
    """The cheapest rodfmu run of this invocation whose frequency error is ≤ err."""
    best = None
    for r in all_rodfmu_runs(d):
        if not r.failure and rel_err(r.values, d["ref"])["omega"] <= err:
            if best is None or r.cpu_per_s < best.cpu_per_s:
                best = r
    return best


def report_dynamic(d, args):
    spec = d["spec"]
    ref, tref = d["ref"], d["tref"]
    lines = [f"## Work–precision: {spec.name}", "",
             f"Command: `nice .venv/bin/python benchmarks/work_precision.py --scene {spec.name}"
             + (" --quick" if args.quick else "") + "`", "",
             f"Window [{spec.window[0]:g}, {spec.t_end:g}] s. Space reference (Richardson, N = "
             f"{d['space'][-2].N} and {d['space'][-1].N}, dt = {spec.dt_fine:g} s): "
             + ", ".join(f"{q} = {v:.8g}" for q, v in ref.items()),
             "Observed order in N: " + ", ".join(f"{q} {v:.2f}" for q, v in d["order_n"].items()),
             f"Time reference at N = {N_TIME} (Richardson, dt = {spec.dt_ref}): "
             + ", ".join(f"{q} = {v:.8g}" for q, v in tref.items()), ""]
    groups = [("N, dt fine: space error", d["space"][:-1], [rel_err(r.values, ref) for r in d["space"][:-1]], "o-"),
              (f"N, dt = {spec.dt_coarse:g}: total error", d["coarse"], [rel_err(r.values, ref) for r in d["coarse"]], "s--")]
    lines += runs_table(spec, d["space"] + d["coarse"], [rel_err(r.values, ref) for r in d["space"] + d["coarse"]],
                        "N curves: error against the space reference") + [""]
    time_runs = sum(d["fixed"].values(), []) + d["pi"]
    lines += runs_table(spec, time_runs, [rel_err(r.values, tref) for r in time_runs],
                        f"dt and rtol curves at N = {N_TIME}: error against the dt → 0 reference") + [""]
    for rho, style in zip(RHOS, ("v-", "^-", "d-")):
        groups.append((f"dt, ρ∞={rho:g}, N={N_TIME}: time error", d["fixed"][rho],
                       [rel_err(r.values, tref) for r in d["fixed"][rho]], style))
    groups.append((f"PI rtol, N={N_TIME}: time error", d["pi"], [rel_err(r.values, tref) for r in d["pi"]], "x-"))
    lines += user_table_lines(spec, d, args)
    peer_pts = None
    if d.get("peer"):
        lines += peer_lines(d)
        peer_pts = [(f"PyElastica n={p['n_elems']} ×{p['stiffness']:g}", p["cpu"] / p["sim_time"], p["err"])
                    for p in d["peer"] if np.isfinite(p["err"])]
    path = IMG / f"wp_{spec.name}.png"
    plot(spec, groups, path, peer_pts)
    lines += ["", f"Figure: `docs/img/wp_{spec.name}.png`"]
    return lines


def user_table_lines(spec, d, args):
    what = "flapping" if spec.name == "flapping" else "swirl"
    lines = [f"### For a given error in the {what} frequency", "",
             "| target | N | dt [s] | bound | measured error | CPU s / sim s | wall s / sim s | "
             "N | PI rtol = atol | bound | measured error | CPU s / sim s | wall s / sim s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in d["table"]:
        f, p = row.get("fixed"), row.get("pi")
        ef = rel_err(f.values, d["ref"])["omega"] if f and not f.failure else None
        ep = rel_err(p.values, d["ref"])["omega"] if p and not p.failure else None
        lines.append(f"| {row['target']:.0e} | {row.get('N', '—')} | {fmt(row.get('dt'), 'g')} | "
                     f"{fmt(row.get('bound'))} | {fmt(ef)} | {fmt(f.cpu_per_s if f else None, '.3f')} | "
                     f"{fmt(f.wall_per_s if f else None, '.3f')} | {row.get('N_pi', '—')} | "
                     f"{fmt(row.get('rtol'), 'g')} | {fmt(row.get('bound_pi'))} | {fmt(ep)} | "
                     f"{fmt(p.cpu_per_s if p else None, '.3f')} | {fmt(p.wall_per_s if p else None, '.3f')} |")
    return lines + ["", "(— : no configuration of the curves reaches that bound.)", ""]


def peer_lines(d):
    lines = ["### PyElastica on the same scene (same invocation)", "",
             "| elements | shear/stretch × | largest stable dt [s] | run dt [s] | µs / step | "
             "CPU s / sim s | ω [rad/s] | error | cheapest rodfmu run at ≤ that error | its CPU s / sim s | ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in d["peer"]:
        cost = p["cpu"] / p["sim_time"] if np.isfinite(p.get("cpu", math.nan)) else p.get("cost_estimate", math.nan)
        best = cheapest_at(d, p["err"]) if np.isfinite(p["err"]) else None
        ratio = cost / best.cpu_per_s if best else math.nan
        lines.append(f"| {p['n_elems']} | {p['stiffness']:g} | {p['dt_stable']:.3g} | {p['dt']:.3g} | "
                     f"{p['us_per_step']:.0f} | {cost:.1f}{'' if np.isfinite(p['err']) else ' (estimate)'} | "
                     f"{fmt(p['omega'], '.7g')} | {fmt(p['err'])} | {best.label() if best else '—'} | "
                     f"{fmt(best.cpu_per_s if best else None, '.3f')} | {fmt(ratio, '.0f')} |")
    return lines + [""]


# --- the static scene -----------------------------------------------------------------------
def elastica_ff(slack, rod):
    """Exact clamped–clamped elastica at ``slack``: (P [N], M0 [N m], E_bend [J])."""
    from scipy.optimize import brentq
    from scipy.special import ellipe, ellipk
    m = brentq(lambda m: 2.0 * (1.0 - ellipe(m) / ellipk(m)) - slack, 1e-12, 1.0 - 1e-12)
    K, E = ellipk(m), ellipe(m)
    lam = 4.0 * K / rod.L
    return 16.0 * K * K * rod.EI / rod.L ** 2, 2.0 * rod.EI * lam * math.sqrt(m), \
        8.0 * rod.EI * lam * (E - (1.0 - m) * K)


def static_scene(args):
    rod, slack = Rod(), 0.3
    P, M0, EB = elastica_ff(slack, rod)
    ns = (8, 12, 16, 24, 32, 48, 64, 96) if not args.quick else (8, 16)
    rows = []
    log(f"[static] exact: P = {P:.10g} N, M0 = {M0:.10g} N m, E_bend = {EB:.10g} J")
    base_state("FF", slack, rod=rod, N=ns[0], cache=None)     # warm-up: numba's cache loads once
    for n in ns:
        c0, w0 = time.process_time(), time.perf_counter()
        bs = base_state("FF", slack, rod=rod, N=n, cache=None)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        e = {"F0z": abs(-bs.end_loads["F0"][2] / P - 1), "M0y": abs(bs.end_loads["M0"][1] / M0 - 1),
             "E_bend": abs(bs.energies["E_bend"] / EB - 1)}
        rows.append((n, cpu, wall, e))
        log(f"  N={n} cpu={cpu:.2f}s wall={wall:.2f}s " + " ".join(f"{k}={v:.3e}" for k, v in e.items()))
    lines = ["## Static base state (FF, slack 0.3) against the exact elastica", "",
             f"Command: `nice .venv/bin/python benchmarks/work_precision.py --scene static`", "",
             f"Exact: P = {P:.8g} N, M0 = {M0:.8g} N m, E_bend = {EB:.8g} J.", "",
             "| N | CPU s | wall s | err F0_z | err M0_y | err E_bend | order (F0_z) |", "|---|---|---|---|---|---|---|"]
    for i, (n, cpu, wall, e) in enumerate(rows):
        p = (math.log(rows[i - 1][3]["F0z"] / e["F0z"]) / math.log(n / rows[i - 1][0])) if i else math.nan
        lines.append(f"| {n} | {cpu:.2f} | {wall:.2f} | {e['F0z']:.2e} | {e['M0y']:.2e} | {e['E_bend']:.2e} | {fmt(p, '.2f')} |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for key, lab in (("F0z", "clamp force F0_z"), ("M0y", "clamp moment M0_y"), ("E_bend", "bending energy")):
        ax[0].loglog([r[1] for r in rows], [r[3][key] for r in rows], "o-", label=lab)
        ax[1].loglog([r[0] for r in rows], [r[3][key] for r in rows], "o-", label=lab)
    ns_ = np.array([r[0] for r in rows], float)
    ax[1].loglog(ns_, rows[0][3]["F0z"] * (ns_[0] / ns_) ** 2, "k:", label="slope −2")
    ax[0].set_xlabel("CPU s of base_state(cache=None)")
    ax[1].set_xlabel("N")
    for a in ax:
        a.set_ylabel("relative error vs elastica")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("work–precision, static FF base state, slack 0.3 (work_precision.py --scene static)", fontsize=10)
    fig.tight_layout()
    fig.savefig(IMG / "wp_static.png", dpi=110)
    plt.close(fig)
    return lines + ["", f"Figure: `{IMG / 'wp_static.png'}`"]


# --- main -----------------------------------------------------------------------------------
def to_jsonable(x):
    if isinstance(x, Run):
        return {**{k: v for k, v in x.__dict__.items()}, "cpu_per_s": x.cpu_per_s,
                "wall_per_s": x.wall_per_s}
    if isinstance(x, SceneSpec):
        return x.__dict__
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def main(argv=None):
    global RESULTS, IMG
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=("flapping", "swirling", "static"), required=True)
    ap.add_argument("--quick", action="store_true", help="a few coarse points (smoke run)")
    ap.add_argument("--no-peer", dest="peer", action="store_false", help="skip PyElastica")
    ap.add_argument("--midpoint", action="store_true",
                    help="only the implicit midpoint scheme's dt curve beside generalized-α")
    ap.add_argument("-o", "--out", type=Path, default=RESULTS,
                    help="folder of the tables (default %(default)s)")
    ap.add_argument("--img", type=Path, help="folder of the figures (default: --out; "
                    "docs/img: the committed ones)")
    args = ap.parse_args(argv)
    RESULTS, IMG = args.out, args.img or args.out
    sys.path.insert(0, str(HERE))
    RESULTS.mkdir(parents=True, exist_ok=True)
    IMG.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.scene == "static":
        lines, data = static_scene(args), {}
    elif args.midpoint:
        spec = SCENES[args.scene]
        lines, data = midpoint_scene(quick(spec) if args.quick else spec), {}
    else:
        spec = SCENES[args.scene]
        spec = quick(spec) if args.quick else spec
        data = dynamic_scene(spec, args)
        lines = report_dynamic(data, args)
    lines.append(f"\nTotal wall time of this invocation: {time.perf_counter() - t0:.0f} s.")
    text = "\n".join(lines)
    print("\n" + text)
    stem = (f"work_precision_{args.scene}" + ("_midpoint" if args.midpoint else "")
            + ("_quick" if args.quick else ""))
    (RESULTS / f"{stem}.md").write_text(text + "\n")
    (RESULTS / f"{stem}.json").write_text(json.dumps(to_jsonable(data), indent=1, default=str))


if __name__ == "__main__":
    main()
