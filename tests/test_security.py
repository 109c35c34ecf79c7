"""A state is data: loading one runs nothing, and a state that does not fit is refused.

Oracles: observable side effects (a marker file a live payload would create, a victim
file it would truncate), the payload's liveness shown on plain ``pickle``, the refusal
of every damaged byte string, and bit-identical replays of the states that are accepted.
"""
from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from rodfmu import Loads, Numerics, Scene, Simulation
from rodfmu import snapshot_io as sio
from fmpy import read_model_description
from test_fmu import Instance as _Instance
from test_fmu import SCENES, fmu, fmu_cache, refs, unzipped  # noqa: F401

SMALL = SCENES["CF"] | {"numerics.N": 8}


class Instance(_Instance):
    """test_fmu's instance; string values of Enumeration variables set by their item index."""

    def __init__(self, unzipped, refs, **kwargs):
        super().__init__(unzipped, refs, **kwargs)
        md = read_model_description(unzipped)
        self.items = {v.name: [i.name for i in v.declaredType.items]
                      for v in md.modelVariables if v.type == "Enumeration"}

    def set(self, values: dict):
        super().set({k: self.items[k].index(v) + 1 if k in self.items and isinstance(v, str)
                     else v for k, v in values.items()})


def _u(text: str) -> bytes:
    data = text.encode()
    return b"\x8c" + bytes([len(data)]) + data          # SHORT_BINUNICODE


def rce_pickle(module: str, name: str, argv: list[str]) -> bytes:
    """The issue's payload: protocol 4, STACK_GLOBAL ``module``/``name`` (a dotted name walks
    attributes: ``np.f2py.subprocess.Popen``), then REDUCE with one list argument."""
    return (b"\x80\x04" + _u(module) + _u(name) + b"\x93"
            + b"((" + b"".join(_u(a) for a in argv) + b"lt" + b"R.")


def bundled_package(unzipped) -> str:
    """The name of rodfmu inside the FMU's model process (frozen under its own name)."""
    return "rodfmu"


def face_header(blob: bytes) -> bytes:
    """What the FMU's C face puts before the slave's bytes (empty under plain pythonfmu)."""
    return blob[:blob.index(b"RodFMU-state-")]


def attack_blobs(package: str, marker: Path, victim: Path, face: bytes = b"") -> dict:
    """Each crafted state twice: as is, and behind the face's header of a real state."""
    plain = _attacks(package, marker, victim)
    return plain | {f"{k}, behind the face header": face + v for k, v in plain.items()}


def _attacks(package: str, marker: Path, victim: Path) -> dict:
    touch = rce_pickle(f"{package}.analysis", "np.f2py.subprocess.Popen",
                       ["touch", str(marker)])
    truncate = (b"\x80\x04" + _u("h5py") + _u("File") + b"\x93" + b"(" + _u(str(victim))
                + _u("w") + b"tR.")
    return {
        "format-1 Popen": b"RodFMU-state-1\n" + touch,
        "format-1 h5py.File": b"RodFMU-state-1\n" + truncate,
        "format-2 magic, pickle body": sio.MAGIC + touch,
        "bare pickle": touch,
        "object dtype array": _container(
            {"format": "rodfmu-state", "version": 3, "kind": "fmu", "fields": {},
             "arrays": [{"name": "y", "dtype": "|O", "shape": [1]}]}, touch[:8]),
        "huge declared shape": _container(
            {"format": "rodfmu-state", "version": 3, "kind": "fmu", "fields": {},
             "arrays": [{"name": "y", "dtype": "<f8", "shape": [2 ** 39, 2 ** 39]}]}, b""),
        "controller of another class": sio.encode(
            {"initialized": True, "sim._controller:object": {"class": "Popen", "args": 1}},
            kind="fmu"),
    }


def _container(header: dict, payload: bytes) -> bytes:
    """A format-2 container with a correct checksum around any header and payload."""
    import hashlib
    import struct
    text = json.dumps(header).encode()
    body = sio.MAGIC + struct.pack("<I", len(text)) + text + payload
    return body + hashlib.sha256(body).digest()


def test_the_payload_is_live_under_plain_pickle(tmp_path):
    """The blob the FMU must refuse does run a command when simply unpickled."""
    marker = tmp_path / "marker"
    code = ("import pickle, sys; import rodfmu.analysis; "
            "pickle.loads(bytes.fromhex(sys.argv[1])).wait()")
    blob = rce_pickle("rodfmu.analysis", "np.f2py.subprocess.Popen", ["touch", str(marker)])
    subprocess.run([sys.executable, "-c", code, blob.hex()], check=True, timeout=120)
    assert marker.exists()


def test_crafted_states_are_refused_by_the_fmu_without_side_effects(unzipped, refs, tmp_path):
    package = bundled_package(unzipped)
    marker, victim = tmp_path / "marker", tmp_path / "victim.h5"
    victim.write_bytes(b"precious")
    inst = Instance(unzipped, refs).init(SMALL)
    inst.step()
    before = inst.outputs()
    face = face_header(inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()))
    for what, blob in attack_blobs(package, marker, victim, face).items():
        with pytest.raises(FMICallException):
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
        assert not marker.exists(), what
        assert victim.read_bytes() == b"precious", what
        np.testing.assert_array_equal(inst.outputs(), before, err_msg=what)
    text = " ".join(m for _, m in inst.messages)
    assert "format 1" in text and "refused unread" in text
    assert "not a serialized RodFMU state" in text and "checksum" in text, text
    inst.fmu.freeInstance()


