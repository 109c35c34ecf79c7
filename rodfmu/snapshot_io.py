"""Data-only state files: a versioned, checksummed container of named scalars and arrays.

A state (of a :class:`~rodfmu.Simulation`, or of the FMU) is written as::

    b"RodFMU-state-2\\n"                 15 bytes, the magic and the format version
    uint32 little-endian H               length of the header
    header: H bytes of UTF-8 JSON        {"format": "rodfmu-state", "version": 2, "kind": ...,
                                          "fields": {name: number | string | bool | null | {...}},
                                          "arrays": [{"name", "dtype", "shape"}, ...]}
    payload                              the arrays in header order, C order, little-endian
    SHA-256 (32 bytes)                   of everything before it

Reading one executes nothing: JSON and raw little-endian numbers are parsed, never
unpickled, and every declared shape, dtype and length is checked against the bytes
before an array is made. The checksum catches accidental damage (a flipped bit, a
truncated file); it is not a signature: anybody can write a valid state file, so
:func:`check_simulation_state` then checks that the values fit the simulation they are
loaded into (shapes for its N, finiteness, the packed parameters of its scene).

Format 1 (``RodFMU-state-1``, a pickle) is refused, not read: loading it could run code.

Adding a field is one line where the fields are collected: a value is a number, a
string, a bool, None, a dict of these, or a numpy array of float64, int64 or bool.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from typing import Any, Mapping

import numpy as np

MAGIC = b"RodFMU-state-2\n"
OLD_MAGICS = (b"RodFMU-state-1\n",)
VERSION = 2
MAX_HEADER = 1 << 20                 # bytes of JSON header
MAX_ARRAYS = 4096
DTYPES = {"<f8": np.float64, "<i8": np.int64, "|b1": np.bool_}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.:/-]{0,199}$")
_DIGEST = 32
# Controllers are the only objects a simulation state holds; rebuilt from their attributes.
_OBJECTS = ("ConstantStep", "PIController")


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
    if not data.startswith(MAGIC):
        raise StateError("these bytes are not a RodFMU state (no 'RodFMU-state-2' header)")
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
def simulation_fields(st: Mapping[str, Any], prefix: str = "") -> dict:
    """Fields of a :meth:`Simulation.get_state` snapshot (recorded samples stacked per output)."""
    out = {}
    for key, value in st.items():
        name = prefix + key
        if key == "_records":
            out[name + ":keys"] = {k: len(v) for k, v in value.items()}
            for k, rows in value.items():
                out[f"{name}/{k}"] = np.array([np.asarray(r) for r in rows])
        elif type(value).__name__ in _OBJECTS and hasattr(value, "__dict__"):
            out[name + ":object"] = {"class": type(value).__name__, **vars(value)}
        elif isinstance(value, np.ndarray):
            out[name] = value
        elif isinstance(value, (np.bool_, np.integer, np.floating)):
            out[name] = value.item()
        else:
            out[name] = value
    return out


def simulation_snapshot(fields: Mapping[str, Any], prefix: str = "") -> dict:
    """The inverse of :func:`simulation_fields`: a dict for :meth:`Simulation.set_state`."""
    from . import controllers
    st: dict = {}
    for name, value in fields.items():
        if not name.startswith(prefix):
            continue
        key = name[len(prefix):]
        if key.endswith(":keys"):
            base = key[:-5]
            if not isinstance(value, dict):
                raise StateError(f"state field {name}: must be a table")
            records = {}
            for k, n in value.items():
                rows = fields.get(f"{prefix}{base}/{k}")
                if not isinstance(rows, np.ndarray) or rows.ndim < 1 or rows.shape[0] != n:
                    raise StateError(f"state: recorded output {k!r} missing or not {n} rows")
                records[k] = [np.array(r) for r in rows]
            st[base] = records
        elif key.endswith(":object"):
            if not isinstance(value, dict) or value.get("class") not in _OBJECTS:
                raise StateError(f"state field {name}: unknown object")
            cls = getattr(controllers, value["class"])
            obj = cls.__new__(cls)
            attrs = {k: v for k, v in value.items() if k != "class"}
            if not all(isinstance(v, (int, float, bool)) for v in attrs.values()):
                raise StateError(f"state field {name}: attributes must be numbers")
            obj.__dict__.update(attrs)
            st[key[:-7]] = obj
        elif "/" in key:
            continue                       # a recorded output, collected above
        else:
            st[key] = value
    return st


def dumps_simulation(sim) -> bytes:
    """A :class:`~rodfmu.Simulation`'s state as bytes (restore with :func:`loads_simulation`)."""
    return encode(simulation_fields(sim.get_state()), kind="simulation")


def loads_simulation(sim, data: bytes) -> None:
    """Restore into ``sim`` (same scene) a state from :func:`dumps_simulation`; validated first."""
    sim.set_state(simulation_snapshot(decode(data, kind="simulation")))


