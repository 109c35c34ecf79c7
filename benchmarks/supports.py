"""Supports held at position level, in the step or projected (docs/supports.md).

Held in the step (the default) or by the projection after each step, with the box or the
geometric compatibility rows: what is left of the far pose after each step, the energy balance,
the support's work, and a long violent run.

    .venv/bin/python benchmarks/supports.py            # table + 10⁵-step hold run (≈ 3 min)
    .venv/bin/python benchmarks/supports.py --quick    # table only, fewer cases
    .venv/bin/python benchmarks/supports.py --controller --img docs/img/adaptive.png
    .venv/bin/python benchmarks/supports.py --controller --completion   # N = 24, 32, 64
    .venv/bin/python benchmarks/supports.py --controller --theta        # tol·(h/T)^θ
    .venv/bin/python benchmarks/supports.py --controller --swirl        # the swirl, 10 s
    .venv/bin/python benchmarks/supports.py --controller --filter       # what the estimate sees
    .venv/bin/python benchmarks/supports.py --controller --flapping-start --ns 24 32
    .venv/bin/python benchmarks/supports.py --controller --refusal flapping 1e-7
    .venv/bin/python benchmarks/supports.py --controller --flapping-start --ns 16 --settle 300
    .venv/bin/python benchmarks/supports.py --controller --flapping-start --ns 16 24 --smooth
    .venv/bin/python benchmarks/supports.py --cost         # CPU per step, step vs projection
    .venv/bin/python benchmarks/supports.py --conjugate    # box against conjugate rows (≈ 10 s)
    .venv/bin/python benchmarks/supports.py --rows         # their cost and accuracy (≈ 3 min)
    .venv/bin/python benchmarks/supports.py --undamped     # 'pi' without drag, both rows (≈ 1 min)

Table: FF flapping (slack 0.3, F = 25 N/m, Morison, 10 s) at N = 16, 32 and dt = 0.01,
0.005 s: the largest scaled pose error left after a step (position/L, angle), the mean scaled
pose correction per step (the projection's; 0 in the step), the largest |E_balance|, W_supports
and the Newton iterations. Hold run: the same scene for 10⁵ steps of dt = 0.01 s at N = 24
(1000 s of flapping), default numerics: the largest support error left after any step.
Controller (docs/accuracy.md): the adaptive ('pi') controller. ``--completion``: the flapping
scene's first 0.5 s at N = 24, 32, 64 from rates None and zero rates, rtol = atol = 1e-2 …
1e-7: accepted (rejected) steps or where it was refused. Default: on three scenes at N = 16
(the kicked cantilever of tests/test_adaptive.py, 4 s; the flapping scene's start from zero
rates, 2 s; a cantilever struck by a short strong kick, 20 N/m over 0.1 s, then 8 s of
free motion) the global error — RMS over nodes and the κ, v columns of
|y − y_ref|/(scale + |y_ref|) at the end, y_ref a fine fixed step — of fixed steps and of
rtol = atol = 1e-2 … 1e-7, and the adaptive runs' steps and CPU against the fixed curve at
equal error. ``--theta``: the same for the tolerance's exponent θ ∈ {0, 1/3, 1/2, 1}.
``--conjugate``: the box and the conjugate rows, both held in the step, on FF flapping from the
base state (F = 10 N/m, Morison, in-plane kick, 1 s) at N = 12, 24, 48 and dt = 10, 5, 2.5 ms:
max |E_balance| / max |W_follower| (W_supports included for the box rows, nothing booked for
the conjugate rows), W_supports, the multipliers' work (booked as W_supports for the box rows;
for the conjugate rows not booked, evaluated here by the box rows' power formula), the pose
error and the CPU; then the far end's drift with
nothing holding it (no pose rows, no projection: the far velocity rows only; a sudden
F = 25 N/m and an out-of-plane kick of 2 N/m, 0.5 s).
``--rows``: what the two rows cost and what they buy. CPU per step (FF from the base state,
F = 10 N/m, Morison, out-of-plane kick, 1000 steps of 2 ms at N = 16, 32, 64; best of three
interleaved runs, Newton iterations per step beside it), then the flapping limit cycle of
docs/accuracy.md (A = 0.8, F = 25 N/m, in-plane kick, 25 s from the base state, dt = 2.5 ms,
read over 15–25 s) at N = 16 … 128: the frequency, the RMS clamp moment and the mean clamp
force, each row's error against its own Richardson extrapolation of N = 64 and 128 (the two
limits are printed: they should agree), and the CPU of each run. ``--undamped``: the 'pi'
controller (rtol = atol = 1e-4) on a scene without drag, PF at slack 0.4, F = 10 N/m, N = 12,
an out-of-plane kick of 0.5, 1 s, with both rows at ρ∞ = 0.5, 0.3 and 0: completed or where
it stopped, accepted (rejected) steps; then what the estimate holds near each run's end.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation
from rodfmu.base_state import base_state
from rodfmu.core.balance import mass_times
from rodfmu.core.banded import band_solve
from rodfmu.core.discretization import KL, KU, NBC
from rodfmu.core.held import B_C, B_CAPINV, B_INTS, B_Z, I_M
from rodfmu.core.layout import KAP, NVAR
from rodfmu.core.newton import NS_COEF, NS_FACTOR
from work_precision import cost_at_error   # benchmarks/, this script's folder


def flapping(N, dt, rows, supports, t_end):
    bs = base_state("FF", 0.3, N=N, compatibility="conjugate" if rows == "conjugate" else "box")
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=dt, compatibility=rows, supports=supports),
                     t_end=t_end, perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=max(1, int(0.05 / dt))))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def table(cases):
    print("supports    rows       N   dt      pose error after step  correction/step  "
          "max|E_balance| [J]  W_supports [J]  W_drag [J]  Newton")
    for supports, rows, N, dt in cases:
        sim = flapping(N, dt, rows, supports, 10.0)
        corr, left = [], 0.0
        while sim.t < 10.0 - 1e-9:
            sim.step()
            corr.append(sim.support_correction)
            left = max(left, sim.support_error)
        r = sim.results
        print(f"{supports:<11s} {rows:<10s} {N:<3d} {dt:<7g} {left:.1e}                {np.mean(corr):.2e}"
              f"         {np.abs(r['E_balance']).max():.3g}               {r['W_supports'][-1]:.3g}"
              f"           {r['W_drag'][-1]:.0f}       {sim.n_newton}", flush=True)


def conjugate_study(ns=(12, 24, 48), dts=(0.01, 0.005, 0.0025)):
    from rodfmu.core.held import multiplier_work, no_support
    from rodfmu.core.supports import SUPPORT_NONE

    def kicked(N, dt, rows, F, t_end, plane, amplitude):
        bs = base_state("FF", 0.3, N=N, compatibility=rows)
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                         numerics=Numerics(N=N, dt=dt, compatibility=rows, supports="step"),
                         t_end=t_end, perturbation=Perturbation(amplitude=amplitude, plane=plane))
        return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))

    def run(sim):
        """Run; the multipliers' work by the box rows' power formula, booked or not [J]."""
        st, work = sim.stepper, [0.0]
        if st.conjugate:                # nothing is booked: measure what the multipliers did
            def unbooked(y_n, y_new, dt):
                work[0] += float(multiplier_work(y_n, y_new, dt, st.sup))
                return 0.0
            st.support_work = unbooked
        t0 = time.process_time()
        r = sim.run()
        return r, time.process_time() - t0, work[0] if st.conjugate else r["W_supports"][-1]

    print("| rows | N | max|E_balance|/max|W_follower|, dt = " + " / ".join(f"{1e3 * d:g}" for d in dts)
          + " ms | observed orders | W_supports [J] (finest dt) | multipliers' work [J], dt = "
          + " / ".join(f"{1e3 * d:g}" for d in dts) + " ms | pose error | CPU [s] (finest dt) |")
    print("|---|---|---|---|---|---|---|---|")
    for rows in ("box", "conjugate"):
        for N in ns:
            ratios, works = [], []
            for dt in dts:
                sim = kicked(N, dt, rows, 10.0, 1.0, "in", 0.05)
                r, cpu, w = run(sim)
                ratios.append(np.abs(r["E_balance"]).max() / np.abs(r["W_follower"]).max())
                works.append(w)
            orders = [math.log2(a / b) for a, b in zip(ratios, ratios[1:])]
            print(f"| {rows} | {N} | " + " / ".join(f"{x:.2e}" for x in ratios)
                  + " | " + ", ".join(f"{p:.2f}" for p in orders)
                  + f" | {r['W_supports'][-1]:.3g} | " + " / ".join(f"{x:.2g}" for x in works)
                  + f" | {sim.support_error:.1e} | {cpu:.2f} |", flush=True)
    print()
    print("| rows | N | far-end drift / L with nothing holding it, dt = "
          + " / ".join(f"{1e3 * d:g}" for d in dts) + " ms | observed orders |")
    print("|---|---|---|---|")
    for rows in ("box", "conjugate"):
        for N in ns[:2]:
            drifts = []
            for dt in dts:
                sim = kicked(N, dt, rows, 25.0, 0.5, "out", 2.0)
                st = sim.stepper
                st.sup, st.in_step, st.support = no_support(N + 1), False, SUPPORT_NONE
                r0, drift = sim.centerline()[-1].copy(), 0.0
                for _ in range(int(round(0.5 / dt))):
                    sim.step()
                    drift = max(drift, np.abs(sim.centerline()[-1] - r0).max() / sim.scene.rod.L)
                drifts.append(drift)
            orders = [math.log2(a / b) for a, b in zip(drifts, drifts[1:])]
            print(f"| {rows} | {N} | " + " / ".join(f"{x:.2e}" for x in drifts) + " | "
                  + ", ".join(f"{p:.2f}" for p in orders) + " |", flush=True)


def hold(N=24, dt=0.01, steps=100_000):
    sim = flapping(N, dt, "auto", "auto", steps * dt)
    worst, cpu = 0.0, time.process_time()
    for _ in range(steps):
        sim.step()
        worst = max(worst, sim.support_error)
    cpu = time.process_time() - cpu
    cl = sim.centerline()
    print(f"\nhold: {steps} steps of FF flapping (N = {N}, dt = {dt} s, {steps * dt:g} s): largest "
          f"scaled support error after a step {worst:.1e}; far end now {cl[-1] - cl[0]} m "
          f"(nominal [0, 0, {0.7 * sim.scene.rod.L:g}]); E_kin {sim.outputs()['E_kin']:.2f} J; "
          f"CPU {cpu:.0f} s")


# --- the adaptive controller (docs/accuracy.md, "The adaptive controller") -------------------
def pi_run(bs, N, t_end, tol, rates, columns=None):
    """An adaptive run of the flapping scene from ``bs``; ``columns``: how many of (κ, v, ω)
    the error estimate reads (default: the controller's own, κ and v)."""
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=1e-3, controller="pi", rtol=tol, atol=tol),
                     t_end=t_end, perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene, state=bs.state, rates=rates)
    if columns is not None:
        sim.controller.error_columns = columns
    return sim


