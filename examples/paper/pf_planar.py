"""Pinned–clamped (PF) rods flap only in a plane; a follower force toward the pin does nothing.

Paper (abstract, § III C): a PF rod with follower forces toward the clamped end shows only stable
planar flapping; with the force directed from the clamp toward the pin "no dynamical
instability is induced". Clamped–clamped (FF) rods, in contrast, leave the plane under
off-plane perturbations (the secondary instability of the abstract).

Runs (planar base states, Morison drag, N = 24, dt = 0.01 s):
  1. PF at slack 0.1, 0.3, 0.5, F = 20 N/m (above F_cr, see fig3), kick out of plane (along a2);
  2. FF at slack 0.3, F = 20 N/m, the same out-of-plane kick (the contrast);
  3. PF at slack 0.3, F = −5, −10, −20, −40 N/m (toward the pin), kicked in plane and out of it.
Planarity: the largest distance of the centerline from the best plane that contains the
end-to-end axis e3 (the pin and the clamp lie on it), and the twist energy E_T. A rotation of the
whole flapping plane about e3 is allowed (it is the neutral mode of PF and FF rods, see
rodfmu.base_state) and is not counted as leaving the plane.

    .venv/bin/python examples/paper/pf_planar.py           # about 2 minutes on a free core
    .venv/bin/python examples/paper/pf_planar.py --quick
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import Loads, Outputs, Perturbation, base_scene, figure, run, save, timed  # noqa: E402

from rodfmu.viz.figdata import stride  # noqa: E402

F_FLAP = 20.0                                   # [N/m]
F_PIN = [-5.0, -10.0, -20.0, -40.0]             # [N/m], toward the pinned end
KICK = dict(amplitude=0.01, duration=0.5)       # [N/m], [s]
OUTPUTS = Outputs(energies=True, end_loads=True, omega3_mid=True, shape=True, every=5)


def out_of_plane(centerline) -> np.ndarray:
    """(n_samples,) largest distance [m] of the nodes from the best plane containing e3.

    The plane's horizontal direction is the leading right singular vector of the nodes'
    (x, y); the distance is the component along the other one."""
    xy = centerline[:, :, :2]
    out = np.empty(xy.shape[0])
    for i, p in enumerate(xy):
        vt = np.linalg.svd(p, full_matrices=False)[2]
        out[i] = np.abs(p @ vt[1]).max()
    return out


def simulate(ends, slack, F, plane, t_end, N, dt, amplitude=KICK["amplitude"]):
    scene, y0, yd0 = base_scene(ends, slack, N=N, dt=dt, loads=Loads(F=F), outputs=OUTPUTS,
                                perturbation=Perturbation(plane=plane, amplitude=amplitude,
                                                          duration=KICK["duration"]),
                                t_end=t_end)
    with timed(f"{ends} slack {slack} F = {F:g} N/m, kick {plane}, {t_end:g} s"):
        res, _ = run(scene, y0, yd0)
    res["out_of_plane"] = out_of_plane(res["centerline"])
    del res["centerline"], res["quaternions"]
    return res


def describe(label, res):
    from rodfmu.analysis import NoOscillationError, dominant_frequency, growth_rate
    t, x = res["t"], res["r_mid"][:, 0]
    late = t >= 0.75 * t[-1]
    early = (t > 2 * KICK["duration"]) & (t < 0.25 * t[-1])
    oop = res["out_of_plane"]
    line = (f"  {label}: out-of-plane distance max {oop.max():.2e} m (last quarter {oop[late].max():.2e} m), "
            f"E_T max {res['E_twist'].max():.2e} J; r_mid[0] in [{x.min():+.3f}, {x.max():+.3f}] m, "
            f"peak-to-peak early/late {np.ptp(x[early]):.3f}/{np.ptp(x[late]):.3f} m")
    flapping = bool(np.any(np.sign(x) != np.sign(x[0]))) or np.ptp(x[late]) > np.ptp(x[early])
    if flapping:
        try:
            line += f"; flaps at omega {dominant_frequency(t, x, t_start=0.25 * t[-1]).omega:.3f} rad/s"
        except NoOscillationError as exc:
            line += f"; flaps, no settled frequency ({exc})"
    else:
        line += "; no flapping: the disturbance dies out"
        try:
            g = growth_rate(t, x, t_start=2 * KICK["duration"])
            line += f" (envelope fit {g.rate:+.4f} ± {g.stderr:.4f} 1/s)"
        except NoOscillationError:
            pass
    print(line, flush=True)


def main(argv=None):
    args = common.parse(__doc__, argv)
    N, dt = args.N, args.dt
    t_end = 30.0 if args.quick else 100.0
    slacks = [0.3] if args.quick else [0.1, 0.3, 0.5]
    print(f"# PF planar flapping and FF contrast, N = {N}, dt = {dt} s, {t_end:g} s per run")
    flap = {}
    for s in slacks:
        flap[("PF", s)] = simulate("PF", s, F_FLAP, "out", t_end, N, dt)
        describe(f"PF slack {s}, F = {F_FLAP:g}, kick out of plane", flap[("PF", s)])
    flap[("FF", 0.3)] = simulate("FF", 0.3, F_FLAP, "out", 2.0 * t_end, N, dt)
    describe(f"FF slack 0.3, F = {F_FLAP:g}, kick out of plane", flap[("FF", 0.3)])
    if not args.quick:    # the whirl does not depend on the kick's size or on the resolution
        for label, kw in (("kick 1e-6 N/m", dict(amplitude=1e-6)),
                          ("N = 32, dt = dt/2", dict(N=32, dt=dt / 2))):
            r = simulate("PF", 0.3, F_FLAP, "out", 0.3 * t_end, kw.get("N", N), kw.get("dt", dt),
                         amplitude=kw.get("amplitude", KICK["amplitude"]))
            describe(f"PF slack 0.3, F = {F_FLAP:g}, kick out of plane, {label}", r)
    pin = {}
    for F in (F_PIN[1:3] if args.quick else F_PIN):
        for plane in ("in", "out"):
            pin[(F, plane)] = simulate("PF", 0.3, F, plane, t_end, N, dt)
            describe(f"PF slack 0.3, F = {F:g} (toward the pin), kick {plane}", pin[(F, plane)])
    fig, ax = figure(1, 3, size=(15.0, 4.0))
    for (ends, s), r in flap.items():
        ax[0, 0].semilogy(r["t"], np.maximum(r["out_of_plane"], 1e-12), lw=0.8,
                          label=f"{ends} slack {s}, F = {F_FLAP:g}")
        ax[0, 1].plot(r["r_mid"][:, 0], r["r_mid"][:, 1], lw=0.5, label=f"{ends} slack {s}")
    ax[0, 0].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("distance from the flapping plane [m]")
    ax[0, 0].set_title("out-of-plane kick (0.01 N/m along a2, 0.5 s)", fontsize=9)
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].set_aspect("equal")
    ax[0, 1].set_xlabel("mid-span x [m]")
    ax[0, 1].set_ylabel("mid-span y [m]")
    ax[0, 1].set_title("mid-span path seen along e3", fontsize=9)
    ax[0, 1].legend(fontsize=7)
    for (F, plane), r in pin.items():
        if plane == "in":
            ax[0, 2].plot(r["t"], r["r_mid"][:, 0], lw=0.8, label=f"F = {F:g} N/m")
    ax[0, 2].set_xlabel("t [s]")
    ax[0, 2].set_ylabel("mid-span x [m]")
    ax[0, 2].set_title("PF slack 0.3, follower force toward the pin, in-plane kick", fontsize=9)
    ax[0, 2].legend(fontsize=7)

    def series(r, n=500):        # every k-th sample (k = "stride") of what is plotted
        k = stride(len(r["t"]), n)
        return {"stride": k, "t": r["t"][::k], "out_of_plane": r["out_of_plane"][::k],
                "r_mid": r["r_mid"][::k, :2]}
    save(fig, "pf_planar", {"N": N, "dt": dt, "t_end": t_end, "F_flap": F_FLAP,
                            "flap": [{"ends": e, "slack": sl, **series(r)} for (e, sl), r in flap.items()],
                            "pin": [{"F": F, "plane": plane, **series(r)}
                                    for (F, plane), r in pin.items() if plane == "in"]})


if __name__ == "__main__":
    main()
