"""Paper Figs. 4–5: a twisted clamped–clamped base state swirls about e3 under a follower force.

Base state: FF, slack 1 − L_ee/L = 0.60, A = 0.8 (past the secondary bifurcation at 0.595 in
rodfmu, so it is bent *and* twisted; the script says so, and falls back to 0.62 if it is not).
F = 1 N/m switched on at t = 0, Morison drag, no kick. Recorded: the net moment of the follower
force about the midpoint between the clamps (Outputs(follower_moment=True) -> "Mf"), the
energies E_T, E_B, E_S = E_T + E_B and E_K relative to the base state's (E0), the work of the
follower force W_F and of the drag W_drag, and omega3_mid (ω·a3 at mid-span).

The same run at a second resolution (default N = 32 next to N = 24) shows which features are
converged (docs/paper.md, Figs. 4–5: the swirl rate to about 9 %; neither run flips in 1500 s).

    .venv/bin/python examples/paper/fig4_5_swirling.py              # N = 24 and 32, 1500 s
    .venv/bin/python examples/paper/fig4_5_swirling.py --quick      # N = 16, 300 s
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import (ROD, SWIRL_T0, WORK, Loads, Numerics, Outputs, azimuth, figure, save,  # noqa: E402
                    swirl_summary, timed)

from rodfmu.viz.figdata import stride  # noqa: E402

SLACK, SLACK_FALLBACK = 0.60, 0.62
F = 1.0                       # [N/m], paper Fig. 5: |F| = 1 N/m
OUTPUTS = Outputs(energies=True, end_loads=True, omega3_mid=True, follower_moment=True, every=5)


def twisted_state(N: int):
    """The FF base state at SLACK, or at SLACK_FALLBACK if rodfmu finds it planar there."""
    from rodfmu.base_state import base_state
    bs = base_state("FF", SLACK, rod=ROD, N=N)
    if bs.branch != "twisted":
        print(f"base state at slack {SLACK} is {bs.branch}: using slack {SLACK_FALLBACK}")
        bs = base_state("FF", SLACK_FALLBACK, rod=ROD, N=N)
    return bs


def simulate(N: int, dt: float, t_end: float):
    """Run (or load from WORK) the swirl of the twisted base state; returns (bs, results)."""
    from rodfmu import Simulation
    bs = twisted_state(N)
    path = WORK / f"fig4_5_slack{bs.slack:g}_F{F:g}_N{N}_dt{dt:g}_T{t_end:g}.npz"
    if path.exists():
        return bs, dict(np.load(path))
    scene = bs.scene(loads=Loads(F=F), numerics=Numerics(N=N, dt=dt), outputs=OUTPUTS, t_end=t_end)
    with timed(f"N = {N}, dt = {dt} s, {t_end:g} s simulated"):
        sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
        res = sim.run()
    print(f"  steps {sim.n_steps}, Newton iterations/step {sim.n_newton / sim.n_steps:.2f}, "
          f"step cuts {sim.n_rejected}")
    WORK.mkdir(parents=True, exist_ok=True)
    np.savez(path, **res)
    return bs, res


def phase_difference(t, a, b) -> float:
    """Mean phase of b relative to a [rad] (analytic signals; a and b detrended)."""
    from scipy.signal import hilbert
    za, zb = hilbert(a - a.mean()), hilbert(b - b.mean())
    return float(np.angle(np.mean(zb * np.conj(za))))


def report(label, bs, res) -> dict:
    t = res["t"]
    sw = swirl_summary(res)
    win = (t >= SWIRL_T0) & (t <= 300.0)
    M = res["Mf"]
    e0 = {k: float(res[k][0]) for k in ("E_twist", "E_bend", "E_strain", "E_kin")}
    dphase = phase_difference(t[win], M[win, 0], M[win, 1])
    WF, WD = res["W_follower"], res["W_drag"]
    k = t >= SWIRL_T0
    rate_F = np.polyfit(t[k], WF[k], 1)[0]
    rate_D = np.polyfit(t[k], WD[k], 1)[0]
    print(f"## {label}: base state slack {bs.slack}, branch {bs.branch}, E_T0 = {e0['E_twist']:.3f} J, "
          f"E_B0 = {e0['E_bend']:.3f} J, static residual {bs.residual:.1e}")
    print(f"  swirl rate of the shape about e3 (mid-span azimuth, {SWIRL_T0:g}-300 s): "
          f"{sw['omega1_geometric']:.4f} rad/s (period {2 * math.pi / sw['omega1_geometric']:.1f} s), "
          f"direction {sw['swirl_sign']:+d}")
    print(f"  omega3_mid over {SWIRL_T0:g}-300 s: mean {sw['omega3_mean']:+.4f} rad/s, "
          f"range [{res['omega3_mid'][win].min():+.4f}, {res['omega3_mid'][win].max():+.4f}]")
    print(f"  follower moment over {SWIRL_T0:g}-300 s: M3 mean {M[win, 2].mean():+.3f} N m "
          f"(std {M[win, 2].std():.3f}); M1, M2 amplitude {np.sqrt(2) * M[win, 0].std():.3f}, "
          f"{np.sqrt(2) * M[win, 1].std():.3f} N m; phase of M2 relative to M1 "
          f"{math.degrees(dphase):+.1f} deg")
    print(f"  sign changes of omega3_mid after {SWIRL_T0:g} s: {sw['flips_omega3'].size} "
          f"(first at {sw['flips_omega3'][0]:.1f} s)" if sw["flips_omega3"].size else
          f"  sign changes of omega3_mid after {SWIRL_T0:g} s: none up to {t[-1]:g} s")
    print(f"  reversals of the shape's swirl: {np.round(sw['reversals'][:6], 1)}"
          f"{' ...' if sw['reversals'].size > 6 else ''}; regime at the end: {sw['regime']}")
    print(f"  W_F at {t[-1]:g} s = {WF[-1]:.2f} J, W_drag = {WD[-1]:.2f} J, "
          f"rates after {SWIRL_T0:g} s: dW_F/dt = {rate_F:.4f} W, -dW_drag/dt = {-rate_D:.4f} W "
          f"(ratio {-rate_D / rate_F:.4f}); E_balance at end {res['E_balance'][-1]:.2e} J")
    before = win
    for key in ("E_twist", "E_bend", "E_strain", "E_kin"):
        print(f"  {key:8s} relative to E0 over {SWIRL_T0:g}-300 s: "
              f"[{res[key][before].min() - e0[key]:+.3f}, {res[key][before].max() - e0[key]:+.3f}] J")
    return sw


def plot_shape(bs, N):
    """Three orthogonal views and a perspective view of the base state (paper Fig. 4a)."""
    c = bs.centerline
    fig = figure(1, 1, size=(10.0, 3.0))[0]
    fig.clear()
    views = (("front (e1–e3)", 0, 2), ("side (e2–e3)", 1, 2), ("top (e1–e2)", 0, 1))
    mid = 0.5 * (c.max(axis=0) + c.min(axis=0))
    half = 0.55 * np.ptp(c, axis=0).max()           # one scale for every view
    for i, (name, a, b) in enumerate(views):
        ax = fig.add_subplot(1, 4, i + 1)
        ax.plot(c[:, a], c[:, b], "b-")
        ax.plot(c[[0, -1], a], c[[0, -1], b], "ks", ms=4)
        ax.set_xlim(mid[a] - half, mid[a] + half)
        ax.set_ylim(mid[b] - half, mid[b] + half)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=8)
        ax.set_xlabel(f"e{a + 1} [m]", fontsize=7)
        ax.set_ylabel(f"e{b + 1} [m]", fontsize=7)
    ax = fig.add_subplot(1, 4, 4, projection="3d")
    ax.plot(c[:, 0], c[:, 1], c[:, 2], "b-")
    ax.set_title(f"FF base state, slack {bs.slack}, A = {bs.rod.A}", fontsize=8)
    save(fig, "fig4a_base_state", {"slack": bs.slack, "A": bs.rod.A, "N": N, "branch": bs.branch,
                                   "centerline": c})


def series_data(res, keys, n=600) -> dict:
    """The recorded series ``keys`` of ``res`` (and t) thinned to about ``n`` samples (the
    figure draws them all: the PNG keeps every k-th, k = "stride")."""
    k = stride(len(res["t"]), n)
    return {"stride": k, **{key: res[key][::k] for key in ("t", *keys)}}


def plot_time_series(runs, zoom, setup):
    """Paper Fig. 4(b, c) (follower moment) and Fig. 5 (energies, work, omega3_mid);
    ``setup`` (dt, t_end and the N of each run) goes into the PNGs with the series."""
    (label, bs, res), others = runs[0], runs[1:]
    t = res["t"]
    e0 = {key: float(res[key][0]) for key in ("E_twist", "E_bend", "E_strain", "E_kin")}
    data = {**setup, "zoom": zoom, "E0": e0, "label": label,
            **series_data(res, ("Mf", "E_twist", "E_bend", "E_strain", "E_kin", "omega3_mid")),
            "others": [{"label": lab, **series_data(r, ("omega3_mid",))} for lab, _, r in others]}
    fig, ax = figure(3, 2, size=(11.0, 8.0))
    M = res["Mf"]
    for j, (a, b) in enumerate(((t[0], t[-1]), zoom)):
        k = (t >= a) & (t <= b)
        for i, c in enumerate("rgb"):
            ax[0, j].plot(t[k], M[k, i], c, lw=0.6, label=f"M{i + 1}")
        ax[0, j].set_ylabel("follower moment [N m]")
        ax[0, j].legend(fontsize=7, ncol=3)
        for key, c, name in (("E_twist", "b", "E_T"), ("E_bend", "r", "E_B"),
                             ("E_strain", "g", "E_S"), ("E_kin", "k", "E_K")):
            ax[1, j].plot(t[k], res[key][k] - res[key][0], c, lw=0.6, label=f"{name} − E0")
        ax[1, j].set_ylabel("energy − base state [J]")
        ax[1, j].legend(fontsize=7, ncol=4)
        ax[2, j].plot(t[k], res["omega3_mid"][k], "b", lw=0.6, label=label)
        for lab, _, r in others:
            kk = (r["t"] >= a) & (r["t"] <= b)
            ax[2, j].plot(r["t"][kk], r["omega3_mid"][kk], "r", lw=0.5, alpha=0.7, label=lab)
        ax[2, j].set_ylabel("ω3 at mid-span [rad/s]")
        ax[2, j].set_xlabel("t [s]")
        ax[2, j].legend(fontsize=7)
    ax[0, 0].set_title(f"FF slack {bs.slack}, A = {bs.rod.A}, F = {F:g} N/m ({label})", fontsize=9)
    ax[0, 1].set_title(f"zoom {zoom[0]:g}–{zoom[1]:g} s", fontsize=9)
    save(fig, "fig4_5_moment_energy_omega3", data)
    fig, ax = figure(1, 2, size=(11.0, 3.6))
    ax[0, 0].plot(t, res["W_follower"], "m", label="W_F")
    ax[0, 0].plot(t, -res["W_drag"], "c--", label="−W_drag")
    ax[0, 0].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("work [J]")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title("Fig. 5(b): work of the follower force and of the drag", fontsize=9)
    for lab, _, r in runs:
        ax[0, 1].plot(r["t"], azimuth(r["r_mid"]) / (2 * math.pi), lw=0.8, label=lab)
    ax[0, 1].set_xlabel("t [s]")
    ax[0, 1].set_ylabel("turns of the mid-span point about e3")
    ax[0, 1].legend(fontsize=8)
    ax[0, 1].set_title("swirl of the shape (unwrapped azimuth / 2π)", fontsize=9)
    k = stride(len(t), 600)
    save(fig, "fig5_work_azimuth",
         {**setup, "stride": k, "t": t[::k], "W_follower": res["W_follower"][::k],
          "W_drag": res["W_drag"][::k],
          "turns": [{"label": lab, "stride": stride(len(r["t"]), 600),
                     "t": r["t"][::stride(len(r["t"]), 600)],
                     "turns": (azimuth(r["r_mid"]) / (2 * math.pi))[::stride(len(r["t"]), 600)]}
                    for lab, _, r in runs]})


def main(argv=None):
    args = common.parse(__doc__, argv, dt=0.02, extra=(
        ("--t-end", {"type": float, "default": 1500.0, "help": "[s] (default %(default)s)"}),
        ("--N-check", {"type": int, "default": 32, "help": "second resolution (0: none)"})))
    N, t_end, checks = (16, 300.0, []) if args.quick else (args.N, args.t_end, [args.N_check])
    runs = []
    Ns = [N] + [c for c in checks if c]
    for n in Ns:
        bs, res = simulate(n, args.dt, t_end)
        label = f"N = {n}, dt = {args.dt:g} s"
        report(label, bs, res)
        runs.append((label, bs, res))
    plot_shape(runs[0][1], N)
    sw = swirl_summary(runs[0][2])
    t_flip = sw["flips_omega3"][0] if sw["flips_omega3"].size else 0.5 * t_end
    plot_time_series(runs, (max(SWIRL_T0, t_flip - 150.0), min(t_end, t_flip + 100.0)),
                     {"Ns": Ns, "dt": args.dt, "t_end": t_end})


if __name__ == "__main__":
    main()