def fixed_run(bs, N, t_end, dt):
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0),
                     numerics=Numerics(N=N, dt=dt), t_end=t_end,
                     perturbation=Perturbation(amplitude=0.05, plane="in"),
                     outputs=Outputs(every=10 ** 6))
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    sim.advance_to(t_end, max_steps=10 ** 7)
    return sim


def completion_cell(sim, t_end, max_steps, why=False) -> str:
    """A completion table's cell: "steps (rejected)" if ``sim`` reaches ``t_end`` within
    ``max_steps``, else "over budget at t = …" or "refused at t = …" (and why)."""
    try:
        sim.advance_to(t_end, max_steps=max_steps)
        return f"{sim.n_steps} ({sim.n_rejected})"
    except Exception as err:                    # noqa: BLE001 - the refusal is the result
        kind = "over budget" if type(err).__name__ == "BudgetError" else "refused"
        return f"{kind} at t = {sim.t:.3g} s" + (f": {str(err)[:40]}" if why else "")


def completion(ns=(24, 32, 64), tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7), t_end=0.5,
               max_steps=2 * 10 ** 5, starts=("None", "zeros")):
    """Does the controller complete the flapping scene's start (``t_end`` [s]) from a
    backward-Euler start (rates None) and from zero rates, at every rtol = atol, within
    ``max_steps``?"""
    print(f"completion: FF flapping, {t_end} s from the base state, rtol = atol")
    for N in ns:
        bs = base_state("FF", 0.3, N=N)
        for start in starts:
            cells = []
            for tol in tols:
                sim = pi_run(bs, N, t_end, tol, None if start == "None" else np.zeros_like(bs.state))
                cells.append(completion_cell(sim, t_end, max_steps, why=True))
            print(f"| {N} | {start} | " + " | ".join(cells) + " |", flush=True)


def swirl_completion(N=32, tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7), t_end=10.0,
                     max_steps=10 ** 5):
    """The swirl scene of benchmarks/work_precision.py (twisted FF base state, slack 0.62,
    A = 0.8, F = 1 N/m, Morison, no kick) for its first ``t_end`` [s], rtol = atol."""
    from rodfmu import Rod
    bs = base_state("FF", 0.62, rod=Rod(A=0.8), N=N)
    cells = []
    for tol in tols:
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=1.0), t_end=t_end,
                         numerics=Numerics(N=N, dt=1e-3, controller="pi", rtol=tol, atol=tol),
                         outputs=Outputs(every=10 ** 6))
        sim = Simulation(scene, state=bs.state)
        try:
            sim.advance_to(t_end, max_steps=max_steps)
            cells.append(f"{sim.n_steps} ({sim.n_rejected})")
        except Exception as err:                    # noqa: BLE001 - the refusal is the result
            cells.append(f"refused at t = {sim.t:.3g} s: {str(err)[:40]}")
        print(f"swirl N = {N}, {t_end} s, rtol {tol:g}: {cells[-1]}", flush=True)


