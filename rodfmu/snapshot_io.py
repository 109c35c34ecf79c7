"""Data-only state files: a versioned, checksummed container of named scalars and arrays.

A state (of a :class:`~rodfmu.Simulation`, or of the FMU) is written as::

    b"RodFMU-state-3\\n"                 15 bytes, the magic and the format version
    uint32 little-endian H               length of the header
    header: H bytes of UTF-8 JSON        {"format": "rodfmu-state", "version": 3, "kind": ...,
                                          "fields": {name: number | string | bool | null | {...}},
                                          "arrays": [{"name", "dtype", "shape"}, ...]}
    payload                              the arrays in header order, C order, little-endian
    SHA-256 (32 bytes)                   of everything before it

Reading one executes nothing: JSON and raw little-endian numbers are parsed, never
unpickled, and every declared shape, dtype and length is checked against the bytes
before an array is made. The checksum catches accidental damage (a flipped bit, a
truncated file); it is not a signature: anybody can write a valid state file, so
:func:`check_snapshot` then checks that the values fit the simulation they are
loaded into (shapes for its N, finiteness, the packed parameters and the fingerprint of its
scene, the ranges a run produces) and names the first that does not.

Format 1 (``RodFMU-state-1``, a pickle) is refused, not read: loading it could run code.

A simulation's state is a :class:`rodfmu.snapshot.Snapshot`; its fields are flattened to
dotted names (``controller.dt_prev``, ``pose.q0``; recorded samples ``recorder.records/E_bend``),
so a field a part adds to its ``state()`` is stored without a change here. A value is a
number, a string, a bool, None, or a numpy array of float64, int64 or bool.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from dataclasses import fields
from typing import Any, Mapping

import numpy as np

MAGIC = b"RodFMU-state-3\n"
OLD_MAGICS = (b"RodFMU-state-1\n",)
FORMAT_2 = b"RodFMU-state-2\n"      # data-only like format 3, without the cell strains
VERSION = 3    # 3: the stepper carries the conjugate rows' cell strains and their rates
MAX_HEADER = 1 << 20                 # bytes of JSON header
MAX_ARRAYS = 4096
DTYPES = {"<f8": np.float64, "<i8": np.int64, "|b1": np.bool_}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.:/-]{0,199}$")
_DIGEST = 32


class StateError(ValueError):
    """A state refused: damaged, of another format, or not fitting the simulation.

    ``fmi2_status`` tells an FMI face which status to return (the FMU keeps running)."""
    fmi2_status = "error"


# --- the container ----------------------------------------------------------------------------
def encode(fields: Mapping[str, Any], kind: str = "state") -> bytes:
    """Bytes of ``fields`` (name -> scalar, dict of scalars, or numpy array)."""
    scalars, arrays, blobs = {}, [], []
    for name, value in fields.items():
        if not _NAME.match(name):
            raise ValueError(f"state field name {name!r} is not allowed")
        if isinstance(value, np.ndarray):
            arr = _array(name, value)
            arrays.append({"name": name, "dtype": arr.dtype.str, "shape": list(arr.shape)})
            blobs.append(arr.tobytes(order="C"))
        else:
            scalars[name] = _scalar(name, value)
    header = json.dumps({"format": "rodfmu-state", "version": VERSION, "kind": kind,
                         "fields": scalars, "arrays": arrays}, sort_keys=True).encode()
    body = MAGIC + struct.pack("<I", len(header)) + header + b"".join(blobs)
    return body + hashlib.sha256(body).digest()


def _array(name, value: np.ndarray) -> np.ndarray:
    for code, dtype in DTYPES.items():
        if value.dtype == dtype:
            return np.ascontiguousarray(value, dtype=np.dtype(code))
    raise ValueError(f"state field {name}: arrays must be float64, int64 or bool, "
                     f"got {value.dtype}")


def _scalar(name, value):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): _scalar(f"{name}.{k}", v) for k, v in value.items()}
    raise ValueError(f"state field {name}: cannot store a {type(value).__name__} "
                     "(numbers, strings, bools, None, dicts of these, numpy arrays)")


def decode(data: bytes, kind: str = None) -> dict:
    """The fields of a state written by :func:`encode`; raises :class:`StateError`."""
    data = bytes(data) if not isinstance(data, bytes) else data
    for old in OLD_MAGICS:
        if data.startswith(old):
            raise StateError("this state is in format 1 (a Python pickle, written by RodFMU "
                             "before format 2): it is refused unread, since loading a pickle "
                             "can run code; save the state again with this version")
    if data.startswith(FORMAT_2):
        raise StateError(f"this state is in format 2, written by a RodFMU before format "
                         f"{VERSION} (whose stepper carries the conjugate rows' cell strains): "
                         "it cannot be resumed by this version; run the scene again from its "
                         "start, or with the version that saved it")
    if not data.startswith(MAGIC):
        raise StateError("these bytes are not a RodFMU state (no 'RodFMU-state-3' header)")
    if len(data) < len(MAGIC) + 4 + _DIGEST:
        raise StateError(f"state truncated: {len(data)} bytes")
    body, digest = data[:-_DIGEST], data[-_DIGEST:]
    if hashlib.sha256(body).digest() != digest:
        raise StateError("state damaged: its SHA-256 checksum does not match its contents")
    (size,) = struct.unpack_from("<I", body, len(MAGIC))
    start = len(MAGIC) + 4
    if size > MAX_HEADER or start + size > len(body):
        raise StateError(f"state header length {size} is impossible for {len(body)} bytes")
    try:
        header = json.loads(body[start:start + size].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise StateError(f"state header is not valid JSON: {err}") from None
    if not isinstance(header, dict) or header.get("format") != "rodfmu-state":
        raise StateError("state header does not describe a rodfmu state")
    if header.get("version") != VERSION:
        raise StateError(f"state version {header.get('version')!r} is not supported "
                         f"(this rodfmu reads version {VERSION})")
    if kind is not None and header.get("kind") != kind:
        raise StateError(f"this is a {header.get('kind')!r} state, expected {kind!r}")
    fields, arrays = header.get("fields"), header.get("arrays")
    if not isinstance(fields, dict) or not isinstance(arrays, list) or len(arrays) > MAX_ARRAYS:
        raise StateError("state header: 'fields' must be a table and 'arrays' a list")
    out = dict(fields)
    offset = start + size
    for spec in arrays:
        name, arr, offset = _read_array(spec, body, offset)
        if name in out:
            raise StateError(f"state field {name!r} is declared twice")
        out[name] = arr
    if offset != len(body):
        raise StateError(f"state has {len(body) - offset} bytes beyond its declared arrays")
    return out


def _read_array(spec, body: bytes, offset: int):
    if not isinstance(spec, dict) or set(spec) != {"name", "dtype", "shape"}:
        raise StateError(f"state header: bad array entry {str(spec)[:80]}")
    name, code, shape = spec["name"], spec["dtype"], spec["shape"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise StateError(f"state header: bad array name {str(name)[:80]!r}")
    if code not in DTYPES:
        raise StateError(f"state array {name}: dtype {code!r} is not allowed")
    if (not isinstance(shape, list) or len(shape) > 8
            or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n < 2 ** 40
                       for n in shape)):
        raise StateError(f"state array {name}: bad shape {str(shape)[:80]}")
    nbytes = math.prod(shape) * np.dtype(code).itemsize
    if offset + nbytes > len(body):
        raise StateError(f"state array {name}: {nbytes} bytes declared, "
                         f"{len(body) - offset} left")
    arr = np.frombuffer(body, dtype=np.dtype(code), count=math.prod(shape), offset=offset)
    return name, arr.reshape(shape).astype(DTYPES[code], copy=True), offset + nbytes


# --- simulation states as fields ----------------------------------------------------------------
_RECORDS = "recorder.records"
_PLAIN = ("t", "y", "yd")                      # Snapshot fields that are not dicts


def simulation_fields(snap, prefix: str = "") -> dict:
    """Fields of a :class:`~rodfmu.snapshot.Snapshot` (dotted names; recorded samples stacked
    per output, their counts in ``recorder.records:keys``)."""
    from .snapshot import Snapshot
    if not isinstance(snap, Snapshot):
        raise ValueError(f"a simulation state is a rodfmu Snapshot, got {type(snap).__name__}")
    out = {}
    for f in fields(snap):
        _flatten(prefix + f.name, getattr(snap, f.name), out)
    return out


def _flatten(name, value, out) -> None:
    if name.endswith(_RECORDS):
        out[name + ":keys"] = {k: len(v) for k, v in value.items()}
        for k, rows in value.items():
            out[f"{name}/{k}"] = np.array([np.asarray(r) for r in rows])
    elif isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{name}.{k}", v, out)
    elif isinstance(value, (np.bool_, np.integer, np.floating)):
        out[name] = value.item()
    else:
        out[name] = value


def simulation_snapshot(fields_: Mapping[str, Any], prefix: str = ""):
    """The inverse of :func:`simulation_fields`: a :class:`~rodfmu.snapshot.Snapshot`.

    A name that is not a field of a snapshot is refused (:class:`StateError`); the entries
    of each part are checked when the snapshot is restored (:func:`check_snapshot`)."""
    from .snapshot import Snapshot
    names = {f.name for f in fields(Snapshot)}
    tree: dict = {}
    for name, value in fields_.items():
        if not name.startswith(prefix):
            continue
        key = name[len(prefix):]
        if "/" in key:
            continue                       # a recorded output, collected with its ':keys'
        if key.endswith(":keys"):
            value = _records(fields_, prefix, key[:-5], value)
            key = key[:-5]
        path = key.split(".")
        depth = 1 if path[0] in _PLAIN else 2          # t, y, yd; else part.entry
        if path[0] not in names or len(path) != depth:
            raise StateError(f"state field {key!r} is not part of a simulation state")
        node = tree
        for p in path[:-1]:
            node = node.setdefault(p, {})
        node[path[-1]] = value
    missing = [f.name for f in fields(Snapshot) if f.name not in tree]
    if missing:
        raise StateError(f"state: field {missing[0]!r} missing")
    return Snapshot(**{f.name: tree[f.name] for f in fields(Snapshot)})


def _records(fields_, prefix, base, counts) -> dict:
    if not isinstance(counts, dict):
        raise StateError(f"state field {base}:keys: must be a table")
    records = {}
    for k, n in counts.items():
        rows = fields_.get(f"{prefix}{base}/{k}")
        if not isinstance(rows, np.ndarray) or rows.ndim < 1 or rows.shape[0] != n:
            raise StateError(f"state: recorded output {k!r} missing or not {n} rows")
        records[k] = [np.array(r) for r in rows]
    return records


def dumps_simulation(sim) -> bytes:
    """A :class:`~rodfmu.Simulation`'s state as bytes (restore with :func:`loads_simulation`)."""
    return encode(simulation_fields(sim.get_state()), kind="simulation")


