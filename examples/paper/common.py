"""Shared pieces of the paper scripts (examples/paper/fig*.py): paths, scenes, figures, timing.

Every script prints the numbers it measured and saves its figures as paper_<fig>.png in
``-o/--out`` (default ``results/paper`` in the current folder; ``-o docs/img`` regenerates the
committed ones), each with the numbers it plots in the PNG (:mod:`rodfmu.viz.figdata`, read by
tests/test_figures.py). Intermediate results (sweep HDF5 files, time series) are a cache: they go to
``WORK`` = ``rodfmu.io.cache_root()/paper`` (``$RODFMU_CACHE_DIR/paper`` when that is set),
and an interrupted sweep resumes from there without recomputing.
"""
from __future__ import annotations

import argparse
import math
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.io import cache_root

ROOT = Path(__file__).resolve().parents[2]
IMG = ROOT / "docs" / "img"       # the committed figures: written only when -o names it
OUT_DEFAULT = Path("results") / "paper"
WORK = cache_root() / "paper"
ROD = Rod()                       # paper Table 1
N_DEFAULT = 24                    # cells: the production runs (N = 32 checks the convergence)
DT_DEFAULT = 0.01                 # [s]


def scaled_force(F, rod: Rod = ROD):
    """F L³ / (4π² EI) [1]: the follower force density in units of the FF Euler load per length."""
    return np.asarray(F) * rod.L ** 3 / (4.0 * math.pi ** 2 * rod.EI)


def force_from_scaled(f, rod: Rod = ROD):
    """Inverse of :func:`scaled_force` [N/m]."""
    return np.asarray(f) * 4.0 * math.pi ** 2 * rod.EI / rod.L ** 3