def completion_scenes():
    """(name, setup(N, dt) -> (scene, state, rates), N, window [s]) of every scene the
    completion table of docs/accuracy.md covers besides the flapping start: the swirl, PF and
    HF ends in the flapping scene's load, the kicked cantilever (CF) and every hard case
    (rodfmu.scenes.hard_cases) at the first N of its test ladder. Short windows: the start,
    where the tolerance meets the load switched on."""
    import dataclasses
    from rodfmu import Rod
    from rodfmu.scenes.hard_cases import CASES

    def kicked(ends, slack, F, rod=None, kick=0.05):
        def setup(N, dt):
            bs = base_state(ends, slack, N=N, **({"rod": rod} if rod else {}))
            scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=F),
                             numerics=Numerics(N=N, dt=dt),
                             perturbation=Perturbation(amplitude=kick, plane="in"))
            return scene, bs.state, None
        return setup

    def cf(N, dt):
        return cantilever_scene(Numerics(N=N, dt=dt)), None, None

    out = [("swirl: twisted FF, slack 0.62, A = 0.8, F = 1 N/m", kicked("FF", 0.62, 1.0,
            Rod(A=0.8), kick=0.0), 32, 5.0),
           ("PF, slack 0.3, F = 25 N/m, kick 0.05", kicked("PF", 0.3, 25.0), 24, 0.5),
           ("HF, slack 0.3, F = 25 N/m, kick 0.05", kicked("HF", 0.3, 25.0), 24, 0.5),
           ("CF: the kicked cantilever", cf, 24, 4.0)]
    for case in CASES:
        def setup(N, dt, case=case):
            scene, state, rates = case.setup(N, dt)
            if scene.numerics.scheme == "midpoint":      # 'pi' estimates generalized-α only
                scene = scene.replace(numerics=dataclasses.replace(
                    scene.numerics, scheme="generalized-alpha", newton="auto"))
            return scene, state, rates
        out.append((f"hard case {case.id}", setup, case.short[0][0], 0.5))
    return out


def scene_pi_run(setup, N, tol, window):
    """An adaptive run (rtol = atol = ``tol``, first step 1e-3 s at most) of a completion
    scene's ``setup`` at ``N`` to ``window`` [s], its own ρ∞ and rates."""
    import dataclasses
    scene, state, rates = setup(N, 1e-3)
    num = dataclasses.replace(scene.numerics, dt=1e-3, controller="pi", rtol=tol, atol=tol)
    return Simulation(scene.replace(numerics=num, t_end=window, outputs=Outputs(every=10 ** 6)),
                      state=state, rates=rates)


def scenes_completion(tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7), max_steps=2 * 10 ** 5,
                      only=None):
    """Does the controller complete each of :func:`completion_scenes` over its window at
    every rtol = atol (first step 1e-3 s, the scene's own ρ∞ and rates), within
    ``max_steps``? A markdown row per scene: accepted (rejected) steps or why not.
    ``only``: substrings of the scene names to run."""
    print("| scene | N | window | " + " | ".join(f"rtol {t:g}" for t in tols) + " |")
    print("|---|---|---|" + "---|" * len(tols))
    for name, setup, N, window in completion_scenes():
        if only and not any(o in name for o in only):
            continue
        cells = []
        for tol in tols:
            sim = scene_pi_run(setup, N, tol, window)
            cells.append(completion_cell(sim, window, max_steps))
            print(f"  {name}, rtol {tol:g}: {cells[-1]}", file=sys.stderr, flush=True)
        print(f"| {name} | {N} | {window:g} s | " + " | ".join(cells) + " |", flush=True)


# --- what drives the estimate at tight tolerances (docs/accuracy.md, "What limits the step") --
@njit(cache=True)
def filter_error(err, ab, ipiv, ext, fcoef, par, flags, rowscale, sup, work):
    """A local error ``err`` (N+1, 12) through a step's Newton matrix, in place (Shampine
    1980; Hairer & Wanner II §IV.8, RADAU5's estimate): err ← J⁻¹ (α_m c_rate M err), J the
    kept band LU (``ab``, ``ipiv``, ``ext``, coefficients ``fcoef`` = (c_rate [1/s], c_hist,
    1 − α_m, 1 − α_f)) and the held support's border ``sup`` (constraint rows' right-hand
    side 0, multipliers untouched). On ẏ = λy a component is multiplied by
    1/(1 − (α_f γ/α_m) hλ): a resolved mode keeps its estimate, one with |hλ| ≫ 1 is divided
    by ~|hλ|. M (balance.mass_times, cell means of the box scheme) has no algebraic rows."""
    ncell = err.shape[0] - 1
    c_mass = (1.0 - fcoef[2]) * fcoef[0]           # α_m c_rate of the factor [1/s]
    zb, mz = np.empty(NVAR), np.empty(NVAR)
    work[:] = 0.0
    for j in range(ncell):
        for c in range(NVAR):
            zb[c] = 0.5 * (err[j, c] + err[j + 1, c])
        mass_times(zb, par, flags, mz)
        for c in range(NVAR):
            work[NBC + NVAR * j + c] = c_mass * mz[c] * rowscale[c]
    band_solve(ab, KL, KU, ipiv, work, ext)
    m = sup[B_INTS][I_M]
    if m > 0:                                       # x −= Z (C Z)⁻¹ C x
        C, Z, capinv = sup[B_C], sup[B_Z], sup[B_CAPINV]
        w = np.zeros(m)
        for a in range(m):
            for k in range(ncell + 1):
                for i in range(3):
                    w[a] += C[a, 3 * k + i] * work[NVAR * k + KAP + i]
        for a in range(m):
            d = 0.0
            for b in range(m):
                d += capinv[a, b] * w[b]
            for r in range(work.shape[0]):
                work[r] -= Z[a, r] * d
    for k in range(ncell + 1):
        for c in range(NVAR):
            err[k, c] = work[NVAR * k + c]


def spatial_mean(e):
    """The local error ``e`` (N+1, 12) averaged over neighbouring nodes, (1, 2, 1)/4 inside and
    (1, 1)/2 at the ends: the grid's shortest wave (a node-to-node alternation) is removed,
    a wave of k ds radians per cell is weighted by cos²(k ds/2)."""
    out = np.empty_like(e)
    out[1:-1] = 0.25 * (e[:-2] + 2.0 * e[1:-1] + e[2:])
    out[0], out[-1] = 0.5 * (e[0] + e[1]), 0.5 * (e[-1] + e[-2])
    return out