def loads_simulation(sim, data: bytes) -> None:
    """Restore into ``sim`` (same scene) a state from :func:`dumps_simulation`; validated first."""
    sim.set_state(simulation_snapshot(decode(data, kind="simulation")))


# --- validation against the simulation it is loaded into ------------------------------------------
_NULLABLE = {"controller.dt_prev", "work.E0"}
MAX_COUNT = 2 ** 53          # counters beyond it cannot be counted exactly (nor reached)


def check_snapshot(sim, snap, current=None):
    """Check a snapshot against ``sim`` (its N, its scene); return it (arrays as float/int).

    Every field is compared with the one of ``sim``'s own current snapshot (``current``, if
    the caller has it): the same entries, arrays of the same shape and finite, counters
    integers in [0, 2⁵³], flags bools, numbers finite; then the packed parameters must be
    those of ``sim``'s scene (F aside), the loads allowed by its ends, the scene the same
    (every field but the loads and t_end, :func:`rodfmu.model.scene_fingerprint`), q0 and
    q_far unit quaternions, the time one that resolves the step, and the step controller's
    memory in its range. Raises :class:`StateError` naming the first field that does not
    fit; ``sim`` is untouched. The FMU's slave and :meth:`rodfmu.Simulation.set_state`
    both apply it.
    """
    from .core import layout as lay
    from .model import checked_loads
    from .snapshot import Snapshot
    if not isinstance(snap, Snapshot):
        raise StateError(f"a simulation state is a rodfmu Snapshot, got {type(snap).__name__}")
    current = sim.get_state() if current is None else current
    checked = {f.name: _checked_value(f.name, getattr(snap, f.name), getattr(current, f.name))
               for f in fields(Snapshot)}
    out = Snapshot(**checked)
    keep = np.ones(lay.NPAR, dtype=bool)
    keep[lay.P_FOLLOW] = False                     # F is a load: it travels as model.F
    if not np.array_equal(out.model["par"][keep], current.model["par"][keep]):
        bad = int(np.flatnonzero(out.model["par"][keep] != current.model["par"][keep])[0])
        raise StateError(f"state field model.par: its packed parameters (entry {bad}) are not "
                         "those of this simulation's scene")
    try:
        checked_loads(sim.scene, out.model["F"], out.model["P_tip"])
    except ValueError as err:
        raise StateError(f"state field model: {err}") from None
    _check_scene(out.model["scene"], current.model["scene"])
    for key in ("q0", "q_far"):
        q = out.pose[key]
        if abs(float(np.dot(q, q)) - 1.0) > 1e-8:
            raise StateError(f"state field pose.{key}: not a unit quaternion")
    _check_ranges(sim, out, current)
    return out