# --- validation against the simulation it is loaded into ------------------------------------------
_NULLABLE = {"_dt_prev", "_energy0"}
# work arrays whose content is unused (may be uninitialised memory) while another field is None
_UNUSED_UNTIL = {"_yd_prev": "_dt_prev"}


def check_simulation_state(sim, st: Mapping[str, Any]) -> dict:
    """Check a snapshot against ``sim`` (its N, its scene); return it (arrays as float/int).

    Raises :class:`StateError` naming the first field that does not fit; ``sim`` is untouched.
    """
    from .core import layout as lay
    from .simulation import pack_parameters
    if not isinstance(st, Mapping):
        raise StateError(f"a simulation state is a dict, got {type(st).__name__}")
    out = {}
    for key, value in st.items():
        if key == "par":
            current = sim._par
        elif key == "flags":
            current = sim._flags
        elif isinstance(key, str) and hasattr(sim, key) and not callable(getattr(sim, key)):
            current = getattr(sim, key)
        else:
            raise StateError(f"state field {key!r} is not part of a simulation state")
        out[key] = _checked_value(key, value, current,
                                  finite=not (key in _UNUSED_UNTIL and st.get(_UNUSED_UNTIL[key])
                                              is None))
    par, flags = pack_parameters(sim.scene)
    if "par" in out:
        keep = np.ones(len(par), dtype=bool)
        keep[lay.P_FOLLOW] = False                 # F is tunable
        if not np.array_equal(out["par"][keep], par[keep]):
            bad = int(np.flatnonzero(out["par"][keep] != par[keep])[0])
            raise StateError(f"state field par: its packed parameters (entry {bad}) are not "
                             "those of this simulation's scene")
    if "flags" in out:
        keep = np.ones(len(flags), dtype=bool)
        keep[[lay.S_FOLLOW, lay.S_EXTERNAL]] = False
        if not np.array_equal(out["flags"][keep], flags[keep]):
            raise StateError("state field flags: not those of this simulation's scene")
    if "_q0" in out and abs(float(np.dot(out["_q0"], out["_q0"])) - 1.0) > 1e-8:
        raise StateError("state field _q0: not a unit quaternion")
    if "t" in out and out["t"] is None:
        raise StateError("state field t: must be a finite number")
    return out


def _checked_value(key, value, current, finite=True):
    if isinstance(current, np.ndarray):
        arr = np.asarray(value)
        if not isinstance(value, np.ndarray) or arr.dtype.kind not in "fiub":
            raise StateError(f"state field {key}: must be a numeric array")
        if arr.shape != current.shape:
            raise StateError(f"state field {key}: shape {arr.shape}, this simulation needs "
                             f"{current.shape}")
        arr = arr.astype(current.dtype)
        if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise StateError(f"state field {key}: not finite everywhere")
        return arr
    if isinstance(current, (bool, np.bool_)):
        if not isinstance(value, (bool, np.bool_)):
            raise StateError(f"state field {key}: must be true or false, got {value!r}")
        return bool(value)
    if isinstance(current, (int, np.integer)) and not isinstance(current, bool):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise StateError(f"state field {key}: must be an integer >= 0, got {value!r}")
        return int(value)
    if isinstance(current, (float, np.floating)) or current is None:
        if value is None:
            if key in _NULLABLE:
                return None
            raise StateError(f"state field {key}: must be a number")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                or not math.isfinite(value):
            raise StateError(f"state field {key}: must be a finite number, got {value!r}")
        return float(value)
    if isinstance(current, dict):
        if not isinstance(value, Mapping) or set(value) != set(current):
            raise StateError(f"state field {key}: must have the entries "
                             f"{sorted(current)}")
        if key == "_records":
            return _checked_records(value, current)
        return {k: _checked_value(f"{key}.{k}", v, current[k]) for k, v in value.items()}
    if type(current).__name__ in _OBJECTS:
        if type(value) is not type(current) or set(vars(value)) != set(vars(current)):
            raise StateError(f"state field {key}: must be a {type(current).__name__}")
        for k, v in vars(value).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) \
                    or (math.isinf(v) and k != "dt_max") or v < 0:
                raise StateError(f"state field {key}.{k}: must be a number >= 0, got {v!r}")
        import copy
        return copy.deepcopy(value)
    raise StateError(f"state field {key}: cannot be restored")


def _checked_records(value, current):
    lengths = {len(v) for v in value.values() if isinstance(v, list)}
    if len(lengths) != 1 or not all(isinstance(v, list) for v in value.values()):
        raise StateError("state field _records: every output needs the same number of samples")
    for k, rows in value.items():
        shape = np.shape(current[k][0]) if current[k] else None
        for r in rows:
            if not isinstance(r, (np.ndarray, np.generic, int, float)) or (
                    shape is not None and np.shape(r) != shape):
                raise StateError(f"state field _records/{k}: sample of shape {np.shape(r)}, "
                                 f"expected {shape}")
    return value            # Simulation.set_state copies it
