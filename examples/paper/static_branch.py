"""Static branches of FF and PF rods in the follower force F: folds, Hopf points, stability.

The planar base state (slack 0.3 unless --slack) is followed in F from 0 by pseudo-arclength
continuation (rodfmu.onset.static_branch) through its fold and some way down the branch
beyond it; at every point the eigenvalues near the imaginary axis of the undamped
linearisation, in plane and out of plane (shift-invert, rodfmu.onset.spectrum). Printed: F of
every located event (fold, Hopf with its ω, in-plane divergence, out-of-plane divergence or
Hopf) with the stability of the branch just before it, and the first loss of stability
in plane and in 3D. Figure: F against the mid-span in-plane displacement, stable solid,
unstable dashed, events marked (-o, default results/paper/static_branch.png; the branches it
plots are stored in the PNG, rodfmu.viz.figdata).

    .venv/bin/python examples/paper/static_branch.py                   # N = 24, 32, 48
    .venv/bin/python examples/paper/static_branch.py --Ns 16 --points 24

Branches are kept in WORK (common.py) as JSON: a rerun only computes what is missing.
"""
from __future__ import annotations

import os

# the eigenproblems are small (a few hundred unknowns): BLAS threads only add overhead, and
# on a loaded machine a great deal of it (measured 10x on 2 shared cores)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rodfmu.viz.figdata import save_figure  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import OUT_DEFAULT, ROD, WORK, figure, timed  # noqa: E402

MARKS = {"fold": ("o", "fold"), "hopf": ("*", "Hopf (in plane)"),
         "divergence": ("s", "divergence (in plane)"),
         "divergence_out_of_plane": ("v", "divergence out of plane"),
         "hopf_out_of_plane": ("P", "Hopf out of plane")}


def compute(ends: str, slack: float, N: int, points: int, p_ref: float) -> dict:
    """The branch as plain numbers: F, x_mid [m], M0 [N m], stability per point; events."""
    from rodfmu.onset import static_branch
    br = static_branch(ends, slack, ROD, N, p_end=40.0, p_ref=p_ref, max_points=points)
    T = ROD.time_scale
    pts = [{"F": pt.p, "x_mid": pt.data["x_mid"], "M0": pt.data["M0"],
            "stable_in": pt.data["stable_in"], "stable": pt.data["stable"],
            "lead_in": pt.data["leading"].real, "lead_out": pt.data["leading_out"].real}
           for pt in br.points]
    events = []
    folds = [e["p"] for e in br.events if e["kind"] == "fold"]
    for e in br.events:
        if e["kind"] == "divergence" and any(abs(e["p"] - f) <= 1e-6 * abs(f) for f in folds):
            continue                  # the fold's own real eigenvalue through zero
        d = e["data"]
        om = abs(d["oscillatory" + ("_out" if e["kind"].endswith("out_of_plane") else "")].imag)
        events.append({"kind": e["kind"], "F": e["p"], "index": e["index"], "x_mid": d["x_mid"],
                       "omega": om if e["kind"].startswith("hopf") else 0.0,
                       "stable_before": pts[e["index"]]["stable"],
                       "stable_in_before": pts[e["index"]]["stable_in"]})
    return {"ends": ends, "slack": slack, "N": N, "points": pts, "events": events,
            "stopped": br.stopped, "T": T}


def cached(ends, slack, N, points, p_ref) -> dict:
    path = WORK / f"static_branch_{ends}_{slack:g}_N{N}_{points}_{p_ref:g}.json"
    if path.exists():
        return json.loads(path.read_text())
    with timed(f"{ends} slack {slack:g} N = {N}"):
        result = compute(ends, slack, N, points, p_ref)
    WORK.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))
    return result


