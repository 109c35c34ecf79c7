"""The numbers a figure plots, kept inside its PNG.

The example and paper scripts save every figure with :func:`save_figure` (a matplotlib
figure) or :func:`save_png` (an image array, the movie stills): the numbers the figure plots
go as JSON into the PNG's compressed text chunk ``rodfmu:data``, and :func:`figure_data`
reads them back. ``tests/test_figures.py`` recomputes a few of them with the script's own
functions, so a committed figure that its script no longer makes is found.

    from rodfmu.viz.figdata import figure_data
    figure_data("docs/img/fig1iv_end_load.png")["FF_load_N"][:3]
"""
from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

DATA_KEY = "rodfmu:data"           # the PNG text chunk holding the plotted numbers


def plain(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into lists and floats (for JSON)."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    return value


def thin(x, n: int = 400) -> np.ndarray:
    """Every k-th sample of ``x`` along its first axis (the first and about ``n`` in all):
    long time series are stored thinned, and a figure's data says by how much."""
    x = np.asarray(x)
    return x[::stride(len(x), n)]


def stride(length: int, n: int = 400) -> int:
    """The step :func:`thin` takes through ``length`` samples to keep about ``n``."""
    return max(1, math.ceil(length / n))


def _pnginfo(data: Mapping[str, Any], existing: Mapping[str, str] = ()):
    from PIL.PngImagePlugin import PngInfo
    info = PngInfo()
    for key, text in dict(existing).items():
        if key != DATA_KEY and isinstance(text, str):
            info.add_text(key, text)
    info.add_text(DATA_KEY, json.dumps(plain(data), separators=(",", ":")), zip=True)
    return info


def save_figure(fig, path: str | os.PathLike, data: Mapping[str, Any], **savefig) -> Path:
    """Save the matplotlib figure ``fig`` as the PNG ``path`` with ``data`` (what it plots)
    in its text chunk :data:`DATA_KEY`; ``savefig`` as for ``Figure.savefig`` (dpi, ...)."""
    from PIL import Image
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **savefig)
    buf.seek(0)
    with Image.open(buf) as im:
        im.save(path, format="png", pnginfo=_pnginfo(data, im.text))
    return path


def save_png(image: np.ndarray, path: str | os.PathLike, data: Mapping[str, Any]) -> Path:
    """Write the image array ``image`` (h, w, 3 or 4; uint8) as the PNG ``path`` with
    ``data`` in its text chunk :data:`DATA_KEY`."""
    from PIL import Image
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(image)).save(path, format="png", pnginfo=_pnginfo(data))
    return path


def figure_data(path: str | os.PathLike) -> dict:
    """The numbers the figure ``path`` plots, as its script stored them (KeyError if the PNG
    carries none: it was not made by a script of this version)."""
    from PIL import Image
    with Image.open(path) as im:
        im.load()
        text = im.text
    if DATA_KEY not in text:
        raise KeyError(f"{path} carries no {DATA_KEY!r} text chunk: it was not saved by "
                       "rodfmu.viz.figdata (regenerate it with its script)")
    return json.loads(text[DATA_KEY])


__all__ = ["DATA_KEY", "figure_data", "plain", "save_figure", "save_png", "stride", "thin"]