def _check_scene(theirs: str, ours: str) -> None:
    """A StateError naming the first scene field in which the state's scene differs."""
    if theirs == ours:
        return
    try:
        a = json.loads(theirs)
    except ValueError:
        raise StateError("state field model.scene: not the JSON of a scene") from None
    first = _first_difference(a, json.loads(ours), "")
    raise StateError(f"state field model.scene: the state was taken in a scene with {first}; "
                     "it would continue on another trajectory here, so it is refused")


def _first_difference(a, b, where) -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{where}{k}.")
    return f"{where[:-1] or 'scene'} = {str(a)[:60]} (this simulation: {str(b)[:60]})"


def _check_ranges(sim, out, current) -> None:
    """Counters, the clock and the step controller's memory within the values a run makes."""
    from .clock import check_time_resolution
    for key, n in out.counters.items():
        if n > MAX_COUNT:
            raise StateError(f"state field counters.{key}: {n} is beyond {MAX_COUNT} (2^53)")
    num = sim.scene.numerics
    try:
        check_time_resolution("t", out.t, num.dt)
    except ValueError as err:
        raise StateError(f"state field {err}") from None
    if not abs(out.clock["t_lo"]) <= 0.5 * math.ulp(out.t):
        raise StateError(f"state field clock.t_lo: {out.clock['t_lo']!r} s is not a remainder "
                         f"of t = {out.t!r} s (at most half its ulp, {0.5 * math.ulp(out.t):.3g} s)")
    ctl, ours = out.controller, current.controller
    if sim.controller.adaptive:
        dt_max = num.dt_max if num.dt_max > 0 else math.inf
        if not 0.0 < ctl["dt_next"] <= dt_max:
            raise StateError(f"state field controller.dt_next: {ctl['dt_next']!r} s, must be "
                             f"in (0, {dt_max:g}] (numerics.dt_max)")
    elif ctl["dt_next"] != ours["dt_next"]:
        raise StateError(f"state field controller.dt_next: {ctl['dt_next']!r} s, the constant "
                         f"step of this scene is {ours['dt_next']!r} s")
    if ctl["dt_prev"] is not None and not ctl["dt_prev"] > 0.0:
        raise StateError(f"state field controller.dt_prev: {ctl['dt_prev']!r} s, must be > 0 "
                         "or null")
    if not 1e-10 <= ctl["err_prev"] <= 1.0:
        raise StateError(f"state field controller.err_prev: {ctl['err_prev']!r}, an accepted "
                         "step's scaled error is in [1e-10, 1]")
    if (out.work["E0"] is None) != (current.work["E0"] is None):
        raise StateError("state field work.E0: null exactly when the scene records no energies")
    every = sim.scene.outputs.every
    if not out.recorder["steps_since_record"] < every:
        raise StateError(f"state field recorder.steps_since_record: "
                         f"{out.recorder['steps_since_record']}, must be < outputs.every = "
                         f"{every}")