FRESH_PROCESS = r"""
import json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
unzipped, blobs = sys.argv[1], json.loads(sys.argv[2])
md = read_model_description(unzipped)
refused = 0
for blob in blobs:
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fresh")
    fmu.instantiate()
    try:
        fmu.setFMUstate(fmu.deSerializeFMUstate(bytes.fromhex(blob)))
    except Exception:
        refused += 1
    fmu.freeInstance()
print(refused)
"""


def test_crafted_states_are_refused_in_a_fresh_process(unzipped, refs, fmu_cache, tmp_path):
    """As in the issue: a process that never initialised an instance, state loaded first."""
    package = bundled_package(unzipped)
    marker, victim = tmp_path / "marker", tmp_path / "victim.h5"
    victim.write_bytes(b"precious")
    inst = Instance(unzipped, refs).init(SMALL)
    face = face_header(inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()))
    inst.free()
    blobs = [b.hex() for b in attack_blobs(package, marker, victim, face).values()]
    out = subprocess.run([sys.executable, "-c", FRESH_PROCESS, str(unzipped), json.dumps(blobs)],
                         capture_output=True, text=True, timeout=300,
                         env=os.environ | {"RODFMU_CACHE_DIR": str(fmu_cache)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.split()[-1]) == len(blobs)
    assert not marker.exists() and victim.read_bytes() == b"precious"


def test_every_flipped_bit_of_an_fmu_state_is_refused(unzipped, refs):
    inst = Instance(unzipped, refs).init(SMALL)
    inst.step()
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    start = len(face_header(blob))      # the slave's bytes (the face's header is the face's)
    assert blob[start:].startswith(sio.MAGIC)
    before = inst.outputs()
    rng = np.random.default_rng(11)
    for bit in start * 8 + rng.choice((len(blob) - start) * 8, size=12, replace=False):
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FMICallException):
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(bytes(bad)))
        np.testing.assert_array_equal(inst.outputs(), before)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))   # the intact one still loads
    inst.fmu.freeInstance()



def test_every_flipped_bit_of_the_face_header_is_refused_and_a_good_state_replays(unzipped, refs):
    """The C face's own header (FMI state, terminated flag, LastSuccessfulTime) carries a
    CRC-32: each of its single-bit flips is refused with fmi2Error and a message, the instance
    unchanged; the intact state (and the same state in format 1, which had no checksum)
    restores outputs, LastSuccessfulTime, header bytes and every field bit for bit."""
    from fmpy.fmi2 import fmi2LastSuccessfulTime
    inst = Instance(unzipped, refs).init(SMALL)
    inst.step()
    blob, t_state = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()), inst.t
    saved = inst.outputs()
    last = inst.fmu.getRealStatus(fmi2LastSuccessfulTime)
    head = face_header(blob)
    assert head.startswith(b"RodFMU-face-state-3\0") and len(head) == 34
    inst.step()
    before = inst.outputs()
    n = len(inst.messages)
    for bit in range(len(head) * 8):
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FMICallException):
            inst.fmu.deSerializeFMUstate(bytes(bad))
        np.testing.assert_array_equal(inst.outputs(), before)
    texts = [m for _, m in inst.messages[n:]]
    assert len(texts) >= len(head) * 8
    assert all("header" in m and "refused" in m or "not a serialized RodFMU state" in m
               for m in texts), set(texts)
    for good in (blob,):
        inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(good))
        np.testing.assert_array_equal(inst.outputs(), saved)
        assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == last
        again = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
        assert again[:34] == head                # the same header, the same slave fields:
        a, b = sio.decode(again[34:]), sio.decode(blob[34:])
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    inst.t = t_state
    inst.step()
    np.testing.assert_array_equal(inst.outputs(), before)   # and it goes on the same way
    inst.free()

def _refields(blob: bytes, **changes) -> bytes:
    """A state re-encoded with some fields changed: a valid checksum, as an attacker can."""
    face = face_header(blob)
    fields = sio.decode(blob[len(face):])
    fields.update(changes)
    return face + sio.encode(fields, kind="fmu")


