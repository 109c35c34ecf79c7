"""Read a results file written by :meth:`rodfmu.Simulation.save` for plots, movies and XDMF.

A results file holds ``results/<name>`` datasets, one row per recorded sample
(``t`` (n,), scalars (n,), vectors (n, 3), and with ``outputs.shape`` the
``centerline`` (n, N+1, 3) and ``quaternions`` (n, N+1, 4), with ``outputs.state``
the nodal ``state`` (n, N+1, 12): κ, v, ω, f, body frame), the final state and
the scene as JSON. :class:`Results` reads them lazily; :func:`nodal_field` derives
per-node fields from the recorded shape.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np


MAX_FRAMES = 90_000          # frames of one movie (an hour at 25 fps), checked before any is drawn


class ResultsError(ValueError):
    """A results file lacks what was asked for; the message says what it holds."""


# Per-node fields a movie can be coloured by: name -> (label, unit).
FIELDS = {
    "curvature": ("|κ|", "1/m"),
    "twist": ("κ3", "1/m"),
    "speed": ("|v|", "m/s"),
    "tension": ("f3", "N"),
}


@dataclass
class Results:
    """An open results file (use as a context manager, or call :meth:`close`)."""
    path: Path
    fh: h5py.File

    @classmethod
    def open(cls, path, verify: bool = True) -> "Results":
        """Open a results file, checked before anything is read: a regular file, HDF5 whose
        datasets are its own bytes and within :data:`rodfmu.io.MAX_READ_BYTES`
        (:func:`rodfmu.io.check_h5_structure`), and with ``verify`` the SHA-256 of its data
        (:func:`rodfmu.io.verify_checksum`; ``--no-verify`` skips it)."""
        from ..io import FileCheckError, check_h5_structure, check_regular_input, verify_checksum
        path = Path(path)
        try:
            check_regular_input(path, "results file")
            fh = h5py.File(path, "r")
        except FileNotFoundError:
            raise ResultsError(f"cannot read {path}: no such file") from None
        except ValueError as exc:
            raise ResultsError(str(exc)) from None
        except OSError as exc:
            raise ResultsError(f"cannot read {path} as HDF5: {exc}") from None
        try:
            if "results" not in fh or "t" not in fh["results"]:
                raise ResultsError(f"{path} is not a rodfmu results file (no results/t)")
            check_h5_structure(fh, path)
            if verify:
                verify_checksum(fh, path)
        except FileCheckError as exc:
            fh.close()
            raise ResultsError(str(exc)) from None
        except ResultsError:
            fh.close()
            raise
        except Exception as exc:     # damaged HDF5 metadata: h5py's KeyError, RuntimeError...
            fh.close()
            raise ResultsError(f"{path} is damaged: HDF5 cannot read its structure "
                               f"({type(exc).__name__}: {str(exc)[:120]})") from None
        return cls(path, fh)

    def close(self):
        self.fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()

    # --- what is in it -----------------------------------------------------------------------
    @property
    def group(self) -> h5py.Group:
        return self.fh["results"]

    @property
    def names(self) -> list[str]:
        return list(self.group.keys())

    def shape_of(self, name: str) -> tuple:
        return self.group[name].shape

    def holds(self) -> str:
        """One line listing the recorded outputs, vectors with their length: for error messages."""
        parts = []
        for name in self.names:
            shp = self.shape_of(name)
            parts.append(name if len(shp) <= 1 else f"{name}{list(shp[1:])}")
        return ", ".join(parts)

    def __contains__(self, name: str) -> bool:
        return name in self.group

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.group:
            raise ResultsError(f"{self.path} holds no output {name!r}; it holds: {self.holds()}")
        return self.group[name][()]

    @property
    def t(self) -> np.ndarray:
        return self.group["t"][()]

    @property
    def has_shape(self) -> bool:
        return "centerline" in self.group

    def require_shape(self, what: str):
        if not self.has_shape:
            raise ResultsError(f"{what} needs the rod's shape, which {self.path} does not hold "
                               f"(record it with outputs.shape = true; outputs.every = k keeps "
                               f"one sample in k); it holds: {self.holds()}")

    @property
    def scene(self) -> dict:
        """The scene as a nested dict (from the JSON attribute), or {} if absent."""
        raw = self.fh.attrs.get("scene")
        return json.loads(raw) if raw is not None else {}

    @property
    def end_kinds(self) -> tuple[str, str]:
        sc = self.scene
        return (sc.get("start", {}).get("kind", "clamped"), sc.get("end", {}).get("kind", "clamped"))

    @property
    def ds(self) -> float:
        sc = self.scene
        n = self.shape_of("centerline")[1] - 1 if self.has_shape else sc["numerics"]["N"]
        L = sc.get("rod", {}).get("L")
        if L is None:          # no scene: chord lengths of the first shape
            c = self.group["centerline"][0]
            return float(np.linalg.norm(np.diff(c, axis=0), axis=1).mean())
        return float(L) / n

    # --- components and derived quantities ----------------------------------------------------
    def series(self, spec: str) -> tuple[np.ndarray, str]:
        """(values (n,) or (n, k), label) of an output name, optionally with a component:
        ``F0`` (all three), ``F0[2]``, ``F0.z``, ``F0_z``, ``r_mid.x``."""
        name, comp = parse_component(spec, self)
        data = self[name]
        if comp is None:
            if data.ndim > 2:
                raise ResultsError(f"{name} is a per-node array {list(data.shape[1:])}; plot "
                                   f"scalars or vectors (e.g. r_mid, F0[2]); {self.path} holds: "
                                   f"{self.holds()}")
            return data, name
        if data.ndim != 2 or comp >= data.shape[1]:
            raise ResultsError(f"{spec}: {name} has no component {comp} (shape "
                               f"{list(data.shape[1:])}); {self.path} holds: {self.holds()}")
        return data[:, comp], f"{name}[{comp}]"


_AXES = {"x": 0, "y": 1, "z": 2}


def parse_component(spec: str, res: Results) -> tuple[str, int | None]:
    """``name``, ``name[i]``, ``name.x`` or ``name_x`` → (name, component or None)."""
    if spec in res:
        return spec, None
    if spec.endswith("]") and "[" in spec:
        name, idx = spec[:-1].split("[", 1)
        if idx.isdigit() and name in res:
            return name, int(idx)
    for sep in (".", "_"):
        name, _, axis = spec.rpartition(sep)
        if name in res and axis in _AXES:
            return name, _AXES[axis]
    raise ResultsError(f"{res.path} holds no output {spec!r}; it holds: {res.holds()} "
                       f"(a component is NAME[i], NAME.x, NAME_x)")


# --- per-node fields ------------------------------------------------------------------------------
def cell_curvature(quats: np.ndarray, ds: float) -> np.ndarray:
    """Body-frame curvature κ̄ (..., N, 3) of each cell from the frames at its two nodes.

    rodfmu relates the frames of a cell by the Cayley map of x = (ds/2) κ̄: the relative
    rotation q_j* ⊗ q_{j+1} is ∝ (1, x), so κ̄ = (2/ds) · vector part / scalar part. (For
    frames made with the exponential map the difference is a relative (ds|κ|)²/12.)
    """
    q0, q1 = quats[..., :-1, :], quats[..., 1:, :]
    w0, v0 = q0[..., :1], -q0[..., 1:]                 # conjugate of q_j
    w1, v1 = q1[..., :1], q1[..., 1:]
    w = w0 * w1 - np.sum(v0 * v1, axis=-1, keepdims=True)
    v = w0 * v1 + w1 * v0 + np.cross(v0, v1)
    return 2.0 * v / (np.maximum(np.abs(w), 1e-12) * np.sign(w + (w == 0)) * ds)


def _to_nodes(cells: np.ndarray) -> np.ndarray:
    """Cell values (..., N, k) → node values (..., N+1, k): mean of the two neighbours, linear
    extrapolation at the ends (both second order in ds)."""
    out = np.empty(cells.shape[:-2] + (cells.shape[-2] + 1,) + cells.shape[-1:])
    out[..., 1:-1, :] = 0.5 * (cells[..., 1:, :] + cells[..., :-1, :])
    if cells.shape[-2] == 1:
        out[..., 0, :] = out[..., -1, :] = cells[..., 0, :]
        return out
    out[..., 0, :] = 1.5 * cells[..., 0, :] - 0.5 * cells[..., 1, :]
    out[..., -1, :] = 1.5 * cells[..., -1, :] - 0.5 * cells[..., -2, :]
    return out


def curvature_vector(res: Results, index=slice(None)) -> np.ndarray:
    """Body-frame κ (n, N+1, 3) at the nodes: from ``results/state`` if recorded, else from the
    recorded frames (cell rotations, averaged to the nodes)."""
    if "state" in res and res.shape_of("state")[-1] == 12:
        return res.group["state"][index][..., 0:3]
    res.require_shape("a curvature field")
    quats = res.group["quaternions"][index]
    return _to_nodes(cell_curvature(quats, res.ds))


def nodal_field(res: Results, name: str) -> np.ndarray:
    """Per-node field ``name`` (one of :data:`FIELDS`) at every recorded sample, (n, N+1).

    curvature |κ| and twist κ3 come from the recorded frames; speed |v| from central
    differences in time of the recorded centerline (so it is as good as the sampling);
    tension f3 needs the nodal state (``results/state``, (n, N+1, 12)), recorded with
    ``outputs.state = true`` (:class:`rodfmu.Outputs`); when it is recorded, curvature,
    twist and speed are the solver's own nodal values too.
    """
    if name not in FIELDS:
        raise ResultsError(f"unknown field {name!r}; fields: {', '.join(FIELDS)}")
    has_state = "state" in res and res.shape_of("state")[-1] == 12
    if name == "curvature":
        return np.linalg.norm(curvature_vector(res), axis=-1)
    if name == "twist":
        return curvature_vector(res)[..., 2]
    if name == "speed":
        if has_state:
            return np.linalg.norm(res.group["state"][()][..., 3:6], axis=-1)
        res.require_shape("a speed field")
        c = res["centerline"]
        t = res.t
        if len(t) < 2:
            return np.zeros(c.shape[:2])
        return np.linalg.norm(np.gradient(c, t, axis=0), axis=-1)
    if not has_state:
        raise ResultsError(f"the tension field needs the nodal forces per sample "
                           f"(results/state, (n, N+1, 12)), which {res.path} does not hold: "
                           f"record them with outputs.state = true; fields available from "
                           f"the recorded shape: curvature, twist, speed")
    return res.group["state"][()][..., 11]


def mid_span(res: Results) -> np.ndarray:
    """Mid-span positions (n, 3): ``r_mid`` if recorded, else from the centerline."""
    if "r_mid" in res:
        return res["r_mid"]
    c = res.group["centerline"]
    n = c.shape[1] - 1
    if n % 2 == 0:
        return c[:, n // 2, :]
    return 0.5 * (c[:, n // 2, :] + c[:, n // 2 + 1, :])


def frame_indices(t: np.ndarray, fps: float, speed: float, t_start=None, t_end=None) -> np.ndarray:
    """Sample index shown in each frame: frames every ``speed / fps`` simulated seconds from
    ``t_start`` to ``t_end`` (default: the whole record), each the nearest recorded sample."""
    if not fps > 0 or not speed > 0:
        raise ResultsError(f"fps and speed must be > 0, got fps = {fps!r}, speed = {speed!r}")
    t0 = t[0] if t_start is None else float(t_start)
    t1 = t[-1] if t_end is None else float(t_end)
    if not (t[0] - 1e-9 <= t0 <= t1 <= t[-1] + 1e-9):
        raise ResultsError(f"time window [{t0:g}, {t1:g}] s is not inside the record "
                           f"[{t[0]:g}, {t[-1]:g}] s")
    step = speed / fps
    frames = (t1 - t0) / step
    if not frames <= MAX_FRAMES:
        raise ResultsError(f"[{t0:g}, {t1:g}] s at {speed:g} simulated s per s of movie and "
                           f"{fps:g} fps is {frames:.4g} frames, more than {MAX_FRAMES} "
                           "(rodfmu.viz.results.MAX_FRAMES, an hour at 25 fps): raise --speed, "
                           "lower --fps or shorten the window")
    n = int(math.floor(frames + 1e-9)) + 1
    times = t0 + step * np.arange(n)
    idx = np.clip(np.searchsorted(t, times), 1, len(t) - 1) if len(t) > 1 else np.zeros(n, int)
    if len(t) > 1:
        left = t[idx - 1]
        idx = np.where(np.abs(times - left) <= np.abs(t[idx] - times), idx - 1, idx)
    return idx.astype(int)