def _checked_value(key, value, current):
    if key == _RECORDS:
        return _checked_records(value, current)
    if isinstance(current, np.ndarray):
        arr = np.asarray(value)
        if not isinstance(value, np.ndarray) or arr.dtype.kind not in "fiub":
            raise StateError(f"state field {key}: must be a numeric array")
        if arr.shape != current.shape:
            raise StateError(f"state field {key}: shape {arr.shape}, this simulation needs "
                             f"{current.shape}")
        arr = arr.astype(current.dtype)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise StateError(f"state field {key}: not finite everywhere")
        return arr
    if isinstance(current, dict):
        if not isinstance(value, Mapping) or set(value) != set(current):
            raise StateError(f"state field {key}: must have the entries {sorted(current)}")
        return {k: _checked_value(f"{key}.{k}", v, current[k]) for k, v in value.items()}
    if isinstance(current, (bool, np.bool_)):
        if not isinstance(value, (bool, np.bool_)):
            raise StateError(f"state field {key}: must be true or false, got {value!r}")
        return bool(value)
    if isinstance(current, (int, np.integer)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise StateError(f"state field {key}: must be an integer >= 0, got {value!r}")
        return int(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise StateError(f"state field {key}: must be a string, got {str(value)[:60]!r}")
        return value
    if isinstance(current, (float, np.floating)) or current is None:
        if value is None and key in _NULLABLE:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                or not math.isfinite(value):
            raise StateError(f"state field {key}: must be a finite number, got {value!r}")
        return float(value)
    raise StateError(f"state field {key}: cannot be restored")


def _checked_records(value, current):
    if not isinstance(value, Mapping) or set(value) != set(current):
        raise StateError(f"state field {_RECORDS}: must have the outputs {sorted(current)}")
    lengths = {len(v) for v in value.values() if isinstance(v, list)}
    if len(lengths) > 1 or not all(isinstance(v, list) for v in value.values()):
        raise StateError(f"state field {_RECORDS}: every output needs the same number of "
                         "samples")
    for k, rows in value.items():
        shape = np.shape(current[k][0]) if current[k] else None
        for r in rows:
            if not isinstance(r, (np.ndarray, np.generic, int, float)) or (
                    shape is not None and np.shape(r) != shape):
                raise StateError(f"state field {_RECORDS}/{k}: sample of shape "
                                 f"{np.shape(r)}, expected {shape}")
    return value            # Simulation.set_state copies it
