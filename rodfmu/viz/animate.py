"""Movies of a results file: the rod in 3D with its supports, a mid-span trace, a time stamp and
a panel of scalar outputs (``rodfmu animate``).

Everything is drawn once; each frame only moves the artists' data (segments, marker
positions, the panel's cursor) and the figure is rendered by Agg and piped to the ffmpeg
binary that ``imageio-ffmpeg`` ships (MP4, H.264, or GIF with a palette), so nothing
beyond the Python packages is needed and thousands of frames stay cheap.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from ..extras import require
from .results import FIELDS, Results, ResultsError, frame_indices, mid_span, nodal_field

DEFAULT_PANEL = ("E_kin", "E_strain", "omega3_mid")
SUPPORT_STYLE = {          # marker and colour of each end kind
    "clamped": ("s", "0.15"),
    "driven": ("s", "tab:red"),
    "sliding": ("D", "tab:purple"),
    "pinned": ("o", "tab:blue"),
}


@dataclass
class MovieInfo:
    """What :func:`animate` wrote."""
    path: Path
    frames: int
    width: int
    height: int
    fps: float
    seconds: float          # wall time of the rendering


def _ffmpeg_path() -> str:
    # imageio-ffmpeg ships its own ffmpeg; MissingExtra names the extra that brings it
    return require("imageio_ffmpeg", "a movie").get_ffmpeg_exe()


class RodFigure:
    """A figure with the rod (3D) and a panel of scalars, updated in place per sample index."""

    def __init__(self, res: Results, indices: np.ndarray, *, field: Optional[str] = None,
                 panel: Sequence[str] = DEFAULT_PANEL, trace: bool = True,
                 size=(6.4, 7.2), dpi: int = 100, title: Optional[str] = None,
                 cmap: str = "viridis", linewidth: float = 3.0, elev: float = 20.0,
                 azim: float = -60.0):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        res.require_shape("a movie")
        check_frame_size(size, dpi)
        self.res, self.indices = res, np.asarray(indices, dtype=int)
        lo, hi = int(self.indices.min()), int(self.indices.max()) + 1
        self._offset = lo
        self.t = res.t
        self.centerline = res.group["centerline"][lo:hi]         # only the window is read
        self.mid = mid_span(res)[lo:hi] if trace else None
        self.panel = [p for p in panel if p in FIELDS or _has_series(res, p)]
        self.values = None
        if field is not None:
            if field not in FIELDS:
                raise ResultsError(f"unknown field {field!r}; fields: {', '.join(FIELDS)}")
            self.values = nodal_field(res, field)[lo:hi]
            cells = 0.5 * (self.values[:, 1:] + self.values[:, :-1])
            self._cells = cells
        self.fig = Figure(figsize=size, dpi=dpi)
        FigureCanvasAgg(self.fig)
        w, h = (int(round(s * dpi)) for s in size)
        if w % 2 or h % 2:
            raise ResultsError(f"the frame size {w}×{h} px must be even (H.264); change size or dpi")
        n_panel = len(self.panel)
        right = 0.86 if field is not None else 0.98
        ratios = [4.4] + [1.6 if p in FIELDS else 1.0 for p in self.panel]
        grid = self.fig.add_gridspec(1 + n_panel, 1, height_ratios=ratios,
                                     left=0.13, right=right, top=0.96, bottom=0.06, hspace=0.12)
        ax = self.fig.add_subplot(grid[0], projection="3d")
        ax.set_position(grid[0].get_position(self.fig).expanded(1.2, 1.0))
        self.ax = ax
        shown = self.centerline[self.indices - lo]
        pts = shown.reshape(-1, 3)
        if self.mid is not None:
            pts = np.vstack([pts, self.mid])
        lo_xyz, hi_xyz = pts.min(axis=0), pts.max(axis=0)
        span = max(float((hi_xyz - lo_xyz).max()), 1e-9)
        centre = 0.5 * (lo_xyz + hi_xyz)
        half = np.maximum(0.5 * (hi_xyz - lo_xyz), 0.08 * span) + 0.04 * span
        for setter, c, hw in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, half):
            setter(c - hw, c + hw)
        ax.set_box_aspect(tuple(2 * half))
        from matplotlib.ticker import MaxNLocator
        for axis, hw in zip((ax.xaxis, ax.yaxis, ax.zaxis), half):
            axis.set_major_locator(MaxNLocator(nbins=5 if hw > 0.2 * span else 2))
        ax.set_xlabel("x [m]", labelpad=-6)
        ax.set_ylabel("y [m]", labelpad=-6)
        ax.set_zlabel("z [m]", labelpad=-6)
        ax.tick_params(labelsize=7, pad=-2)
        ax.view_init(elev=elev, azim=azim)
        first = self.centerline[self.indices[0] - lo]
        self.rod = Line3DCollection(_segments(first), linewidths=linewidth, capstyle="round")
        if self.values is not None:
            from matplotlib.colors import Normalize
            vmin, vmax = float(np.min(self._cells)), float(np.max(self._cells))
            if vmax - vmin < 1e-12 * max(1.0, abs(vmax)):
                vmin, vmax = vmin - 0.5, vmax + 0.5
            self.rod.set_cmap(cmap)
            self.rod.set_norm(Normalize(vmin, vmax))
            self.rod.set_array(self._cells[self.indices[0] - lo])
            label, unit = FIELDS[field]
            box = grid[0].get_position(self.fig)
            cax = self.fig.add_axes([0.87, box.y0 + 0.2 * box.height, 0.025, 0.6 * box.height])
            cb = self.fig.colorbar(self.rod, cax=cax)
            cb.set_label(f"{label} [{unit}]", fontsize=8, labelpad=1)
            cb.ax.tick_params(labelsize=7)
        else:
            self.rod.set_color("tab:orange")
        ax.add_collection3d(self.rod)
        self.supports = []
        for end, kind in zip((0, -1), res.end_kinds):
            if kind in SUPPORT_STYLE:
                marker, colour = SUPPORT_STYLE[kind]
                p = first[end]
                art, = ax.plot([p[0]], [p[1]], [p[2]], marker=marker, ms=9, color=colour,
                               mfc="none" if kind == "pinned" else colour, mew=2, ls="none")
                self.supports.append((end, art))
        if self.mid is not None:
            self.trace, = ax.plot([], [], [], color="0.45", lw=0.8)
            self.mid_dot, = ax.plot([], [], [], "o", color="0.3", ms=3)
        self.stamp = self.fig.text(0.03, 0.975, "", fontsize=10, family="monospace", va="top")
        if title:
            self.fig.text(0.97, 0.975, title, fontsize=9, ha="right", va="top")
        self.cursors = []
        t = self.t[lo:hi]
        for row, name in enumerate(self.panel):
            pax = self.fig.add_subplot(grid[1 + row])
            if name in FIELDS:              # the field along s against t: a space-time map
                values = (self.values if name == field else nodal_field(res, name)[lo:hi])
                label, unit = FIELDS[name]
                image = pax.imshow(values.T, origin="lower", aspect="auto", cmap=cmap,
                                   interpolation="nearest",
                                   extent=(t[0], t[-1], 0.0, res.ds * (values.shape[1] - 1)))
                pax.set_ylabel("s [m]", fontsize=7, labelpad=2)
                pax.text(0.995, 0.95, f"{label} [{unit}]", transform=pax.transAxes, ha="right",
                         va="top", fontsize=7, color="w")
                del image
            else:
                y, label = res.series(name)
                pax.plot(t, y[lo:hi], lw=1.0, color=f"C{row}")
                pax.set_ylabel(_pretty(label), fontsize=7, labelpad=2)
            pax.set_xlim(t[self.indices[0] - lo], t[self.indices[-1] - lo] + 1e-12)
            pax.tick_params(labelsize=7, pad=1)
            if name not in FIELDS:
                pax.grid(alpha=0.3)
            if row < len(self.panel) - 1:
                pax.tick_params(labelbottom=False)
            else:
                pax.set_xlabel("t [s]", fontsize=8, labelpad=1)
            self.cursors.append(pax.axvline(t[0], color="w" if name in FIELDS else "k", lw=0.8))
        self.width, self.height = w, h
        self._moving = [self.rod] + [art for _, art in self.supports] + self.cursors + [self.stamp]
        if self.mid is not None:
            self._moving += [self.trace, self.mid_dot]
        for art in self._moving:
            art.set_animated(True)
        self._background = None

    def render(self, index: int) -> np.ndarray:
        """The frame of sample ``index`` as an (height, width, 4) uint8 RGBA array (a view of the
        canvas buffer, valid until the next call). The static parts (axes, panes, ticks, the
        panel's curves) are drawn once and restored from a copy; only moving artists are drawn."""
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        self.show(index)
        self.rod.do_3d_projection()
        for art in self._moving:
            (art.axes or self.fig).draw_artist(art)
        return np.asarray(canvas.buffer_rgba())

    def show(self, index: int) -> None:
        """Move every artist to recorded sample ``index``."""
        k = index - self._offset
        c = self.centerline[k]
        self.rod.set_segments(_segments(c))
        if self.values is not None:
            self.rod.set_array(self._cells[k])
        for end, art in self.supports:
            p = c[end]
            art.set_data_3d([p[0]], [p[1]], [p[2]])
        if self.mid is not None:
            start = self.indices[0] - self._offset
            path = self.mid[start:k + 1]
            self.trace.set_data_3d(path[:, 0], path[:, 1], path[:, 2])
            m = self.mid[k]
            self.mid_dot.set_data_3d([m[0]], [m[1]], [m[2]])
        t = self.t[index]
        self.stamp.set_text(f"t = {t:8.2f} s")
        for cursor in self.cursors:
            cursor.set_xdata([t, t])

    def frame_data(self, index: int) -> dict:
        """The numbers the still of sample ``index`` shows: its time, the centerline, the
        colouring field at the nodes and the panel's scalars at that time (the panel's
        curves are the results file's series; they are not repeated here)."""
        k = index - self._offset
        data = {"t": float(self.t[index]), "index": int(index),
                "centerline": self.centerline[k].tolist()}
        if self.values is not None:
            data["field"] = self.values[k].tolist()
        data["panel"] = {name: np.asarray(self.res.series(name)[0][index]).tolist()
                         for name in self.panel if name not in FIELDS}
        return data

    def save_png(self, index: int, path) -> Path:
        """One still (PNG) of sample ``index``, with :meth:`frame_data` in its text chunk
        (:func:`rodfmu.viz.figdata.figure_data` reads it back)."""
        from .figdata import save_png
        return save_png(self.render(index)[..., :3], path, self.frame_data(index))


UNITS = {"E_": "J", "W_": "J", "F0": "N", "FL": "N", "M0": "N m", "ML": "N m", "Mf": "N m",
         "omega3_mid": "rad/s", "r_mid": "m"}


def _pretty(label: str) -> str:
    """An output name with its unit, for axis labels."""
    for prefix, unit in UNITS.items():
        if label.startswith(prefix):
            return f"{label} [{unit}]"
    return label


def _segments(c: np.ndarray) -> np.ndarray:
    return np.stack([c[:-1], c[1:]], axis=1)


def _has_series(res: Results, spec: str) -> bool:
    try:
        res.series(spec)
    except ResultsError:
        return False
    return True


def animate(results: str | os.PathLike, output: str | os.PathLike, *, field: Optional[str] = None, fps: float = 25.0,
            speed: float = 1.0, t_start: Optional[float] = None, t_end: Optional[float] = None,
            panel: Optional[Sequence[str]] = None, trace: bool = True,
            size: tuple[float, float] = (6.4, 7.2),
            dpi: int = 100, title: Optional[str] = None, progress: bool = True,
            bitrate: int = 2400, elev: float = 20.0, azim: float = -60.0,
            verify: bool = True) -> MovieInfo:
    """Write a movie (``.mp4`` or ``.gif``) of the results file ``results``.

    One frame every ``speed / fps`` simulated seconds of ``[t_start, t_end]`` (default: the
    whole record), each showing the nearest recorded sample; ``speed`` is simulated seconds per
    second of movie. ``field`` colours the rod (``curvature``, ``twist``, ``speed``,
    ``tension``); ``panel`` lists scalar outputs drawn below (default: those of
    ``E_kin, E_strain, omega3_mid`` that were recorded; ``[]`` for none); a field name in
    ``panel`` draws that field along s against t (a space-time map). Names given in ``panel``
    that the file lacks are an error. Bounded before anything is drawn: at most
    :data:`~rodfmu.viz.results.MAX_FRAMES` frames and :data:`MAX_FRAME_BYTES` per frame; the
    file is checked first (:meth:`Results.open`, ``verify``: its checksum) and the movie
    written to a temporary and renamed.
    """
    from ..io import atomic_path, check_output_target
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ResultsError(f"{output}: a movie is .mp4 or .gif, got {suffix or 'no suffix'!r}")
    try:
        check_output_target(output)
    except ValueError as exc:
        raise ResultsError(str(exc)) from None
    with Results.open(results, verify=verify) as res:
        if panel is None:
            panel = DEFAULT_PANEL
        else:
            for name in panel:
                if name in FIELDS:
                    nodal_field(res, name)    # a clear error if the file cannot give it
                else:
                    res.series(name)          # a clear error for a name the file lacks
        indices = frame_indices(res.t, fps, speed, t_start, t_end)
        fig = RodFigure(res, indices, field=field, panel=panel, trace=trace, size=size, dpi=dpi,
                        title=title, elev=elev, azim=azim)
        output.parent.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        _ffmpeg_path()
        if suffix == ".mp4":
            opts = dict(codec="libx264", pix_fmt_out="yuv420p", bitrate=f"{bitrate}k",
                        macro_block_size=2)
        else:   # frames first to a lossless file, then a palette from all of them (see _to_gif)
            opts = dict(codec="ffv1", pix_fmt_out="bgr0", macro_block_size=1)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(indices), unit="frame", desc=output.name)
        try:
            with atomic_path(output) as tmp:
                if suffix == ".mp4":
                    _write_frames(tmp, fig, indices, fps, opts, bar)
                else:
                    fd, frames = tempfile.mkstemp(prefix=".tmp-frames-", suffix=".mkv",
                                                  dir=tmp.parent)
                    os.close(fd)
                    try:
                        _write_frames(Path(frames), fig, indices, fps, opts, bar)
                        _to_gif(Path(frames), tmp)
                    finally:
                        os.remove(frames)
        finally:
            if bar is not None:
                bar.close()
        seconds = time.perf_counter() - start
    return MovieInfo(output, len(indices), fig.width, fig.height, fps, seconds)


