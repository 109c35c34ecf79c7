"""Paper Figs. 6–7: swirl rate ω1 and flip rate ω2 of twisted clamped–clamped rods against F.

Which pre-stresses? The paper's text and captions give L_ee/L ∈ {0.325, 0.350, 0.375}, i.e. slack
1 − L_ee/L ∈ {0.675, 0.650, 0.625}; its swirling section states the range
0.60 ≤ 1 − L_ee/L ≤ 0.675 and Fig. 8(b) pairs L_ee/L = 0.4 with the twisted regime (slack 0.6).
So the numbers are end-to-end ratios, and the base states are the twisted ones past the secondary
bifurcation (slack 0.595 at A = 0.8 in rodfmu). The other reading (slack 0.325–0.375) would give
planar base states that flap, not swirl. One sentence of the paper (§ on A) says
"1 − L_ee/L = 0.625" next to "L_ee/L = 0.325"; that is 0.675, and only 0.675 is twisted at
A = 1.0 in rodfmu (secondary bifurcation 0.670), which fits the paper's remark that the A = 1.0
state is close to its bifurcation.

Grids (rodfmu.sweep.run_sweep on a dask LocalCluster), Morison drag, F switched on at t = 0:
  (a) A = 0.8, slack ∈ {0.625, 0.65, 0.675}, F ∈ {0.5, 1, 2, 3, 4} N/m  (paper Fig. 6 a, b)
  (b) EI and GJ halved, same slacks and forces                     (paper Fig. 6 c, d)
  (c) A = 1.0, slack 0.675, same forces                             (paper Fig. 7)
ω1 is measured over 20–300 s in two ways (see common.swirl_summary): the paper's measure, the
mean of omega3_mid, and the rotation rate of the shape about e3 (mid-span azimuth).
(d) Flips: the time of the first flip at slack 0.65, F = 2 N/m for N ∈ {16, 24, 32, 48}, 1500 s
each, and the growth rate of the swirl's modulation (peak-to-peak of E_T per 40 s window)
that leads to it — the flip is a resolution effect in rodfmu, see docs/paper.md.

    .venv/bin/python examples/paper/fig6_7_swirl_flip_rates.py           # N = 24, dt = 0.02 s
    .venv/bin/python examples/paper/fig6_7_swirl_flip_rates.py --quick   # 4 points, 150 s
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import ROD, SWIRL_T0, WORK, figure, save, swirl_summary, timed  # noqa: E402

SLACKS = [0.625, 0.65, 0.675]            # = 1 − L_ee/L for L_ee/L = 0.375, 0.35, 0.325
FORCES = [0.5, 1.0, 2.0, 3.0, 4.0]       # [N/m]
T_RATES = 300.0                          # [s] record for ω1
FLIP_CASE = {"slack": 0.65, "F": 2.0, "Ns": [16, 24, 32, 48], "t_end": 1500.0}
ROD_CASES = {
    "A = 0.8": ({"A": 0.8}, SLACKS),
    "EI, GJ halved": ({"EI": ROD.EI / 2.0, "A": 0.8}, SLACKS),
    "A = 1.0": ({"A": 1.0}, [0.675]),
}


def spec(rod: dict, slacks, forces, N, dt, t_end, Ns=None) -> dict:
    scene = {"ends": "FF", "t_end": t_end, "rod": dict(rod), "numerics": {"N": N, "dt": dt},
             "outputs": {"energies": True, "end_loads": True, "omega3_mid": True, "every": 10}}
    grid = {"base_state.slack": list(slacks), "loads.F": list(forces)}
    if Ns:
        grid["numerics.N"] = list(Ns)
    return {"scene": scene, "grid": grid,
            "output": {"series": ["omega3_mid", "r_mid", "E_twist", "E_bend"],
                       "final": ["E_twist"], "t_start": SWIRL_T0}}


def sweep(name: str, sp: dict, workers: int, t_rates: float = T_RATES) -> list[dict]:
    from rodfmu.sweep import read_sweep, run_sweep
    WORK.mkdir(parents=True, exist_ok=True)
    out = WORK / f"fig6_7_{name}.h5"
    with timed(f"sweep {name} ({out})"):
        rep = run_sweep(sp, out, n_workers=workers, progress=False)
    for idx, err in rep.failed:
        print(f"  point {idx} failed: {err}")
    rows = [r for r in read_sweep(out) if r["status"] == "ok"]
    for r in rows:
        res = {"t": r["series.t"], "omega3_mid": r["series.omega3_mid"], "r_mid": r["series.r_mid"]}
        r["summary"] = swirl_summary(res, t_swirl=(SWIRL_T0, min(t_rates, res["t"][-1])))
        r["E_twist_mean"] = float(np.mean(r["series.E_twist"][res["t"] >= SWIRL_T0]))
    return rows


def modulation_rate(t, e_twist, window=40.0):
    """Growth rate [1/s] of the peak-to-peak of E_T per ``window`` seconds, fitted from SWIRL_T0
    until that peak-to-peak first exceeds 2.5× its first value (the run-up to the flip)."""
    edges = np.arange(SWIRL_T0, t[-1], window)
    tm = 0.5 * (edges[:-1] + edges[1:])
    amp = np.array([np.ptp(e_twist[(t >= a) & (t < b)]) for a, b in zip(edges[:-1], edges[1:])])
    big = np.flatnonzero(amp > 2.5 * amp[0])
    k = slice(0, big[0] if big.size else amp.size)
    return float(np.polyfit(tm[k], np.log(amp[k]), 1)[0]), int(amp[k].size)


def print_rates(label, rows, t_rates):
    print(f"\n## {label}: omega1 over {SWIRL_T0:g}-{t_rates:g} s")
    print("slack  L_ee/L  F [N/m]  omega1 = <omega3_mid> [rad/s]  omega1 geometric [rad/s]  "
          "<E_T> [J]  sign changes of omega3_mid in record  regime")
    for r in sorted(rows, key=lambda r: (r["base_state.slack"], r["loads.F"])):
        s = r["summary"]
        print(f"{r['base_state.slack']:.3f}  {1 - r['base_state.slack']:.3f}   {r['loads.F']:4.1f}     "
              f"{s['omega1']:.4f}                        {s['omega1_geometric']:.4f}"
              f"                  {r['E_twist_mean']:7.3f}   {s['flips_omega3'].size}   {s['regime']}")
    for slack in sorted({r["base_state.slack"] for r in rows}):
        sel = sorted((r for r in rows if r["base_state.slack"] == slack), key=lambda r: r["loads.F"])
        F = np.array([r["loads.F"] for r in sel])
        for key in ("omega1", "omega1_geometric"):
            w = np.array([r["summary"][key] for r in sel])
            if F.size >= 2:
                p = np.polyfit(F, w, 1)
                r2 = 1 - np.sum((np.polyval(p, F) - w) ** 2) / max(np.sum((w - w.mean()) ** 2), 1e-300)
                print(f"{label} slack {slack}: {key} = {p[0]:.4f} F + {p[1]:+.4f} (R^2 = {r2:.4f})")


def plot(rates, flips, name, setup):
    """ω1 against F per rod case and slack; the flips against N. ``setup`` (N, dt, t_rates)
    goes into the PNG with the points, so that one can be recomputed (spec, swirl_summary)."""
    fig, ax = figure(1, 3, size=(15.0, 4.2))
    data = {**setup, "rates": [{"case": label, "rod": ROD_CASES[label][0], "slack": r["base_state.slack"],
                                "F": r["loads.F"], "omega1": r["summary"]["omega1"],
                                "omega1_geometric": r["summary"]["omega1_geometric"]}
                               for label, rows in rates.items() for r in rows],
            "flips": flips}
    styles = {"A = 0.8": "-", "EI, GJ halved": "--", "A = 1.0": ":"}
    for label, rows in rates.items():
        for slack in sorted({r["base_state.slack"] for r in rows}):
            sel = sorted((r for r in rows if r["base_state.slack"] == slack), key=lambda r: r["loads.F"])
            F = [r["loads.F"] for r in sel]
            lab = f"{label}, L_ee/L = {1 - slack:.3f}"
            ax[0, 0].plot(F, [r["summary"]["omega1_geometric"] for r in sel], "o" + styles[label],
                          ms=4, label=lab)
            ax[0, 1].plot(F, [r["summary"]["omega1"] for r in sel], "s" + styles[label], ms=4, label=lab)
    ax[0, 0].set_title("ω1: rotation rate of the shape about e3", fontsize=9)
    ax[0, 1].set_title("ω1: mean ω3 at mid-span (the paper's measure)", fontsize=9)
    for a in ax[0, :2]:
        a.set_xlabel("F [N/m]")
        a.set_ylabel("ω1 [rad/s]")
        a.legend(fontsize=6)
    if not flips:
        save(fig, name, data)
        return
    Ns = np.array([f["N"] for f in flips])
    tf = np.array([f["t_flip"] for f in flips])
    lam = np.array([f["rate"] for f in flips])
    a = ax[0, 2]
    ok = np.isfinite(tf)
    a.loglog(Ns[ok], tf[ok], "ko-", label="time of the first flip [s]")
    if (~ok).any():
        a.loglog(Ns[~ok], np.full((~ok).sum(), FLIP_CASE["t_end"]), "k^", ms=8,
                 label=f"no flip by {FLIP_CASE['t_end']:g} s")
    a.loglog(Ns, 1.0 / lam, "rs--", label="1 / growth rate of the E_T modulation [s]")
    a.loglog(Ns, (1.0 / lam[1]) * (Ns / Ns[1]) ** 2, "r:", lw=0.8, label="∝ N²")
    a.set_xlabel("N (cells)")
    a.set_title(f"flips: slack {FLIP_CASE['slack']}, F = {FLIP_CASE['F']:g} N/m", fontsize=9)
    a.legend(fontsize=7)
    save(fig, name, data)


def main(argv=None):
    args = common.parse(__doc__, argv, dt=0.02)
    t_rates = 150.0 if args.quick else T_RATES
    rates = {}
    for label, (rod, slacks) in ROD_CASES.items():
        if args.quick and label != "A = 0.8":
            continue
        sl, fs = ([0.65], [1.0, 3.0]) if args.quick else (slacks, FORCES)
        tag = label.replace(" ", "").replace(",", "_").replace("=", "") + f"_N{args.N}_dt{args.dt:g}"
        rows = sweep(tag + ("_quick" if args.quick else ""),
                     spec(rod, sl, fs, args.N, args.dt, t_rates), args.workers, t_rates)
        rates[label] = rows
        print_rates(label, rows, t_rates)
    flips = []
    if not args.quick:
        fc = FLIP_CASE
        rows = sweep(f"flips_slack{fc['slack']}_F{fc['F']:g}_dt{args.dt:g}",
                     spec({"A": 0.8}, [fc["slack"]], [fc["F"]], args.N, args.dt, fc["t_end"],
                          Ns=fc["Ns"]), args.workers)
        print(f"\n## flips at slack {fc['slack']}, F = {fc['F']:g} N/m, dt = {args.dt} s, "
              f"{fc['t_end']:g} s per run")
        print("N    first flip [s]  reversals of the shape's swirl [s]   regime at the end  "
              "modulation growth rate [1/s] (windows)   omega1 geometric [rad/s]")
        for r in sorted(rows, key=lambda r: r["numerics.N"]):
            s = r["summary"]
            t_flip = s["flips_omega3"][0] if s["flips_omega3"].size else math.nan
            rate, nwin = modulation_rate(r["series.t"], r["series.E_twist"])
            flips.append({"N": int(r["numerics.N"]), "t_flip": t_flip, "rate": rate})
            print(f"{int(r['numerics.N']):3d}  {t_flip:8.1f}        {np.round(s['reversals'][:3], 1)}"
                  f"        {s['regime']:8s}          {rate:.5f} ({nwin})"
                  f"                          {s['omega1_geometric']:.4f}")
        Ns = np.array([f["N"] for f in flips], float)
        lam = np.array([f["rate"] for f in flips])
        slope = np.polyfit(np.log(Ns), np.log(lam), 1)[0]
        A = np.column_stack([np.ones_like(Ns), Ns ** -2.0])
        lam_inf, c = np.linalg.lstsq(A[1:], lam[1:], rcond=None)[0]
        print(f"modulation growth rate ~ N^{slope:.2f}; fit lambda = lambda_inf + c/N^2 over "
              f"N >= {int(Ns[1])}: lambda_inf = {lam_inf:+.5f} 1/s, c = {c:.3f}")
        # the same case with half the time step: the flip time is set by N, not by dt
        dt2 = args.dt / 2
        for r in sweep(f"flips_slack{fc['slack']}_F{fc['F']:g}_dt{dt2:g}",
                       spec({"A": 0.8}, [fc["slack"]], [fc["F"]], args.N, dt2, fc["t_end"],
                            Ns=[args.N]), args.workers):
            s = r["summary"]
            rate, _ = modulation_rate(r["series.t"], r["series.E_twist"])
            t_flip = s["flips_omega3"][0] if s["flips_omega3"].size else math.nan
            print(f"dt = {dt2:g} s, N = {args.N}: first flip {t_flip:.1f} s, modulation growth rate "
                  f"{rate:.5f} 1/s, omega1 geometric {s['omega1_geometric']:.4f} rad/s")
    plot(rates, flips, "fig6_7_rates", {"N": args.N, "dt": args.dt, "t_rates": t_rates,
                                        "quick": args.quick})


if __name__ == "__main__":
    main()