def instrument(sim, filtered, smooth=False):
    """Replace ``sim``'s error norm by the same estimate (controllers.StepController
    .error_norm: c h³ y‴ from the last four states, per component against
    (atol·scale + rtol·|y|)(h/T)^θ + noise·scale) that also books, per checked attempt, the
    local error vector and — through the kept Newton factor, when the step has one — its
    filtered norm over the raw one; with ``filtered`` the filtered estimate drives the law,
    with ``smooth`` :func:`spatial_mean` of the raw one (nothing is booked then). Returns the record {"ratio": [...], "none": attempts without a kept factor,
    "lte": [(t, h, e (N+1, 6) / scale)]}."""
    from rodfmu.controllers import THETA
    ctl, st, m = sim.controller, sim.stepper, sim.model
    law, vs = ctl.law, m.varscale
    rec = {"ratio": [], "none": 0, "lte": []}
    work = np.empty(st.res.shape)

    def norm(e, y_new, h):
        tol = ((law.atol * vs + law.rtol * np.abs(y_new)) * (h / law.time_scale) ** THETA
               + ctl.noise * vs)[:, :ctl.error_columns]
        return float(np.sqrt(np.mean((e[:, :ctl.error_columns] / tol) ** 2)))

    def error_norm(yd_n, yd_new, y_new, dt):
        if ctl.n_hist < 3:
            return 0.0
        y0, y1, y2 = ctl.y_hist
        h1, h2 = ctl.h_hist
        d3 = (((y_new - y0) / dt - (y0 - y1) / h1) / (dt + h1)
              - ((y0 - y1) / h1 - (y1 - y2) / h2) / (h1 + h2))
        e = 6.0 * ctl.c_err * dt ** 3 / (dt + h1 + h2) * d3
        if smooth:
            return norm(spatial_mean(e), y_new, dt)
        raw = norm(e, y_new, dt)
        rec["lte"].append((sim.t + dt, dt, e[:, :6] / vs[:6]))
        ns = st.newton_state
        if st.full_newton or ns[NS_FACTOR] != 1.0:
            rec["none"] += 1
            return raw
        filter_error(e, st.ab, st.ipiv, st.ext, ns[NS_COEF:NS_COEF + 4], m.par, m.flags,
                     m.rowscale, st.sup, work)
        rec["ratio"].append(norm(e, y_new, dt) / max(raw, 1e-300))
        return norm(e, y_new, dt) if filtered else raw
    ctl.error_norm = error_norm
    return rec


def dominant_mode(lte, t_from):
    """Of the local errors booked after ``t_from`` [s]: the share of Σe² per column (κ, v),
    and the frequency [Hz] where the spectrum of the largest column at its largest node
    peaks, with ω h at the median step h."""
    lte = [r for r in lte if r[0] > t_from]
    t = np.array([r[0] for r in lte])
    e = np.array([r[2] for r in lte])
    cols = np.sum(e ** 2, axis=(0, 1))
    c = int(np.argmax(cols))
    k = int(np.argmax(np.sum(e[:, :, c] ** 2, axis=0)))
    tt = np.linspace(t[0], t[-1], 2 ** 14)
    z = np.interp(tt, t, e[:, k, c])
    spec = np.abs(np.fft.rfft((z - z.mean()) * np.hanning(z.size)))
    f = np.fft.rfftfreq(z.size, tt[1] - tt[0])[int(np.argmax(spec))]
    h = float(np.median([r[1] for r in lte]))
    return cols / cols.sum(), c, k, f, 2.0 * math.pi * f * h


def filter_study(max_steps=2 * 10 ** 5):
    """Does the estimate ask to resolve stiff components (|hλ| ≫ 1)? On the flapping start
    and three of the completion scenes, one run with the unfiltered estimate (the
    controller's) and one driven by the filtered one: steps (rejected), CPU, the filtered
    norm over the raw one (5/50/95 % of the attempts that had a kept factor), how many had
    none; for the flapping start the column and frequency the estimate is made of."""
    named = {name: (setup, N) for name, setup, N, _ in completion_scenes()}
    cases = [("flapping start N = 24", None, 24, 1e-4, 0.1),
             ("flapping start N = 24", None, 24, 1e-6, 0.05),
             ("hard case coarse-dt-damps-torsion", *named["hard case coarse-dt-damps-torsion"],
              1e-3, 0.5),
             ("hard case ff-slack-0.005", *named["hard case ff-slack-0.005"], 1e-5, 0.1),
             ("swirl", *named["swirl: twisted FF, slack 0.62, A = 0.8, F = 1 N/m"], 1e-4, 2.0)]
    print("| scene | rtol = atol | window | unfiltered: steps (rejected), CPU s | filtered: "
          "steps (rejected), CPU s | filtered/raw 5, 50, 95 % | attempts without a factor |")
    print("|---|---|---|---|---|---|---|")
    for name, setup, N, tol, window in cases:
        cells, rec_f = [], None
        for filtered in (False, True):
            if setup is None:
                sim = pi_run(base_state("FF", 0.3, N=N), N, window, tol, None)
            else:
                sim = scene_pi_run(setup, N, tol, window)
            rec = instrument(sim, filtered)
            cpu = time.process_time()
            cell = completion_cell(sim, window, max_steps)
            cells.append(f"{cell}, {time.process_time() - cpu:.1f}")
            if filtered:
                rec_f = rec
            elif setup is None and tol <= 1e-6:
                share, c, k, f, wh = dominant_mode(rec["lte"], window / 2)
                print(f"  {name}, rtol {tol:g}, t > {window / 2:g} s: Σe² per column κ1..3, "
                      f"v1..3 {np.round(share, 3)}; column {c} at node {k} peaks at {f:.0f} Hz, "
                      f"ω h = {wh:.3f}", file=sys.stderr, flush=True)
        q = np.quantile(rec_f["ratio"], [0.05, 0.5, 0.95])
        total = len(rec_f["ratio"]) + rec_f["none"]
        print(f"| {name} | {tol:g} | {window:g} s | {cells[0]} | {cells[1]} | "
              f"{q[0]:.2f}, {q[1]:.2f}, {q[2]:.2f} | {rec_f['none']} of {total} |", flush=True)


def cantilever_scene(numerics, t_end=4.0, amplitude=2.0, duration=1.5):
    """The kicked cantilever of tests/test_adaptive.py (CF, F = 1 N/m, Morison drag, an
    out-of-plane sin² kick of ``amplitude`` [N/m] over ``duration`` [s]), from rest."""
    from rodfmu import Scene
    return Scene.with_ends("CF", fluid=Fluid(drag="morison"), loads=Loads(F=1.0),
                           numerics=numerics, t_end=t_end, outputs=Outputs(every=10 ** 6),
                           perturbation=Perturbation(amplitude=amplitude, plane="out",
                                                     duration=duration))


