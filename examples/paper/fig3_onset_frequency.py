"""Paper Fig. 3: onset of flapping F_cr against slack (FF, PF), and flapping frequency against F.

(a) F_cr by the time stepper: :func:`rodfmu.analysis.bisect_onset` bisects F on whether the
    planar base state, kicked in plane (0.01 N/m for 0.5 s), stays static (the disturbance dies
    out) or flaps (it grows: see :func:`flaps`). Two ways of loading: F raised quasi-statically
    over 30 s before the kick (the linear-stability onset), and F switched on at once together
    with the kick (a finite disturbance). One bisection per case, run on a dask LocalCluster;
    compared with the static continuation of :func:`rodfmu.onset.flapping_onset` (the
    independent method, which also says whether the static state ends at a fold or a Hopf point).
(b) Frequency of the settled flapping (mid-span in-plane displacement r_mid[0],
    :func:`rodfmu.analysis.dominant_frequency`) over a grid in F for FF and PF rods at three
    slacks and for the cantilever (CF), by :func:`rodfmu.sweep.run_sweep` (F switched on at
    t = 0); the power-law exponent is fitted over F L³/(4π² EI) ∈ [5, 30]. Repeated with linear
    drag (Fluid(drag="linear")), with its default coefficient and with an overdamped one.

Results are kept in WORK (common.py): a rerun only computes what is missing.

    .venv/bin/python examples/paper/fig3_onset_frequency.py            # N = 24, dt = 0.01 s
    .venv/bin/python examples/paper/fig3_onset_frequency.py --quick    # coarse smoke test
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import (ROD, WORK, Fluid, Loads, Outputs, Perturbation, base_scene, figure,  # noqa: E402
                    force_from_scaled, run, save, scaled_force, timed)

KICK = Perturbation(amplitude=0.01, plane="in", duration=0.5)   # [N/m], [s]
ONSET_T = 100.0          # [s] per stability run: many periods of the slowest flapping mode
ONSET_RTOL = 0.01        # bisection tolerance on F_cr
RAMP = 30.0              # [s] quasi-static ramp of F before the kick (see flaps)
# rodfmu.onset's PF continuations report spurious eigenvalues (Hopf points at |λ| ~ 10⁴–10⁵ 1/s
# at F = 3–9 N/m, where the time stepper sees a stable rod; docs/paper.md): printed, not plotted.
CONTINUATION_PLOTTED = ("FF",)
ONSET_BRACKET = (1.0, 60.0)   # [N/m] stable below, flapping above, for every slack tried
FIT_RANGE = (5.0, 30.0)  # F L³/(4π² EI): "far from onset" (paper: of order 10)


# --- (a) onset --------------------------------------------------------------------------------
def flaps(ends: str, slack: float, F: float, N: int, dt: float, fluid: Fluid = Fluid(),
          t_end: float = ONSET_T, ramp: float = 0.0) -> bool:
    """Does the planar base state, kicked in plane under F, flap (True) or stay static (False)?

    ``ramp`` = 0: F is switched on at t = 0 together with the kick (the loading of the paper:
    a finite disturbance, since the static state under F differs from the base state).
    ``ramp`` > 0 [s]: F is first raised smoothly, F sin²(πt/2ramp), over ``ramp`` seconds
    (quasi-statically: the rod follows its static branch), and then the kick is applied
    (a new Simulation from that state): this is the linear-stability onset, comparable with
    static continuation (rodfmu.onset).

    Flapping: the mid-span snaps through the axis (r_mid[0] changes sign: the rod flaps from
    its buckled shape to the mirror image), or the oscillation of r_mid[0] about its mean is
    larger in the last quarter of the run than in the first (after the kick), or it still
    grows at the end (growth_rate over the second half > 0 by 3 standard errors).
    A disturbance that dies out does none of these.
    """
    from rodfmu import Simulation
    from rodfmu.analysis import NoOscillationError, growth_rate
    outputs = Outputs(energies=False, end_loads=True, omega3_mid=False)
    scene, y0, yd0 = base_scene(ends, slack, N=N, dt=dt, loads=Loads(F=F), fluid=fluid,
                                perturbation=KICK, t_end=t_end, outputs=outputs)
    x_ramp = np.empty(0)
    if ramp > 0.0:
        sim = Simulation(scene.replace(perturbation=Perturbation()), state=y0, rates=yd0)
        while sim.t < ramp - 1e-9:
            sim.set_follower_force(F * math.sin(0.5 * math.pi * min(1.0, (sim.t + dt) / ramp)) ** 2)
            sim.step(min(dt, ramp - sim.t))
        x_ramp = sim.results["r_mid"][:, 0]
        y0, yd0 = sim.y, sim.yd
    res, _ = run(scene, y0, yd0)
    t, x = res["t"], res["r_mid"][:, 0]
    x_all = np.concatenate([x_ramp, x])
    if np.any(np.sign(x_all) != np.sign(x_all[0])):
        return True
    early = (t > 2.0 * KICK.duration) & (t < 0.25 * t_end)
    late = t > 0.75 * t_end
    if np.ptp(x[late]) > np.ptp(x[early]):
        return True
    try:
        g = growth_rate(t, x, t_start=0.5 * t_end)
    except NoOscillationError:
        return False
    return g.rate > 3.0 * g.stderr and g.rate > 0.0


def onset(case: dict) -> dict:
    """F_cr [N/m] at one slack by bisection (one task on a worker). ``case``: ends, slack, N,
    dt, fluid (a dict of Fluid fields), ramp [s] (see :func:`flaps`); returned with lo, hi,
    F_cr and the evaluations."""
    from rodfmu.analysis import bisect_onset
    fluid = Fluid(**case["fluid"])
    b = bisect_onset(lambda F: flaps(case["ends"], case["slack"], F, case["N"], case["dt"], fluid,
                                     ramp=case.get("ramp", 0.0)),
                     *ONSET_BRACKET, rtol=ONSET_RTOL)
    return {**case, "lo": b.lo, "hi": b.hi, "F_cr": b.estimate, "evaluations": b.evaluations}


def onsets(cases, workers) -> list[dict]:
    """Run the bisections of ``cases`` (dicts, see :func:`onset`) on a dask LocalCluster.
    Finished cases are kept in WORK/fig3_onsets.json and not recomputed."""
    import json
    import cloudpickle
    from distributed import Client, LocalCluster
    store = WORK / "fig3_onsets.json"
    done = json.loads(store.read_text()) if store.exists() else {}
    key = lambda c: json.dumps({k: c.get(k, 0.0) for k in ("ends", "slack", "N", "dt", "fluid", "ramp")},
                               sort_keys=True)
    todo = [c for c in cases if key(c) not in done]
    if todo:
        cloudpickle.register_pickle_by_value(common)   # workers cannot import examples/paper
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            for r in client.gather(client.map(onset, todo, pure=False)):
                done[key(r)] = r
        WORK.mkdir(parents=True, exist_ok=True)
        store.write_text(json.dumps(done, indent=1))
    return [done[key(c)] for c in cases]


def linear_fit(x, y):
    """(slope, intercept, R²) of a least-squares line."""
    p = np.polyfit(x, y, 1)
    r2 = 1.0 - np.sum((np.polyval(p, x) - y) ** 2) / np.sum((y - np.mean(y)) ** 2)
    return float(p[0]), float(p[1]), float(r2)


# --- (b) frequencies ----------------------------------------------------------------------
def frequency_spec(ends: str, slacks, forces, N: int, dt: float, fluid: dict, t_end: float) -> dict:
    """A run_sweep spec: flapping frequency of r_mid[0] over slack × F for one end type."""
    scene = {"ends": ends, "t_end": t_end, "numerics": {"N": N, "dt": dt},
             "fluid": dict(fluid),
             "perturbation": {"amplitude": KICK.amplitude, "plane": "in", "duration": KICK.duration},
             "outputs": {"energies": False, "end_loads": True, "omega3_mid": False}}
    grid = {"loads.F": list(map(float, forces))}
    if ends != "CF":
        grid = {"base_state.slack": list(map(float, slacks)), **grid}
    return {"scene": scene, "grid": grid,
            "output": {"final": ["r_mid"], "frequency": ["r_mid[0]"], "t_start": 0.25 * t_end}}


def frequencies(specs: dict, workers: int, tag: str) -> dict:
    """{(ends, slack): (F array, omega array)} from run_sweep (files in WORK, resumable)."""
    from rodfmu.sweep import read_sweep, run_sweep
    WORK.mkdir(parents=True, exist_ok=True)
    curves = {}
    for ends, spec in specs.items():
        out = WORK / f"fig3_{tag}_{ends}.h5"
        with timed(f"sweep {tag} {ends} ({out})"):
            rep = run_sweep(spec, out, n_workers=workers, progress=False)
        for idx, err in rep.failed:
            print(f"  point {idx} failed: {err}")
        for row in read_sweep(out):
            key = (ends, float(row.get("base_state.slack", 0.0)))
            om = row.get("frequency.r_mid[0].omega", math.nan)
            curves.setdefault(key, []).append((float(row["loads.F"]), float(om)))
    return {k: tuple(np.array(sorted(v)).T) for k, v in curves.items()}


def _at(curve, F) -> float:
    """omega of a (F, omega) curve at the grid value F (nan if that point is missing)."""
    k = np.flatnonzero(np.isclose(curve[0], F))
    return float(curve[1][k[0]]) if k.size else math.nan


def exponent(F, omega, rod=ROD, window=FIT_RANGE):
    """Slope of log ω against log F over the scaled window; (slope, n points)."""
    f = scaled_force(F, rod)
    k = (f >= window[0] * 0.999) & (f <= window[1] * 1.02) & np.isfinite(omega)
    if k.sum() < 2:
        return math.nan, int(k.sum())
    return float(np.polyfit(np.log(F[k]), np.log(omega[k]), 1)[0]), int(k.sum())


# --- figures ---------------------------------------------------------------------------------
def plot_onset(results, fits, continuation, name):
    """F_cr against slack: ramped (filled) and sudden (open) time-stepper bisections, their
    straight-line fits, and the static continuation (crosses) where it ran."""
    fig, axes = figure(size=(6.0, 4.4))
    ax = axes[0, 0]
    data = {"onsets": [], "fits": [], "continuation": []}     # the numbers plotted
    for ends, mark, color in (("FF", "o", "C0"), ("PF", "s", "C3")):
        for ramp, face in ((RAMP, color), (0.0, "none")):
            rows = [r for r in results if r["ends"] == ends and r.get("ramp", 0.0) == ramp]
            if not rows:
                continue
            s = np.array([r["slack"] for r in rows])
            F = np.array([r["F_cr"] for r in rows])
            err = np.array([0.5 * (r["hi"] - r["lo"]) for r in rows])
            how = f"F ramped over {RAMP:g} s, then kick" if ramp else "F switched on with the kick"
            ax.errorbar(s, F, yerr=err, fmt=mark, mfc=face, color=color, label=f"{ends}: {how}")
            data["onsets"] += [{k: r[k] for k in ("ends", "slack", "N", "dt", "fluid", "ramp",
                                                  "lo", "hi", "F_cr")} for r in rows]
            m, c, r2 = fits[(ends, ramp)]
            data["fits"].append({"ends": ends, "ramp": ramp, "slope": m, "intercept": c, "R2": r2})
            ss = np.linspace(0.0, 0.55, 2)
            ax.plot(ss, m * ss + c, "-" if ramp else ":", lw=0.8, color=color,
                    label=f"  fit {m:.2f}·slack + {c:.2f} (R² = {r2:.3f})")
        rows = [r for r in continuation if r["ends"] == ends and ends in CONTINUATION_PLOTTED]
        if rows:
            ax.plot([r["slack"] for r in rows], [r["F_cr"] for r in rows], "x", color="k", ms=7,
                    label=f"{ends}: static continuation ({rows[0]['kind']})")
            data["continuation"] += [{k: r[k] for k in ("ends", "slack", "N", "F_cr", "kind")}
                                     for r in rows]
    ax.set_xlabel("slack 1 − L_ee/L")
    ax.set_ylabel("F_cr [N/m]")
    sec = ax.secondary_yaxis("right", functions=(lambda F: scaled_force(F), lambda f: force_from_scaled(f)))
    sec.set_ylabel("F_cr L³/(4π² EI)")
    ax.legend(fontsize=6)
    ax.set_title("Fig. 3(a): onset of flapping (Morison drag)", fontsize=9)
    save(fig, name, data)


def continuation_onset(case: dict) -> dict:
    """F_cr by static continuation in F (rodfmu.onset, the independent method): one task."""
    from rodfmu.onset import flapping_onset
    o = flapping_onset(case["ends"], case["slack"], ROD, N=case["N"], F_max=ONSET_BRACKET[1] / 2,
                       n_scan=10, rtol=2e-3)
    return {**case, "F_cr": float(o.F_cr), "kind": o.kind, "omega": float(o.omega)}


def continuation_onsets(cases, workers) -> list[dict]:
    """:func:`continuation_onset` for each case on a dask LocalCluster ([] without rodfmu.onset)."""
    try:
        import rodfmu.onset  # noqa: F401
    except ImportError:
        print("rodfmu.onset is not available: no static continuation")
        return []
    import cloudpickle
    from distributed import Client, LocalCluster
    cloudpickle.register_pickle_by_value(common)
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        return client.gather(client.map(continuation_onset, cases, pure=False))


def plot_frequencies(curves_by_drag, name, setup):
    """ω against F per drag law; ``setup`` (N, dt, t_end, slacks) goes into the PNG with the
    curves, so that a point can be recomputed (frequency_spec)."""
    fig, axes = figure(1, len(curves_by_drag), size=(5.0 * len(curves_by_drag), 4.2))
    data = {**setup, "drags": []}
    for ax, (drag, (curves, slope_th, window)) in zip(axes[0], curves_by_drag.items()):
        fluid = next(f for label, f, *_ in DRAG_CASES if label == drag)
        data["drags"].append({"label": drag, "fluid": fluid, "slope": slope_th, "window": window,
                              "curves": [{"ends": e, "slack": s, "F": F, "omega": om}
                                         for (e, s), (F, om) in sorted(curves.items())]})
        for (ends, slack), (F, om) in sorted(curves.items()):
            k = np.isfinite(om)
            lab = ends if ends == "CF" else f"{ends} slack {slack:g}"
            ax.loglog(scaled_force(F[k]), om[k], "o-" if ends == "FF" else ("s--" if ends == "PF" else "k^-"),
                      ms=3.5, lw=0.8, label=lab)
        f0 = np.array(window)
        Fc, oc = curves[("CF", 0.0)]          # the reference line goes through the CF curve
        j = int(np.nanargmin(np.abs(scaled_force(Fc) - f0[1])))
        ax.loglog(f0, oc[j] * (f0 / scaled_force(Fc[j])) ** slope_th, "k:", lw=1.2,
                  label=f"slope {slope_th:.3g}")
        ax.axvspan(*window, color="0.9", zorder=0)
        from matplotlib.ticker import NullFormatter, ScalarFormatter
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("F L³/(4π² EI)")
        ax.set_ylabel("ω [rad/s]")
        ax.set_title(f"Fig. 3(b): flapping frequency, {drag}", fontsize=9)
        ax.legend(fontsize=6.5, ncol=2)
    save(fig, name, data)


# (label, Fluid fields, F grid [N/m], fit window in F L³/(4π² EI), theoretical exponent).
# Linear drag with the default coefficients (c_n = 1 N s/m²) is not drag-dominated: m ω is
# comparable with c_n at these frequencies, while the 4/3 law assumes an overdamped rod; the
# third case (c_n = 20 N s/m², m ω/c_n < 0.1) is in the regime of the theory.
DRAG_CASES = (
    ("Morison drag", {"drag": "morison"}, [3.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0, 56.0, 68.0],
     FIT_RANGE, 5.0 / 6.0),
    ("linear drag c_n = 1", {"drag": "linear"}, [3.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0, 56.0, 68.0],
     FIT_RANGE, 4.0 / 3.0),
    ("linear drag c_n = 20", {"drag": "linear", "c_n": 20.0, "c_t": 10.0},
     [10.0, 14.0, 20.0, 28.0, 40.0, 56.0, 80.0, 112.0, 160.0], (8.8, 71.0), 4.0 / 3.0),
)


def print_onsets(results):
    print("ends  slack  N   dt     ramp  fluid              F_cr [N/m]  bracket            "
          "F_cr L^3/(4 pi^2 EI)  evaluations")
    for r in results:
        print(f"{r['ends']:4s}  {r['slack']:.2f}  {r['N']:3d} {r['dt']:.4f} {r['ramp']:4.0f}  {str(r['fluid']):18s} "
              f"{r['F_cr']:8.3f}   [{r['lo']:.3f}, {r['hi']:.3f}]   {float(scaled_force(r['F_cr'])):6.3f}"
              f"   {len(r['evaluations'])}")


def main(argv=None):
    args = common.parse(__doc__, argv)
    N, dt = args.N, args.dt
    slacks = [0.2, 0.4] if args.quick else [0.1, 0.2, 0.3, 0.4, 0.5]
    print(f"# Fig. 3, N = {N}, dt = {dt} s, {args.workers} dask workers")
    # (a) the grid of onsets, two ways of loading, plus checks at slack 0.3 (finer N and dt;
    # linear drag) and the static continuation of rodfmu.onset (the independent method)
    morison = {"drag": "morison"}
    ramps = (RAMP,) if args.quick else (RAMP, 0.0)
    cases = [{"ends": e, "slack": s, "N": N, "dt": dt, "fluid": morison, "ramp": ramp}
             for ramp in ramps for e in ("FF", "PF") for s in slacks]
    if not args.quick:
        cases += [{"ends": "FF", "slack": 0.3, "N": 32, "dt": dt / 2, "fluid": morison, "ramp": RAMP},
                  {"ends": "FF", "slack": 0.3, "N": N, "dt": dt, "fluid": {"drag": "linear"}, "ramp": RAMP},
                  {"ends": "PF", "slack": 0.3, "N": N, "dt": dt, "fluid": {"drag": "linear"}, "ramp": RAMP}]
    with timed(f"{len(cases)} onset bisections"):
        results = onsets(cases, args.workers)
    print_onsets(results)
    grid = [r for r in results if r["N"] == N and r["fluid"] == morison]
    fits = {}
    for ends in ("FF", "PF"):
        for ramp in ramps:
            rows = [r for r in grid if r["ends"] == ends and r["ramp"] == ramp]
            fits[(ends, ramp)] = linear_fit([r["slack"] for r in rows], [r["F_cr"] for r in rows])
            m, c, r2 = fits[(ends, ramp)]
            print(f"{ends}, ramp {ramp:g} s: F_cr = {m:.3f} * slack + {c:.3f} N/m, R^2 = {r2:.4f}")
    with timed("static continuation"):
        cont = continuation_onsets([{"ends": e, "slack": s, "N": N} for e in ("FF", "PF")
                                    for s in slacks], args.workers)
    for c in cont:
        ramped = next(r for r in grid if r["ends"] == c["ends"] and r["slack"] == c["slack"]
                      and r["ramp"] == RAMP)
        print(f"continuation {c['ends']} slack {c['slack']:.2f}: F_cr = {c['F_cr']:.3f} N/m "
              f"({c['kind']}, omega {c['omega']:.3f} rad/s); ramped time stepper "
              f"[{ramped['lo']:.3f}, {ramped['hi']:.3f}]: "
              f"{'inside' if ramped['lo'] <= c['F_cr'] <= ramped['hi'] else 'outside'}, "
              f"difference {ramped['F_cr'] / c['F_cr'] - 1:+.2%}")
    plot_onset(grid, fits, cont, "fig3a_onset")
    # (b)
    fslacks, t_end = ([0.2], 40.0) if args.quick else ([0.1, 0.3, 0.5], 80.0)
    by_drag = {}
    for label, fluid, forces, window, theory in DRAG_CASES:
        if args.quick:
            forces = [forces[len(forces) // 2], forces[-2]]
        specs = {e: frequency_spec(e, fslacks, forces, N, dt, fluid, t_end) for e in ("FF", "PF", "CF")}
        tag = "_".join(f"{k}{v}" for k, v in fluid.items()) + f"_N{N}_dt{dt:g}" + ("_quick" if args.quick else "")
        curves = frequencies(specs, args.workers, tag)
        by_drag[label] = (curves, theory, window)
        print(f"\n## {label}: omega [rad/s] of r_mid[0] (nan: no settled flapping)")
        keys = sorted(curves)
        print("F [N/m]  F L^3/(4 pi^2 EI)  " + "  ".join(e if e == "CF" else f"{e}{s:g}"
                                                     for e, s in keys))
        for F in forces:
            print(f"{F:6.1f}   {float(scaled_force(F)):6.2f}   "
                  + "  ".join(f"{_at(curves[k], F):7.3f}" for k in keys))
        pooled_F, pooled_w = [], []
        for k in keys:
            F, om = curves[k]
            p, n = exponent(F, om, window=window)
            print(f"{label}: exponent {k[0]} slack {k[1]:g}: {p:.3f} over {n} points in "
                  f"F L^3/(4 pi^2 EI) in {window} (theory {theory:.3f})")
            pooled_F.append(F)
            pooled_w.append(om)
        p, n = exponent(np.concatenate(pooled_F), np.concatenate(pooled_w), window=window)
        print(f"{label}: exponent, all curves pooled: {p:.3f} over {n} points (theory {theory:.3f})")
        for F in forces:
            om = np.array([_at(curves[k], F) for k in keys])
            if np.all(np.isfinite(om)):
                print(f"{label}: F = {F:g} N/m: spread of omega over all ends and slacks "
                      f"(max - min)/mean = {(om.max() - om.min()) / om.mean():.3f}")
    plot_frequencies(by_drag, "fig3b_frequency",
                     {"N": N, "dt": dt, "t_end": t_end, "slacks": fslacks, "quick": args.quick})


if __name__ == "__main__":
    main()
