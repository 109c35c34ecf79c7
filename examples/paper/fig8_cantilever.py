"""Paper Fig. 8(a): a cantilever with a follower force at its free tip (Beck's column in water).

The paper's caption gives f3(L) = −20.2 π² EI/(4L²) = −49.8 EI/L² (22.8 N for Table 1), which is
2.5 times Beck's flutter load 20.05 EI/L² (9.16 N). The number 20.2 is close to Beck's 20.05, so
the caption may mean 20.2 EI/L² (9.23 N, 0.7 % above Beck's load). Both loads are above the
flutter load, so both readings flutter; the script runs both (the caption's value first).

For each load, from the straight rod at rest (Morison drag, paper Table 1):
  planar: an in-plane kick (0.01 N/m along a1 for 0.5 s)            -> planar flapping
  3D:     the same kick, then an out-of-plane one (along a2, 0.5 s) -> whirling ("swirling")
Measured: the tip's lateral amplitude and frequency, its distance from the axis e3, the rate at
which it turns about e3 and whether that rate ever changes sign (a flip), omega3_mid; limit
cycles: tip speed against tip height (the paper's Fig. 8a(i)) and the phase portrait of the
tip's lateral displacement.

    .venv/bin/python examples/paper/fig8_cantilever.py           # N = 24, dt = 0.01 s, 60 s
    .venv/bin/python examples/paper/fig8_cantilever.py --quick   # 20 s
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import ROD, Loads, Numerics, Outputs, Perturbation, Scene, Simulation, figure, save, timed  # noqa: E402

from rodfmu.viz.figdata import stride  # noqa: E402

BECK = 20.05 * ROD.EI / ROD.L ** 2                      # [N] flutter load without drag
LOADS = {"caption: 20.2 π² EI/(4L²)": 20.2 * math.pi ** 2 / 4.0 * ROD.EI / ROD.L ** 2,
         "20.2 EI/L²": 20.2 * ROD.EI / ROD.L ** 2}
KICK = dict(amplitude=0.01, duration=0.5)               # [N/m], [s]
OUTPUTS = Outputs(energies=True, end_loads=False, omega3_mid=True, shape=True, every=5)


def scene(P, plane, t_end, N, dt) -> Scene:
    return Scene.with_ends("CF", rod=ROD, loads=Loads(P_tip=P), numerics=Numerics(N=N, dt=dt),
                           perturbation=Perturbation(plane=plane, **KICK), outputs=OUTPUTS,
                           t_end=t_end)


def simulate(P, mode, t_end, N, dt) -> dict:
    """'planar': in-plane kick; '3d': in-plane kick, then (a new Simulation from that state,
    whose clock restarts at 0 so that its kick applies) an out-of-plane one."""
    with timed(f"P = {P:.3f} N, {mode}, {t_end:g} s"):
        first = Simulation(scene(P, "in", KICK["duration"] if mode == "3d" else t_end, N, dt))
        res = first.run()
        if mode == "3d":
            second = Simulation(scene(P, "out", t_end - KICK["duration"], N, dt),
                                state=first.y, rates=first.yd)
            r2 = second.run()
            res = {k: np.concatenate([res[k], r2[k][1:]]) for k in r2}
            res["t"] = np.concatenate([first.results["t"], KICK["duration"] + r2["t"][1:]])
    return res


def measure(label, res) -> dict:
    from rodfmu.analysis import NoOscillationError, dominant_frequency
    t = res["t"]
    tip = res["centerline"][:, -1, :]
    vel = np.gradient(tip, t, axis=0)
    late = t >= 0.5 * t[-1]
    rad = np.hypot(tip[:, 0], tip[:, 1])
    phi = np.unwrap(np.arctan2(tip[:, 1], tip[:, 0]))
    dphi = np.gradient(phi, t)
    out = {"label": label, "t": t, "tip": tip, "vel": vel, "late": late,
           "x_amp": 0.5 * np.ptp(tip[late, 0]), "y_amp": 0.5 * np.ptp(tip[late, 1]),
           "r_min": rad[late].min(), "r_max": rad[late].max(),
           "turn_rate": float(np.polyfit(t[late], phi[late], 1)[0]),
           "turn_sign_changes": int(np.sum(np.diff(np.sign(dphi[late])) != 0)),
           "w3": (res["omega3_mid"][late].min(), res["omega3_mid"][late].max()),
           "centerline": res["centerline"]}
    try:
        est = dominant_frequency(t, tip[:, 0], t_start=0.25 * t[-1])
        out["omega"], out["settled"] = est.omega, est.t_transient
    except NoOscillationError as exc:
        out["omega"], out["settled"] = math.nan, str(exc)
    print(f"  {label}: tip lateral half-range over the second half: x {out['x_amp']:.3f} m, "
          f"y {out['y_amp']:.3g} m; tip x frequency {out['omega']:.4f} rad/s (settled from "
          f"{out['settled']})")
    if out["y_amp"] > 1e-6:    # the azimuth about e3 means something only off the plane
        print(f"    tip distance from e3 in [{out['r_min']:.3f}, {out['r_max']:.3f}] m; it turns "
              f"about e3 at {out['turn_rate']:+.4f} rad/s; sign changes of that rate in the "
              f"second half (flips): {out['turn_sign_changes']}; omega3_mid in "
              f"[{out['w3'][0]:+.4f}, {out['w3'][1]:+.4f}] rad/s")
    return out


def curve_data(m, n=500) -> dict:
    """The plotted curves of one run (its second half, every k-th sample, k = "stride") and
    its shape at the end."""
    k = m["late"]
    step = stride(int(k.sum()), n)
    return {"label": m["label"], "stride": step, "t": m["t"][k][::step],
            "tip": m["tip"][k][::step], "speed": np.linalg.norm(m["vel"][k], axis=1)[::step],
            "vx": m["vel"][k, 0][::step], "end_shape": m["centerline"][-1],
            "omega": m["omega"], "x_amp": m["x_amp"], "y_amp": m["y_amp"]}


def plot(cases, name, setup):
    """The limit cycles and end shapes; ``setup`` (N, dt, t_end) goes into the PNG with them."""
    fig, ax = figure(len(cases), 4, size=(15.0, 3.6 * len(cases)))
    data = {**setup, "cases": [{"load": load_label, "P": P, "planar": curve_data(planar),
                                "whirl": curve_data(whirl)}
                               for load_label, P, planar, whirl in cases]}
    for row, (load_label, P, planar, whirl) in enumerate(cases):
        a = ax[row]
        for m, c in ((planar, "g"), (whirl, "b")):
            k = m["late"]
            a[0].plot(m["tip"][k, 2], np.linalg.norm(m["vel"][k], axis=1), c, lw=0.8, label=m["label"])
            a[1].plot(m["tip"][k, 0], m["vel"][k, 0], c, lw=0.8, label=m["label"])
            a[2].plot(m["tip"][k, 0], m["tip"][k, 1], c, lw=0.8, label=m["label"])
        a[0].set_xlabel("tip height e3 [m]")
        a[0].set_ylabel("tip speed [m/s]")
        a[0].set_title(f"P = {P:.2f} N ({load_label}) = {P / BECK:.2f} × Beck", fontsize=8)
        a[1].set_xlabel("tip x [m]")
        a[1].set_ylabel("tip dx/dt [m/s]")
        a[2].set_xlabel("tip x [m]")
        a[2].set_ylabel("tip y [m]")
        a[2].set_aspect("equal")
        a[2].set_title("tip path seen along e3", fontsize=8)
        for a_ in a[:3]:
            a_.legend(fontsize=7)
        fig.delaxes(a[3])
        a3 = fig.add_subplot(len(cases), 4, 4 * row + 4, projection="3d")
        for m, c in ((planar, "g"), (whirl, "b")):
            c3 = m["centerline"][-1]
            a3.plot(c3[:, 0], c3[:, 1], c3[:, 2], c, label=m["label"])
        a3.set_title("shapes at the end", fontsize=8)
    save(fig, name, data)


def main(argv=None):
    args = common.parse(__doc__, argv)
    t_end = 20.0 if args.quick else 60.0
    print(f"# Fig. 8(a), N = {args.N}, dt = {args.dt} s, {t_end:g} s; Beck's load {BECK:.3f} N")
    cases = []
    for label, P in LOADS.items():
        print(f"## P = {P:.3f} N = {P * ROD.L ** 2 / ROD.EI:.2f} EI/L^2 ({label}), {P / BECK:.3f} x Beck")
        planar = measure("planar kick", simulate(P, "planar", t_end, args.N, args.dt))
        whirl = measure("in-plane then out-of-plane kick", simulate(P, "3d", t_end, args.N, args.dt))
        cases.append((label, P, planar, whirl))
    plot(cases, "fig8_cantilever", {"N": args.N, "dt": args.dt, "t_end": t_end})


if __name__ == "__main__":
    main()
