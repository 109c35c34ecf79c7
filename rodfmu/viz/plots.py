"""Plots of recorded outputs (``rodfmu plot``): time series and phase portraits, PNG or SVG.

Names are those of the results file (``results/<name>``), with an optional component:
``F0`` (three curves), ``F0[2]``, ``F0.z``, ``F0_z``. Without names, one panel per default
set that the file holds (:data:`DEFAULT_SETS`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .animate import _pretty
from .results import Results, ResultsError

DEFAULT_SETS = {
    "energies": ("E_bend", "E_twist", "E_kin", "W_follower", "W_drag", "W_applied", "W_ends",
                 "E_balance"),
    "end-loads": ("F0", "M0", "FL", "ML"),
    "omega3": ("omega3_mid",),
}
FORMATS = (".png", ".svg")


def _figure(rows: int, size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, 1, squeeze=False, sharex=True)[:, 0]


def _window(t, t_start, t_end):
    lo = t[0] if t_start is None else t_start
    hi = t[-1] if t_end is None else t_end
    keep = (t >= lo - 1e-12) & (t <= hi + 1e-12)
    if not keep.any():
        raise ResultsError(f"no samples in [{lo:g}, {hi:g}] s; the record is "
                           f"[{t[0]:g}, {t[-1]:g}] s")
    return keep


def _draw_series(ax, res: Results, spec: str, keep, t):
    y, label = res.series(spec)
    y = y[keep]
    if y.ndim == 2:
        for i in range(y.shape[1]):
            ax.plot(t, y[:, i], lw=1.0, label=f"{label}[{i}]")
    else:
        ax.plot(t, y, lw=1.0, label=label)


def plot_results(results, output, names: Optional[Sequence[str]] = None, *,
                 sets: Optional[Sequence[str]] = None, phase: Optional[Sequence[str]] = None,
                 t_start: Optional[float] = None, t_end: Optional[float] = None,
                 size=None, dpi: int = 120, verify: bool = True) -> Path:
    """Write a figure of ``results`` to ``output`` (.png or .svg) and return its path.

    - ``names``: one panel with these outputs against t;
    - ``sets``: one panel per default set (``energies``, ``end-loads``, ``omega3``);
      with neither, every default set the file holds;
    - ``phase``: ``[X]`` plots dX/dt against X, ``[X, Y]`` Y against X (a phase portrait).

    The file is checked first (:meth:`Results.open`; ``verify``: its checksum); the figure
    is written to a temporary and renamed (never through a link, never onto a device).
    """
    output = Path(output)
    if output.suffix.lower() not in FORMATS:
        raise ResultsError(f"{output}: plots are {' or '.join(FORMATS)}, got "
                           f"{output.suffix or 'no suffix'!r}")
    from ..io import check_output_target
    try:
        check_output_target(output)
    except ValueError as exc:
        raise ResultsError(str(exc)) from None
    with Results.open(results, verify=verify) as res:
        t_all = res.t
        keep = _window(t_all, t_start, t_end)
        t = t_all[keep]
        if phase:
            if len(phase) not in (1, 2):
                raise ResultsError(f"a phase portrait takes X or X Y, got {list(phase)}")
            x, xlabel = res.series(phase[0])
            if x.ndim != 1:
                raise ResultsError(f"{phase[0]} is a vector: give a component, e.g. "
                                   f"{phase[0]}[0] or {phase[0]}.x")
            x = x[keep]
            if len(phase) == 2:
                y, ylabel = res.series(phase[1])
                if y.ndim != 1:
                    raise ResultsError(f"{phase[1]} is a vector: give a component, e.g. "
                                       f"{phase[1]}[0]")
                y = y[keep]
            else:
                if len(t) < 2:
                    raise ResultsError("dX/dt needs at least two samples")
                y, ylabel = np.gradient(x, t), f"d{xlabel}/dt"
            fig, (ax,) = _figure(1, size or (5.0, 4.5))
            ax.plot(x, y, lw=0.8)
            ax.plot(x[:1], y[:1], "o", color="tab:green", ms=4, label=f"t = {t[0]:g} s")
            ax.plot(x[-1:], y[-1:], "s", color="tab:red", ms=4, label=f"t = {t[-1]:g} s")
            ax.set_xlabel(_pretty(xlabel))
            ax.set_ylabel(_pretty(ylabel) if len(phase) == 2 else ylabel)
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
        else:
            panels: list[tuple[str, list[str]]] = []
            if names:
                for spec in names:
                    res.series(spec)            # a clear error before anything is drawn
                panels.append(("", list(names)))
            else:
                chosen = sets or list(DEFAULT_SETS)
                for key in chosen:
                    if key not in DEFAULT_SETS:
                        raise ResultsError(f"unknown set {key!r}; sets: {', '.join(DEFAULT_SETS)}")
                    present = [n for n in DEFAULT_SETS[key] if n in res]
                    if not present and sets:
                        raise ResultsError(f"{res.path} holds none of the set {key!r} "
                                           f"({', '.join(DEFAULT_SETS[key])}); it holds: "
                                           f"{res.holds()}")
                    if present:
                        panels.append((key, present))
                if not panels:
                    raise ResultsError(f"{res.path} holds none of the default outputs; name "
                                       f"some: it holds {res.holds()}")
            rows = sum(len(p) if key == "end-loads" else 1 for key, p in panels)
            fig, axes = _figure(rows, size or (7.0, 1.9 * rows + 0.6))
            row = 0
            for key, specs in panels:
                groups = [[s] for s in specs] if key == "end-loads" else [specs]
                for group in groups:
                    ax = axes[row]
                    for spec in group:
                        _draw_series(ax, res, spec, keep, t)
                    label = ("energy, work [J]" if key == "energies"
                             else _pretty(group[0]) if len(group) == 1 else ", ".join(group))
                    ax.set_ylabel(label, fontsize=9)
                    ax.legend(fontsize=7, ncol=4, loc="best")
                    ax.grid(alpha=0.3)
                    row += 1
            axes[-1].set_xlabel("t [s]")
            fig.suptitle(res.path.name, fontsize=9)
    from ..io import atomic_path
    with atomic_path(output) as tmp:
        fig.savefig(tmp, dpi=dpi, format=output.suffix.lower()[1:])
    return output