def cantilever(numerics, t_end=4.0, amplitude=2.0, duration=1.5):
    """A :class:`Simulation` of :func:`cantilever_scene`."""
    return Simulation(cantilever_scene(numerics, t_end, amplitude, duration))


def state_error(sim, y_ref, columns=6, y=None) -> float:
    """RMS over nodes and the first ``columns`` columns (κ, v) of |y − y_ref|/(scale + |y_ref|)
    (``y``: default the simulation's state)."""
    scale = sim.model.varscale[:columns]
    y = sim.y if y is None else y
    d = (y - y_ref)[:, :columns] / (scale + np.abs(y_ref[:, :columns]))
    return float(np.sqrt(np.mean(d ** 2)))


def timed(make, t_end, max_steps=10 ** 7, checkpoints=()):
    """Run ``make()`` to ``t_end`` [s], stopping at ``checkpoints`` [s] on the way; (simulation,
    CPU s, {checkpoint: state}) or (None, message, {})."""
    sim = make()
    cpu = time.process_time()
    states = {}
    try:
        for t in sorted(set(checkpoints) | {t_end}):
            sim.advance_to(t, max_steps=max_steps)
            states[t] = sim.y.copy()
    except Exception as err:                        # noqa: BLE001 - the refusal is the result
        return None, f"refused at t = {sim.t:.3g} s ({type(err).__name__})", {}
    return sim, time.process_time() - cpu, states


def reference(make, t_end, dt_ref, checkpoints=(), n=None):
    """The reference states at ``checkpoints`` and ``t_end`` [s]: Richardson's extrapolation
    dt → 0 of fixed steps 4, 2, 1 × ``dt_ref`` [s] at the order observed on them (rounded to
    an integer ≥ 1: a start from zero rates under a load switched on is first order, from
    consistent ones second order). Returns ({t: y_ref}, report): the report has the observed
    order and the reference's error bound at t_end, the difference between the extrapolations
    from (4, 2) and (2, 1) × dt_ref."""
    runs = []
    n = n or NC
    for k in (4, 2, 1):
        sim, _, states = timed(lambda: make(Numerics(N=n, dt=k * dt_ref)), t_end,
                               checkpoints=checkpoints)
        runs.append(states)
    d_coarse = state_error(sim, runs[1][t_end], y=runs[0][t_end])
    d_fine = state_error(sim, runs[2][t_end], y=runs[1][t_end])
    order = math.log2(d_coarse / d_fine)
    p = max(1, round(order))
    refs = {t: runs[2][t] + (runs[2][t] - runs[1][t]) / (2 ** p - 1) for t in runs[2]}
    coarser = runs[1][t_end] + (runs[1][t_end] - runs[0][t_end]) / (2 ** p - 1)
    bound = state_error(sim, refs[t_end], y=coarser)
    return refs, (f"fixed dt = {4 * dt_ref:g}, {2 * dt_ref:g}, {dt_ref:g} s: observed order "
                  f"{order:.2f}, extrapolated at order {p}; the reference's error at "
                  f"{t_end:g} s ≤ {bound:.2g} (its finest run's own error: {d_fine:.2g})")


def sweep(name, make, t_end, refs, dts, tols, checkpoints=(), n=None, max_steps=10 ** 7):
    """Fixed steps ``dts`` and rtol = atol ``tols`` on one scene (``make(numerics)``) against
    the reference states ``refs`` ({t: y}): rows (kind, dt or rtol, steps, rejected, CPU s,
    error at t_end); for the adaptive runs also error/rtol at each checkpoint."""
    rows = []
    n = n or NC
    for kind, values in (("fixed", dts), ("adaptive", tols)):
        for x in values:
            num = (Numerics(N=n, dt=x) if kind == "fixed" else
                   Numerics(N=n, dt=1e-3, controller="pi", rtol=x, atol=x))
            sim, cpu, states = timed(lambda: make(num), t_end, max_steps, checkpoints)
            if sim is None:
                print(f"{name} {kind} {x:g}: {cpu}", flush=True)
                continue
            e = state_error(sim, refs[t_end])
            rows.append((kind, x, sim.n_steps, sim.n_rejected, cpu, e))
            ratio = ""
            if kind == "adaptive":
                ratio = f", error/rtol {e / x:.3g}"
                if len(states) > 1:
                    ratio += " (at t = " + ", ".join(
                        f"{t:g}: {state_error(sim, refs[t], y=states[t]) / x:.3g}"
                        for t in sorted(states)) + " s)"
            print(f"{name} {kind} {x:g}: {sim.n_steps} steps ({sim.n_rejected} rejected), "
                  f"CPU {cpu:.2f} s, error {e:.3g}{ratio}", flush=True)
    return rows


def equal_error_ratio(rows):
    """Per adaptive row: its attempts (steps + rejections) and CPU over the fixed step's at
    the same error, the fixed curve interpolated log–log (None outside it)."""
    fixed = [(r[5], r[2], r[4]) for r in rows if r[0] == "fixed"]
    out = []
    for r in rows:
        at = cost_at_error(r[5], fixed) if r[0] == "adaptive" else None
        if at is not None:
            out.append((r[1], (r[2] + r[3]) / at[0], r[4] / at[1]))
    return out


NC = 16            # N of the error study


def scenes(n=NC):
    """The three scenes of the error study at N = ``n``: (name, make(numerics), t_end [s],
    finest reference dt [s], checkpoints [s] where the error is also read)."""
    bs = base_state("FF", 0.3, N=n)

    def flap(num):
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=25.0), numerics=num,
                         t_end=2.0, perturbation=Perturbation(amplitude=0.05, plane="in"),
                         outputs=Outputs(every=10 ** 6))
        return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    return (("cantilever", lambda num: cantilever(num), 4.0, 5e-5, (1.0, 2.0)),
            ("flapping start", flap, 2.0, 6.25e-6, (0.5, 1.0)),
            ("short kick", lambda num: cantilever(num, 8.0, 20.0, 0.1), 8.0, 2.5e-5,
             (1.0, 2.0, 4.0)))


def controller(tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7), img=None):
    """Global error against a Richardson reference, error/rtol, and the cost at equal error of
    the adaptive runs against the fixed-step curve, on three scenes; a figure into ``img``."""
    curves = {}
    for name, make, t_end, dt_ref, checkpoints in scenes():
        refs, report = reference(make, t_end, dt_ref, checkpoints)
        print(f"\n{name}, {t_end} s: reference {report}", flush=True)
        dts = (0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125, 0.000625)
        rows = sweep(name, make, t_end, refs, dts, tols, checkpoints)
        for tol, steps, cpu in equal_error_ratio(rows):
            print(f"{name} rtol {tol:g}: attempts / fixed steps at equal error {steps:.2f}, "
                  f"CPU ratio {cpu:.2f}", flush=True)
        curves[name] = rows
    if img:
        plot_controller(curves, img)