def report(b: dict) -> None:
    """One block per branch: its events in order along it, and the first losses."""
    print(f"\n{b['ends']} slack {b['slack']:g} N = {b['N']} ({len(b['points'])} points, "
          f"stopped: {b['stopped']})")
    for e in b["events"]:
        where = "stable" if e["stable_before"] else ("in-plane stable" if e["stable_in_before"]
                                                      else "unstable")
        om = f", omega = {e['omega']:.4f} rad/s" if e["kind"].startswith("hopf") else ""
        print(f"  {e['kind']:24s} F = {e['F']:.4f} N/m{om}  (branch before it: {where})")
    first_in = next((e for e in b["events"] if e["kind"] in ("fold", "hopf", "divergence")), None)
    first_3d = b["events"][0] if b["events"] else None
    if first_in:
        print(f"  first loss in plane: {first_in['kind']} at F = {first_in['F']:.4f} N/m")
    if first_3d:
        print(f"  first loss in 3D:    {first_3d['kind']} at F = {first_3d['F']:.4f} N/m")


def plot(branches, path: Path) -> None:
    cases = sorted({(b["ends"], b["slack"]) for b in branches})
    fig, axes = figure(1, len(cases), size=(5.2 * len(cases), 4.2))
    for ax, (ends, slack) in zip(axes[0], cases):
        rows = sorted((b for b in branches if (b["ends"], b["slack"]) == (ends, slack)),
                      key=lambda b: b["N"])
        for k, b in enumerate(rows):
            color = f"C{k}"
            F = np.array([p["F"] for p in b["points"]])
            x = np.array([p["x_mid"] for p in b["points"]])
            ok = np.array([bool(p["stable"]) for p in b["points"]])
            # one polyline per run of equal stability (short dashed pieces would look solid);
            # a segment between a stable and an unstable point is drawn dashed
            start = 0
            for i in range(1, len(F) + 1):
                if i == len(F) or ok[i] != ok[start]:
                    stop = min(i + 1, len(F)) if not ok[start] or i == len(F) else i
                    lo = start if ok[start] or start == 0 else start - 1
                    ax.plot(F[lo:stop], x[lo:stop], "-" if ok[start] else "--", color=color,
                            lw=1.2, label=f"N = {b['N']}" if start == 0 else None)
                    start = i
            for e in b["events"]:
                mark, _ = MARKS.get(e["kind"], ("x", e["kind"]))
                ax.plot(e["F"], e["x_mid"], mark, color=color, ms=7, mfc="none" if k else color)
        for kind, (mark, label) in MARKS.items():
            if any(e["kind"] == kind for b in rows for e in b["events"]):
                ax.plot([], [], mark, color="k", mfc="none", label=label)
        ax.plot([], [], "k-", label="stable (in and out of plane)")
        ax.plot([], [], "k--", label="unstable")
        ax.set_xlabel("F [N/m]")
        ax.set_ylabel("mid-span in-plane displacement x_mid [m]")
        ax.set_title(f"{ends}, slack {slack:g}: planar static branch", fontsize=9)
        ax.legend(fontsize=6.5)
    # the numbers plotted: every branch as compute() returns it (F, x_mid, stability, events)
    save_figure(fig, path, {"branches": branches}, dpi=130)
    print(f"wrote {path}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--Ns", type=int, nargs="+", default=[24, 32, 48])
    p.add_argument("--ends", nargs="+", default=["FF", "PF"])
    p.add_argument("--slack", type=float, default=0.3)
    p.add_argument("--points", type=int, default=90, help="continuation points per branch")
    p.add_argument("--p-ref", type=float, default=1.0, help="largest F step [N/m]")
    p.add_argument("-o", "--out", type=Path, default=OUT_DEFAULT / "static_branch.png",
                   help="figure (default %(default)s; docs/img/static_branch.png: the committed one)")
    args = p.parse_args(argv)
    branches = [cached(e, args.slack, N, args.points, args.p_ref) for e in args.ends for N in args.Ns]
    for b in branches:
        report(b)
    plot(branches, args.out)


if __name__ == "__main__":
    main()