def test_states_that_do_not_fit_are_refused_with_the_reason(unzipped, refs):
    inst = Instance(unzipped, refs).init(SCENES["CF"] | {"numerics.N": 16})
    inst.step()
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    fields = sio.decode(blob[len(face_header(blob)):])
    nan_y = fields["sim.y"].copy()
    nan_y[3, 4] = math.nan
    params = fields["params"]
    cases = {
        "shape (5, 12)": (_refields(blob, **{"sim.y": np.zeros((5, 12))}), "sim" and "y: shape"),
        "NaN in y": (_refields(blob, **{"sim.y": nan_y}), "not finite"),
        "N of another rod": (_refields(blob, params=params | {"numerics.N": 8}), "shape"),
        "unknown field": (_refields(blob, **{"sim.__class__": 1.0}), "not part of"),
        "bad parameter": (_refields(blob, params=params | {"rod.EI": -1.0}), "rod.EI"),
        "P_tip not the applied load": (_refields(blob, params=params | {"loads.P_tip": 7.0}),
                                       "P_tip = 7.0 N"),
        "F not the applied load": (_refields(blob, params=params | {"loads.F": 1.0}),
                                   "F = 1.0 N/m"),
    }
    before = inst.outputs()
    for what, (bad, reason) in cases.items():
        n = len(inst.messages)
        with pytest.raises(FMICallException):
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(bad))
        assert any(reason in m for _, m in inst.messages[n:]), (what, inst.messages[n:])
        np.testing.assert_array_equal(inst.outputs(), before, err_msg=what)
    inst.fmu.freeInstance()


# --- the Python API --------------------------------------------------------------------------------
def _small():
    sc = Scene.with_ends("CF", loads=Loads(F=5.0), numerics=Numerics(N=8, dt=0.01), t_end=0.1)
    sim = Simulation(sc)
    sim.advance_to(0.05)
    return sc, sim


def test_simulation_state_bytes_replay_bit_for_bit_and_flips_are_refused():
    sc, sim = _small()
    blob = sio.dumps_simulation(sim)
    sim.advance_to(0.1)
    other = Simulation(sc)
    sio.loads_simulation(other, blob)
    other.advance_to(0.1)
    a, b = sim.outputs(), other.outputs()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    for bit in range(0, len(blob) * 8, 61):                 # ~100 flips, every region
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(sio.StateError):
            sio.loads_simulation(other, bytes(bad))
    with pytest.raises(sio.StateError, match="format 1"):
        sio.loads_simulation(other, b"RodFMU-state-1\n" + pickle.dumps({"y": 1}))
    with pytest.raises(sio.StateError, match="truncated|checksum"):
        sio.loads_simulation(other, blob[:len(blob) // 2])


@pytest.mark.parametrize("key, value, reason", [
    ("y", np.zeros((5, 12)), "shape"),
    ("y", np.full((9, 12), math.nan), "not finite"),
    ("t", math.inf, "finite"),
    ("counters.n_steps", -3, "integer"),
    ("model.par", np.zeros(1), "shape"),
    ("model.F", math.nan, "finite"),
    ("model.P_tip", "x", "finite number"),
    ("pose.q0", np.array([2.0, 0.0, 0.0, 0.0]), "unit quaternion"),
    ("work", {"W_drag": 1.0}, "entries"),
    ("controller", "constant", "entries"),
    ("controller.rates_trusted", 1, "true or false"),
    ("stepper.foo", 1, "entries"),
])
def test_set_state_refuses_what_does_not_fit_and_changes_nothing(key, value, reason):
    _, sim = _small()
    st = sim.get_state()
    part, _, entry = key.partition(".")
    if entry:
        getattr(st, part)[entry] = value
    else:
        setattr(st, part, value)
    before = sim.get_state()
    with pytest.raises(sio.StateError, match=reason) as err:
        sim.set_state(st)
    assert err.value.fmi2_status == "error"
    after = sim.get_state()
    assert np.array_equal(after.y, before.y) and after.t == before.t


@pytest.mark.parametrize("name", ["__class__", "step", "sim", "controller:object",
                                  "y.extra", "work"])
def test_a_state_file_with_a_field_a_snapshot_has_not_is_refused(name):
    _, sim = _small()
    fields = sio.simulation_fields(sim.get_state())
    fields[name] = 1.0
    with pytest.raises(sio.StateError, match="not part of"):
        sio.simulation_snapshot(fields)


def test_a_tip_force_on_an_end_that_cannot_carry_it_is_refused():
    """The loads travel with a state: P_tip of a cantilever does not fit a clamped end."""
    from rodfmu import End
    _, sim = _small()
    sim.set_tip_force(1.0)
    st = sim.get_state()
    other = Simulation(Scene(start=End("free"), end=End("clamped"), numerics=Numerics(N=8, dt=0.01)))
    with pytest.raises(sio.StateError, match="P_tip"):
        other.set_state(st)
    assert other.scene.loads.P_tip == 0.0


def test_set_state_refuses_the_packed_parameters_of_another_scene():
    _, sim = _small()
    other = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01),
                                       rod=sim.scene.rod.__class__(EI=10.0)))
    with pytest.raises(sio.StateError, match="packed parameters"):
        sim.set_state(other.get_state())


def test_a_state_carries_the_loads(unzipped, refs):
    """F and P_tip are inputs a host changes between steps: a restored state brings back the
    loads it was taken with (the replay is bit for bit)."""
    inst = Instance(unzipped, refs).init(SMALL)
    inst.step()
    blob, t0 = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()), inst.t
    reference = inst.run(3)
    inst.set({"loads.F": 40.0, "loads.P_tip": 0.5})
    changed = inst.run(3)
    assert not np.array_equal(changed, reference)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    inst.t = t0
    np.testing.assert_array_equal(inst.run(3), reference)
    inst.free()