def flapping_start(ns=(24, 32), tols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7),
                   max_steps=10 ** 5, smooth=False):
    """The error study's flapping start (2 s from zero rates) at other N: per rtol = atol
    the steps (rejected) and CPU of the adaptive run within ``max_steps``, and error/rtol
    at 0.5, 1 and 2 s against the Richardson reference at the same N. ``smooth``: the
    adaptive runs' estimate through :func:`spatial_mean` (a study)."""
    for n in ns:
        name, make_run, t_end, dt_ref, checkpoints = scenes(n)[1]

        def make(num, make_run=make_run):
            sim = make_run(num)
            if smooth and num.controller == "pi":
                instrument(sim, False, smooth=True)
            return sim
        refs, report = reference(make, t_end, dt_ref, checkpoints, n)
        print(f"\n{name}, N = {n}, {t_end} s: reference {report}", flush=True)
        sweep(f"{name} N = {n}", make, t_end, refs, (), tols, checkpoints, n, max_steps)


def refusal(scene, tol, window=None, last=12):
    """Why a run stops: the flapping start of the error study (``scene`` 'flapping', N = 16,
    2 s) or a completion scene whose name contains ``scene``, at rtol = atol = ``tol``; the
    last attempts (t [s], h [s], status, Newton iterations, last scaled Newton update in
    Newton tolerances, scaled error) and the quantiles of the updates of converged attempts."""
    if scene == "flapping":
        _, make, t_end, _, _ = scenes()[1]
        sim = make(Numerics(N=NC, dt=1e-3, controller="pi", rtol=tol, atol=tol))
    else:
        name, setup, n, t_end = next(c for c in completion_scenes() if scene in c[0])
        sim = scene_pi_run(setup, n, tol, window or t_end)
    t_end = window or t_end
    tol_newton = sim.scene.numerics.newton_tol
    log, attempt = [], sim.stepper.attempt

    def logged(y, yd, t, dt):
        r = attempt(y, yd, t, dt)
        log.append((t, dt, r.status, r.iterations, r.update / tol_newton, r.error))
        return r
    sim.stepper.attempt = logged
    print(f"{scene}, rtol {tol:g}, {t_end:g} s: {completion_cell(sim, t_end, 10 ** 7, True)}")
    for t, h, status, its, upd, err in log[-last:]:
        e = "—" if err is None else f"{err:.3g}"
        print(f"  t = {t:.7g} s, h = {h:.3g} s, {status}, {its} iterations, update "
              f"{upd:.3g} tol, error {e}")
    ups = [r[4] for r in log if r[2] in ("converged", "error")]
    print("  last updates of the converged attempts, 50/90/99/100 %: "
          + ", ".join(f"{q:.3g}" for q in np.quantile(ups, [0.5, 0.9, 0.99, 1.0])) + " tol")


def plot_controller(curves, img):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 4.2))
    for ax, (name, rows) in zip(axes, curves.items()):
        for kind, style in (("fixed", "o-"), ("adaptive", "s-")):
            pts = [r for r in rows if r[0] == kind]
            ax.loglog([r[2] + r[3] for r in pts], [r[5] for r in pts], style,
                      label="fixed dt" if kind == "fixed" else "adaptive, rtol = atol")
            for r in pts:
                ax.annotate(f"{r[1]:g}", (r[2] + r[3], r[5]), fontsize=7,
                            textcoords="offset points", xytext=(3, 3))
        ax.set_title(f"{name} (N = {NC})")
        ax.set_xlabel("steps tried (accepted + rejected)")
        ax.set_ylabel("RMS scaled (κ, v) error at the end")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(img, dpi=110)
    print(f"wrote {img}")


def theta_study(thetas=(0.0, 1.0 / 3.0, 0.5, 1.0), tols=(1e-2, 1e-4, 1e-6)):
    """How the tolerance's exponent θ (a step's error held to tol·(h/T)^θ) shapes error/rtol
    and steps, on the cantilever and the flapping start (references as in controller())."""
    from rodfmu import controllers
    for name, make, t_end, dt_ref, _ in scenes()[:2]:
        refs, _ = reference(make, t_end, dt_ref)
        for theta in thetas:
            controllers.THETA, controllers.K = theta, 3.0 - theta
            for tol in tols:
                num = Numerics(N=NC, dt=1e-3, controller="pi", rtol=tol, atol=tol)
                sim, cpu, _ = timed(lambda: make(num), t_end, max_steps=2 * 10 ** 5)
                verdict = (cpu if sim is None else
                           f"{sim.n_steps} steps ({sim.n_rejected} rejected), error/rtol "
                           f"{state_error(sim, refs[t_end]) / tol:.3g}")
                print(f"{name} θ = {theta:.3g} rtol {tol:g}: {verdict}", flush=True)
        controllers.THETA, controllers.K = 1.0 / 3.0, 3.0 - 1.0 / 3.0


def rows_cost(ns=(16, 32, 64), repeats=3, steps=1000, dt=2e-3):
    """CPU µs per step of the box and the conjugate rows (both held in the step)."""
    print("| N | box: µs/step (Newton/step) | conjugate: µs/step (Newton/step) | conjugate ÷ box |")
    print("|---|---|---|---|")
    for N in ns:
        best = {}
        for _ in range(repeats):
            for rows in ("box", "conjugate"):
                bs = base_state("FF", 0.3, N=N, compatibility=rows)
                sim = Simulation(bs.scene(
                    fluid=Fluid(drag="morison"), loads=Loads(F=10.0),
                    perturbation=Perturbation(amplitude=0.05, plane="out"),
                    numerics=Numerics(N=N, dt=dt, compatibility=rows)),
                    state=bs.state, rates=np.zeros_like(bs.state))
                sim.step()                               # compiled, first factorization
                cpu = time.process_time()
                sim.advance_to(steps * dt)
                per_step = 1e6 * (time.process_time() - cpu) / (sim.n_steps - 1)
                best[rows] = min(best.get(rows, (math.inf, 0.0)),
                                 (per_step, sim.n_newton / sim.n_steps))
        (b, bn), (c, cn) = best["box"], best["conjugate"]
        print(f"| {N} | {b:.0f} ({bn:.2f}) | {c:.0f} ({cn:.2f}) | {c / b:.2f} |", flush=True)