def parser(doc: str) -> argparse.ArgumentParser:
    """Command-line options every script shares (resolution, workers, a quick mode)."""
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument("--N", type=int, default=N_DEFAULT, help="cells (default %(default)s)")
    p.add_argument("--dt", type=float, default=DT_DEFAULT, help="time step [s] (default %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="dask workers (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="a coarse, short version (smoke test)")
    p.add_argument("-o", "--out", type=Path, default=OUT_DEFAULT,
                   help="folder of the figures (default %(default)s; docs/img: the committed ones)")
    return p


@contextmanager
def timed(label: str):
    """Print the wall time of a block (the machine is shared: wall times are indicative)."""
    t0 = time.perf_counter()
    yield
    print(f"[wall] {label}: {time.perf_counter() - t0:.1f} s", flush=True)


def figure(nrows: int = 1, ncols: int = 1, size=(6.0, 4.0), **kw):
    """(fig, axes) on an Agg canvas: no pyplot, no global backend change."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


OUT = OUT_DEFAULT                 # set by parse(): the folder of the figures


def parse(doc: str, argv=None, extra=(), **defaults) -> argparse.Namespace:
    """Parse the shared options (see :func:`parser`) and ``extra`` ones, (flag, kwargs) pairs;
    the figures go to ``--out``."""
    global OUT
    p = parser(doc)
    for flag, kwargs in extra:
        p.add_argument(flag, **kwargs)
    p.set_defaults(**defaults)
    args = p.parse_args(argv)
    OUT = args.out
    return args


def save(fig, name: str, data: dict) -> Path:
    """Save ``fig`` as paper_<name>.png in the ``--out`` folder, with ``data`` (the numbers
    it plots) in the PNG (rodfmu.viz.figdata: tests/test_figures.py reads them), and say so."""
    from rodfmu.viz.figdata import save_figure
    path = save_figure(fig, OUT / f"paper_{name}.png", data, dpi=110)
    print(f"[figure] {path}", flush=True)
    return path


def base_scene(ends: str, slack: float, *, N: int, dt: float, rod: Rod = ROD, **sections):
    """(scene, state, rates) starting at rest from the stable base state of ``ends`` at ``slack``.

    ``ends`` 'FF' or 'PF' (rodfmu.base_state); 'CF' starts straight (slack ignored). The scene
    gets ``Numerics(N=N, dt=dt)`` unless ``numerics`` is given; other sections from ``sections``.
    """
    numerics = sections.pop("numerics", Numerics(N=N, dt=dt))
    if ends == "CF":
        return Scene.with_ends("CF", rod=rod, numerics=numerics, **sections), None, None
    from rodfmu.base_state import base_state
    bs = base_state(ends, slack, rod=rod, N=N)
    return bs.scene(numerics=numerics, **sections), bs.state, np.zeros_like(bs.state)


def run(scene: Scene, state=None, rates=None) -> tuple[dict, Simulation]:
    """Run ``scene`` to its t_end from ``state`` (at rest if ``rates`` is zeros)."""
    sim = Simulation(scene, state=state, rates=rates)
    return sim.run(), sim


def azimuth(r, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Unwrapped azimuth [rad] of points ``r`` (n, 3) about ``axis`` (through the origin)."""
    r = np.asarray(r, dtype=float)
    return np.unwrap(np.arctan2(r[:, 1], r[:, 0]))


def moving_mean(t, x, width: float) -> np.ndarray:
    """Centred moving mean of ``x`` over ``width`` [s] (even sampling assumed), same length."""
    n = max(1, int(round(width / float(np.median(np.diff(t))))))
    kernel = np.ones(n) / n
    pad = np.pad(np.asarray(x, float), (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, kernel, mode="valid")


__all__ = ["ROOT", "IMG", "OUT_DEFAULT", "WORK", "ROD", "N_DEFAULT", "DT_DEFAULT", "scaled_force",
           "force_from_scaled", "parser", "timed", "figure", "save", "base_scene", "run",
           "azimuth", "moving_mean", "Fluid", "Loads", "Numerics", "Outputs", "Perturbation",
           "Rod", "Scene", "Simulation"]


# --- swirling ------------------------------------------------------------------------------------
SWIRL_T0 = 20.0        # [s] after the start-up transient of the suddenly applied F


def swirl_summary(res: dict, t_swirl=(SWIRL_T0, 300.0), smooth: float = None) -> dict:
    """Swirl measures of a twisted FF run (``res`` with t, omega3_mid, r_mid).

    - ``omega1``: mean |omega3_mid| over ``t_swirl`` — the paper's measure (Fig. 5c caption),
      from :func:`rodfmu.analysis.swirl_and_flip_rates`;
    - ``omega1_geometric``: |mean rate| at which the mid-span point turns about e3 over
      ``t_swirl`` (the shape's rotation rate) [rad/s];
    - ``flips_omega3``: sign changes of omega3_mid after SWIRL_T0 (the analysis tool's
      hysteresis), and ``reversals``: sign changes of the shape's azimuthal rate averaged over
      ``smooth`` seconds (default: one swirl period), with a band of 25 % of the swirl rate;
    - ``regime``: 'swirl' if the shape still turns at ≥ 50 % of its early rate over the last
      10 % of the record, else 'rocking' (it oscillates about a fixed azimuth).
    """
    from rodfmu.analysis import swirl_and_flip_rates
    t, w3, r = res["t"], res["omega3_mid"], res["r_mid"]
    phi = azimuth(r)
    win = (t >= t_swirl[0]) & (t <= t_swirl[1])
    rate = float(np.polyfit(t[win], phi[win], 1)[0])
    early = swirl_and_flip_rates(t[win], w3[win])
    width = smooth or 2.0 * math.pi / max(abs(rate), 1e-6)
    after = t >= SWIRL_T0
    dphi = moving_mean(t[after], np.gradient(phi[after], t[after]), width)
    band = 0.25 * abs(rate)
    rev = swirl_and_flip_rates(t[after], dphi, hysteresis=band) if band > 0 else None
    flips = swirl_and_flip_rates(t[after], w3[after])
    tail = t >= t[0] + 0.9 * (t[-1] - t[0])
    late = float(np.polyfit(t[tail], phi[tail], 1)[0])
    return {"omega1": early.omega1, "omega1_geometric": abs(rate),
            "omega3_mean": float(np.mean(w3[win])), "swirl_sign": int(np.sign(rate)),
            "flips_omega3": flips.flip_times, "reversals": rev.flip_times if rev else np.empty(0),
            "omega2_reversals": rev.omega2 if rev else math.nan,
            "late_rate": late, "regime": "swirl" if abs(late) >= 0.5 * abs(rate) else "rocking"}