def _write_frames(path: Path, fig, indices, fps, opts, bar) -> None:
    """Render the frames ``indices`` of ``fig`` into the video file ``path`` (ffmpeg)."""
    import imageio_ffmpeg
    writer = imageio_ffmpeg.write_frames(str(path), (fig.width, fig.height), fps=fps,
                                         pix_fmt_in="rgba", quality=None,
                                         ffmpeg_log_level="error", **opts)
    writer.send(None)
    for i in indices:
        writer.send(np.ascontiguousarray(fig.render(int(i))))
        if bar is not None:
            bar.update(1)
    writer.close()


MAX_FRAME_BYTES = 256 * 2 ** 20      # RGBA bytes of one movie frame (8192 x 8192 px)
MAX_DPI = 1200


def check_frame_size(size, dpi) -> None:
    """A ResultsError, with the numbers, for a frame of ``size`` [inch] at ``dpi`` that is not
    positive and finite or would hold more than MAX_FRAME_BYTES of RGBA pixels."""
    if not 1 <= dpi <= MAX_DPI:       # text and lines scale with dpi: 1e6 dpi needs GBs
        raise ResultsError(f"--dpi must be in [1, {MAX_DPI}], got {dpi!r}")
    w, h = (float(s) * float(dpi) for s in size)
    if not (math.isfinite(w) and math.isfinite(h) and w >= 2 and h >= 2):
        raise ResultsError(f"the frame size {w:g}x{h:g} px (size x dpi) must be at least 2x2 "
                           "px and finite")
    if 4.0 * w * h > MAX_FRAME_BYTES:
        raise ResultsError(f"a frame of {w:.0f}x{h:.0f} px would hold {4 * w * h / 2 ** 20:.4g} "
                           f"MiB of pixels, more than {MAX_FRAME_BYTES / 2 ** 20:.0f} MiB "
                           "(rodfmu.viz.animate.MAX_FRAME_BYTES): lower --size or --dpi")