def rows_accuracy(ns=(16, 24, 32, 48, 64, 128), dt=2.5e-3):
    """The flapping limit cycle's frequency, RMS clamp moment and mean clamp force with each
    row at each N, against each row's Richardson extrapolation of its two finest N."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import work_precision as W
    from rodfmu import Rod
    spec = W.FLAPPING
    keys = ("omega", "M0y_rms", "F0z")
    got = {}
    for rows in ("box", "conjugate"):
        for N in ns:
            bs = base_state("FF", spec.slack, rod=Rod(A=0.8), N=N, compatibility=rows)
            sim = Simulation(bs.scene(
                fluid=Fluid(drag="morison"), loads=Loads(F=spec.F),
                perturbation=Perturbation(amplitude=spec.kick, plane="in"),
                numerics=Numerics(N=N, dt=dt, compatibility=rows),
                outputs=Outputs(energies=True, end_loads=True), t_end=spec.t_end),
                state=bs.state, rates=None)
            cpu = time.process_time()
            sim.advance_to(spec.t_end)
            values = W.flapping_values(sim.results, spec)
            got[rows, N] = ({k: values[k] for k in keys}, time.process_time() - cpu)
            print(f"  {rows} N = {N}: " + ", ".join(f"{k} {values[k]:.7g}" for k in keys)
                  + f", CPU {got[rows, N][1]:.1f} s", file=sys.stderr, flush=True)
    coarse, fine = ns[-2], ns[-1]
    ratio = (fine / coarse) ** 2
    limit = {rows: {k: got[rows, fine][0][k] + (got[rows, fine][0][k] - got[rows, coarse][0][k])
                    / (ratio - 1.0) for k in keys} for rows in ("box", "conjugate")}
    for rows in ("box", "conjugate"):
        print(f"{rows} rows' limit (Richardson, N = {coarse}, {fine}): "
              + ", ".join(f"{k} {limit[rows][k]:.7g}" for k in keys))
    print("\n| N | frequency error: box / conjugate | clamp moment RMS error | mean clamp "
          "force error | CPU s: box / conjugate |")
    print("|---|---|---|---|---|")
    for N in ns[:-1]:
        cells = []
        for k in keys:
            e = [abs(got[rows, N][0][k] / limit[rows][k] - 1.0) for rows in ("box", "conjugate")]
            cells.append(f"{e[0]:.2e} / {e[1]:.2e}")
        print(f"| {N} | " + " | ".join(cells)
              + f" | {got['box', N][1]:.1f} / {got['conjugate', N][1]:.1f} |", flush=True)


def undamped(rho_infs=(0.5, 0.3, 0.0), tol=1e-4, t_end=1.0, N=12):
    """The 'pi' controller without drag (docs/supports.md, "What remains", item 4); then, in
    one more run of each rows at ρ∞ = 0.5 through :func:`instrument`, what its estimate holds
    over the last 0.05 s."""
    from rodfmu import SolverError

    def scene(rows, N, t_end, outputs=Outputs(), **numerics):
        """The PF scene without drag from its base state, with these numerics."""
        bs = base_state("PF", 0.4, N=N, compatibility=rows)
        return Simulation(bs.scene(
            loads=Loads(F=10.0), fluid=Fluid(drag="none"),
            perturbation=Perturbation(amplitude=0.5, plane="out"),
            numerics=Numerics(N=N, compatibility=rows, **numerics), outputs=outputs,
            t_end=t_end), state=bs.state, rates=None)

    def run(rows, rho_inf, record=False, N=N):
        sim = scene(rows, N, t_end, dt=0.01, controller="pi", rtol=tol, atol=tol,
                    rho_inf=rho_inf)
        rec = instrument(sim, False) if record else None
        cpu = time.process_time()
        try:
            sim.advance_to(t_end)
            outcome = f"completed {t_end:g} s"
        except SolverError:
            outcome = f"stopped at t = {sim.t:.3f} s, step at its floor"
        return sim, outcome, time.process_time() - cpu, rec
    print("| rows | ρ∞ | 'pi', rtol = atol = 1e-4: outcome | steps (rejected) | CPU s |")
    print("|---|---|---|---|---|")
    for rows in ("box", "conjugate"):
        for rho_inf in rho_infs:
            sim, outcome, cpu, _ = run(rows, rho_inf)
            print(f"| {rows} | {rho_inf:g} | {outcome} | {sim.n_steps} ({sim.n_rejected}) | "
                  f"{cpu:.1f} |", flush=True)
    for n in (16, 24):
        sim, outcome, cpu, _ = run("conjugate", rho_infs[0], N=n)
        print(f"| conjugate, N = {n} | {rho_infs[0]:g} | {outcome} | {sim.n_steps} "
              f"({sim.n_rejected}) | {cpu:.1f} |", flush=True)
    print(f"\nThe estimate at ρ∞ = {rho_infs[0]:g} over the last 0.05 s of an instrumented run "
          "(its numpy copy of the estimate: the run ends a little differently), shares of "
          "κ1 κ2 κ3 v1 v2 v3, and the sign changes of κ2 at its largest node as a frequency:")
    for rows in ("box", "conjugate"):
        sim, outcome, _, rec = run(rows, rho_infs[0], record=True)
        t = np.array([a for a, _, _ in rec["lte"]])
        sel = t > sim.t - 0.05
        e = np.array([x for (_, _, x), keep in zip(rec["lte"], sel) if keep])  # (k, N+1, 6)
        share = (e ** 2).sum(axis=(0, 1))
        node = int(np.argmax((e ** 2).sum(axis=(0, 2))))
        flips = int(np.sum(np.diff(np.sign(e[:, node, 1])) != 0))
        h = np.median([b for (_, b, _), keep in zip(rec["lte"], sel) if keep])
        print(f"  {rows} ({outcome}): shares " + " ".join(f"{v:.3f}" for v in share / share.sum())
              + f"; node {node}: about {flips / 2 / (t[sel][-1] - t[sel][0]):.0f} Hz; median "
              f"step {h:.2e} s", flush=True)
    print("\nThe same scene with a constant fine step (ρ∞ = 0.5), κ2 at 3/4 of the span: RMS of "
          "its second difference in time (what rings at kHz) per 0.05 s, 0.05 … 0.35 s:")
    for rows, n, dt in (("box", N, 2e-5), ("conjugate", N, 2e-5), ("conjugate", 24, 1e-5)):
        sim = scene(rows, n, 0.35, outputs=Outputs(state=True), dt=dt)
        r = sim.run()
        k2 = r["state"][:, int(0.75 * n), 1]
        cells = []
        for a in np.arange(0.05, 0.35 - 1e-9, 0.05):
            x = k2[(r["t"] >= a) & (r["t"] < a + 0.05)]
            cells.append(f"{np.sqrt(np.mean((x[2:] - 2 * x[1:-1] + x[:-2]) ** 2)):.2g}")
        print(f"  {rows}, N = {n}, dt = {dt:g} s: " + ", ".join(cells), flush=True)
        if rows == "conjugate":
            softest = [softest_cell(y, sim.model.par, sim.model.ds) for y in r["state"][::50]]
            ratio, f3 = np.array(softest).T
            print(f"    the softest cell's law, least eigenvalue of sym ∂Φ/∂k̃ over min(EI, GJ): "
                  f"{ratio.max():.2f} … {ratio.min():.2f}; the most compressed cell's f̄3: "
                  f"{f3.max():.0f} … {f3.min():.0f} N", flush=True)


def softest_cell(y, par, ds):
    """(least eigenvalue of the symmetric part of ∂Φ/∂k̃ over min(EI, GJ), least f̄3 [N]) over
    the cells of state ``y``: how far the conjugate rows' cell laws are softened by compression."""
    from rodfmu.core.cell_law import _moment_jacobian, solve_cell_law, stiffnesses
    from rodfmu.core.layout import FRC
    b = np.empty(3)
    stiffnesses(par, b)
    kt, none, c = np.empty(3), np.empty((0, 3)), 0.25 * ds * ds
    ratio, f3 = math.inf, math.inf
    for j in range(y.shape[0] - 1):
        kb = 0.5 * (y[j, KAP:KAP + 3] + y[j + 1, KAP:KAP + 3])
        fb = 0.5 * (y[j, FRC:FRC + 3] + y[j + 1, FRC:FRC + 3])
        solve_cell_law(kb, fb, b, c, kt, none, none)
        J = np.array(_moment_jacobian(*kt, *fb, *b, c)).reshape(3, 3)
        ratio = min(ratio, float(np.linalg.eigvalsh(0.5 * (J + J.T)).min()) / b.min())
        f3 = min(f3, float(fb[2]))
    return ratio, f3


