"""Paper Fig. 1(iv) (end load vs L_ee/L, FF and PF), Fig. 2 (secondary bifurcation slack vs A)
and 3D shapes of a planar and a twisted base state.

    .venv/bin/python examples/base_state_figures.py [--N 32] [-o DIR] [--only fig1iv]

Writes the PNGs into -o (default results/ in the current folder; ``-o docs/img`` regenerates
the committed ones). Each PNG carries the numbers it plots as JSON in its text chunk
``rodfmu:data`` (:func:`rodfmu.viz.figdata.figure_data` reads it back), so a test can compare a committed figure
with what this script computes.
"""
import argparse
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rodfmu import Rod
from rodfmu.base_state import base_state, secondary_bifurcation_slack
from rodfmu.viz.figdata import save_figure


SLACKS_1IV = np.linspace(0.02, 0.7, 18)


def save(fig, path: Path, data: dict) -> None:
    """Save ``fig`` as PNG with ``data`` (what it plots) in its text chunk (rodfmu.viz.figdata)."""
    save_figure(fig, path, data, dpi=130)
    print(f"wrote {path}")


def end_loads(ends, slacks, N, rod=Rod()):
    """(compressive end loads -f3(0) [N], branch names) of the base states at ``slacks``."""
    loads, branch = [], []
    for s in slacks:
        bs = base_state(ends, float(s), rod=rod, N=N)
        loads.append(float(-bs.end_loads["F0"][2]))
        branch.append(bs.branch)
    return np.array(loads), branch


def figure_1iv(N, out):
    rod = Rod()
    slacks = SLACKS_1IV
    fig, ax = plt.subplots(figsize=(5, 4))
    data = {"N": N, "A": rod.A, "slack": slacks.tolist()}
    for ends, style in (("FF", "o-"), ("PF", "s-")):
        loads, branch = end_loads(ends, slacks, N, rod)
        data[f"{ends}_load_N"], data[f"{ends}_branch"] = loads.tolist(), branch
        tw = np.array([b == "twisted" for b in branch])
        ax.plot(1 - slacks, loads, style, ms=3, label=f"{ends}")
        if tw.any():
            ax.plot(1 - slacks[tw], loads[tw], "x", color="k", label=f"{ends} twisted (3D)")
        print(ends, "f3(0) [N]:", " ".join(f"{1 - s:.2f}:{p:.2f}" for s, p in zip(slacks, loads)))
    ax.axhline(4 * np.pi ** 2 * rod.EI / rod.L ** 2, ls=":", c="C0", lw=0.8)
    ax.axhline(20.19 * rod.EI / rod.L ** 2, ls=":", c="C1", lw=0.8)
    ax.set_xlabel("$L_{ee}/L$")
    ax.set_ylabel("compressive end load $-f_3(0)$ [N]")
    ax.set_title(f"Base states, A = {rod.A}, N = {N}")
    ax.legend()
    fig.tight_layout()
    save(fig, out / "fig1iv_end_load.png", data)


def bifurcation_slack(A, N):
    """The slack of the secondary bifurcation of FF rods at A (Fig. 2's points)."""
    return secondary_bifurcation_slack(Rod(A=A), N=N, bracket=(0.45, 0.7), xtol=2e-3)


def figure_2(N, out):
    As = [0.6, 0.7, 0.8, 0.9, 1.0]
    slacks = []
    for A in As:
        s = bifurcation_slack(A, N)
        slacks.append(s)
        print(f"A = {A}: secondary bifurcation at slack {s:.4f}")
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(As, slacks, "o-")
    ax.set_xlabel("A = GJ/EI")
    ax.set_ylabel("slack $1 - L_{ee}/L$ at secondary bifurcation")
    ax.set_title(f"FF rods, N = {N}")
    fig.tight_layout()
    save(fig, out / "fig2_bifurcation.png", {"N": N, "A": As, "slack": slacks})


def shapes(N, out):
    fig = plt.figure(figsize=(8, 4))
    data = {"N": N}
    for i, slack in enumerate((0.5, 0.65)):
        bs = base_state("FF", slack, N=N)
        r = bs.centerline
        data[f"slack {slack}"] = {"branch": bs.branch, "E_twist": float(bs.energies["E_twist"]),
                                  "centerline": np.round(r, 6).tolist()}
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.plot(r[:, 0], r[:, 1], r[:, 2], lw=2)
        ax.set_title(f"FF, slack {slack}: {bs.branch}\nE_T = {bs.energies['E_twist']:.2f} J")
        ax.set_xlabel("e1")
        ax.set_ylabel("e2")
        ax.set_zlabel("e3")
    fig.tight_layout()
    save(fig, out / "base_state_shapes.png", data)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--N", type=int, default=32)
    p.add_argument("-o", "--out", type=Path, default=Path("results"),
                   help="folder of the PNGs (default %(default)s; docs/img: the committed ones)")
    p.add_argument("--only", choices=("shapes", "fig1iv", "fig2"), nargs="+",
                   default=("shapes", "fig1iv", "fig2"), help="make only these figures")
    args = p.parse_args()
    make = {"shapes": shapes, "fig1iv": figure_1iv, "fig2": figure_2}
    for name in args.only:
        make[name](args.N, args.out)