def _to_gif(source: Path, output: Path) -> None:
    """GIF of a video file with one palette made from all its frames, in two passes over the
    file (a one-pass palette would hold every raw frame in memory: 2 GB for 1000 frames)."""
    import subprocess
    exe = _ffmpeg_path()
    fd, palette = tempfile.mkstemp(prefix=".tmp-palette-", suffix=".png", dir=output.parent)
    os.close(fd)
    palette, tmp = Path(palette), output
    try:
        for cmd in ([exe, "-y", "-loglevel", "error", "-i", str(source), "-vf",
                     "palettegen=stats_mode=diff", str(palette)],
                    [exe, "-y", "-loglevel", "error", "-i", str(source), "-i", str(palette),
                     "-lavfi", "paletteuse", "-f", "gif", str(tmp)]):
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                raise ResultsError(f"ffmpeg could not write {output}: {done.stderr.strip()}")
    finally:
        if palette.exists():
            palette.unlink()


def stills(results: str | os.PathLike, times: Sequence[float], pattern: str,
           **kwargs: Any) -> list[Path]:
    """PNG stills of ``results`` at the recorded samples nearest to ``times`` [s]; ``pattern``
    is formatted with ``t`` (e.g. ``"frames/ff_{t:05.1f}.png"``). ``kwargs`` as for
    :class:`RodFigure` (field, panel, trace, size, dpi, title)."""
    with Results.open(results) as res:
        t = res.t
        idx = [int(np.argmin(np.abs(t - x))) for x in times]
        full = frame_indices(t, 1.0, max(t[-1] - t[0], 1e-9) / 200.0)
        kwargs.setdefault("panel", DEFAULT_PANEL)
        fig = RodFigure(res, np.union1d(full, idx), **kwargs)
        return [fig.save_png(i, str(pattern).format(t=t[i])) for i in idx]


def movie_seconds(n_frames: int, fps: float) -> float:
    """Length of a movie of ``n_frames`` at ``fps`` [s]."""
    return n_frames / fps if fps > 0 else math.nan