def cost(ns=(16, 64), repeats=3, t_end=5.0):
    """CPU µs per step and Newton iterations per step of the flapping scene (dt = 0.01 s),
    the support held in the step against projected, interleaved, best of ``repeats``."""
    for N in ns:
        best = {}
        for _ in range(repeats):
            for supports in ("step", "projection"):
                sim = flapping(N, 0.01, "box", supports, t_end)
                sim.step()                               # compiled, first factorization
                cpu = time.process_time()
                sim.advance_to(t_end)
                per_step = 1e6 * (time.process_time() - cpu) / (sim.n_steps - 1)
                old = best.get(supports, (float("inf"), 0.0))
                best[supports] = min(old, (per_step, sim.n_newton / sim.n_steps))
        ratio = best["step"][0] / best["projection"][0]
        print(f"N = {N}: step {best['step'][0]:.0f} µs/step ({best['step'][1]:.2f} Newton), "
              f"projection {best['projection'][0]:.0f} µs/step ({best['projection'][1]:.2f}); "
              f"ratio {ratio:.2f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--controller", action="store_true", help="the 'pi' controller only")
    ap.add_argument("--cost", action="store_true", help="CPU per step, step vs projection")
    ap.add_argument("--completion", action="store_true",
                    help="with --controller: only whether the flapping start completes")
    ap.add_argument("--swirl", action="store_true",
                    help="with --controller: whether the swirl's first 10 s complete")
    ap.add_argument("--scenes", nargs="*",
                    help="with --controller: completion on the swirl, PF, HF, CF and every "
                    "hard case (optionally only names containing these words)")
    ap.add_argument("--ns", type=int, nargs="+", help="with --completion: these N")
    ap.add_argument("--tols", type=float, nargs="+", help="with --completion: these rtol")
    ap.add_argument("--rates", nargs="+", choices=("None", "zeros"),
                    help="with --completion: only these starts (default both)")
    ap.add_argument("--max-steps", type=int, help="with --completion: budget of one run")
    ap.add_argument("--theta", action="store_true",
                    help="with --controller: only the tolerance exponent θ study")
    ap.add_argument("--img", help="with --controller: write the work–precision figure here")
    ap.add_argument("--undamped", action="store_true",
                    help="the 'pi' controller on a scene without drag, both rows, three ρ∞")
    ap.add_argument("--rows", action="store_true",
                    help="the box and the conjugate rows' cost per step and accuracy")
    ap.add_argument("--conjugate", action="store_true",
                    help="the box against the conjugate rows: energy, W_supports, drift")
    ap.add_argument("--flapping-start", action="store_true",
                    help="with --controller: the error study's flapping start at --ns "
                    "(default 24, 32) within --max-steps (default 1e5)")
    ap.add_argument("--settle", type=int,
                    help="with --controller: unchecked steps after the start "
                    "(controllers.SETTLE, default 4)")
    ap.add_argument("--refusal", nargs=2, metavar=("SCENE", "RTOL"),
                    help="with --controller: the last attempts of a run that stops "
                    "('flapping' or part of a completion scene's name)")
    ap.add_argument("--window", type=float, help="with --refusal: the run's end [s]")
    ap.add_argument("--smooth", action="store_true", help="with --flapping-start: the "
                    "estimate averaged over neighbouring nodes (a study)")
    ap.add_argument("--filter", action="store_true",
                    help="with --controller: the estimate filtered through the Newton matrix")
    args = ap.parse_args(argv)
    if args.conjugate:
        conjugate_study()
        return
    if args.undamped:
        undamped()
        return
    if args.rows:
        rows_cost()
        rows_accuracy()
        return
    if args.controller:
        if args.settle is not None:
            from rodfmu import controllers
            controllers.SETTLE = args.settle
        if args.refusal:
            refusal(args.refusal[0], float(args.refusal[1]), args.window)
        elif args.scenes is not None:
            scenes_completion(**({"tols": tuple(args.tols)} if args.tols else {}),
                              **({"max_steps": args.max_steps} if args.max_steps else {}),
                              only=args.scenes)
        elif args.swirl:
            swirl_completion()
        elif args.completion:
            completion(**({"ns": tuple(args.ns)} if args.ns else {}),
                       **({"tols": tuple(args.tols)} if args.tols else {}),
                       **({"max_steps": args.max_steps} if args.max_steps else {}),
                       **({"starts": tuple(args.rates)} if args.rates else {}))
        elif args.theta:
            theta_study()
        elif args.filter:
            filter_study()
        elif args.flapping_start:
            flapping_start(**({"ns": tuple(args.ns)} if args.ns else {}),
                           **({"tols": tuple(args.tols)} if args.tols else {}),
                           **({"max_steps": args.max_steps} if args.max_steps else {}),
                           smooth=args.smooth)
        else:
            controller(img=args.img)
        return
    if args.cost:
        cost()
        return
    runs = ((16, 0.01), (16, 0.005), (32, 0.01))
    cases = [(sup, rows, N, dt) for sup, rows in (("step", "box"), ("step", "conjugate"),
                                                  ("projection", "box"),
                                                  ("projection", "geometric"))
             for N, dt in runs]
    table(cases[::3] if args.quick else cases)
    if not args.quick:
        hold()


if __name__ == "__main__":
    main()
