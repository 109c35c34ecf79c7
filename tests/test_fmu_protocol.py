"""The wire between RodFMU's C face and its model process, without building the FMU:
the request numbers both halves use, and the model process's reading of frames
(rodfmu/fmu/protocol.py, rodfmu/fmu/runtime.py's Channel)."""
import re
import socket
import threading
import time
from pathlib import Path

import pytest

from rodfmu.fmu import protocol as P
from rodfmu.fmu.runtime import Channel, spare_core, usable_cpus

C_FACE = Path(__file__).resolve().parents[1] / "rodfmu" / "fmu" / "native" / "rodfmu_fmi2.c"


def _c_enum(pattern: str) -> list:
    body = re.search(pattern, C_FACE.read_text(), re.S).group(1)
    return [name.split("=")[0].strip() for name in body.split(",") if name.strip()]


def test_the_requests_and_value_types_are_numbered_alike_in_c_and_python():
    assert "enum op { OP_NEW = 1," in C_FACE.read_text()        # numbered from 1
    ops = _c_enum(r"enum op \{(.*?)\};")
    python = {name: getattr(P, name) for name in
              ("NEW", "CALL", "SETUP", "GET", "SET", "STEP", "GET_STATE", "SET_STATE",
               "FREE_STATE", "STATE_BYTES", "STATE_FROM_BYTES", "QUIT")}
    assert {f"OP_{k}": v for k, v in python.items()} == {op: i for i, op in enumerate(ops, 1)}
    types = _c_enum(r"typedef enum \{(.*?)\} value_type;")
    assert types == ["T_REAL", "T_INTEGER", "T_BOOLEAN", "T_STRING"]
    assert (P.REAL, P.INTEGER, P.BOOLEAN, P.STRING) == (0, 1, 2, 3)
    text = C_FACE.read_text()               # a note's status and the notices' category
    assert f"#define STATUS_NOTE ({P.NOTE})" in text
    assert f'#define NOTICE_CATEGORY "{P.NOTICE}"' in text


def _frame(body: bytes) -> bytes:
    return len(body).to_bytes(4, "little") + body


@pytest.mark.parametrize("spin", ["0", "300"])
def test_frames_split_or_joined_in_any_way_arrive_whole(spin):
    """A frame cut into pieces, two frames in one send, and a frame sent after the watching
    window has passed (the reader then blocks) are all read whole and in order."""
    a, b = socket.socketpair()
    channel = Channel(b, environ={"RODFMU_SPIN_US": spin})
    bodies = [bytes([P.STEP]) + bytes(range(200)), bytes([P.GET]) + b"x" * 70_000,
              bytes([P.QUIT])]
    wire = b"".join(_frame(body) for body in bodies)

    def writer():
        a.sendall(wire[:3])                 # inside the length
        time.sleep(0.01)                    # past a 300 µs watching window
        a.sendall(wire[3:150])
        time.sleep(0.01)
        a.sendall(wire[150:])               # the rest of the first and both others at once
    thread = threading.Thread(target=writer)
    thread.start()
    assert [channel.request() for _ in bodies] == bodies
    thread.join()
    a.close()
    with pytest.raises(EOFError):
        channel.request()


def test_a_frame_no_face_sends_is_refused():
    a, b = socket.socketpair()
    a.sendall((0).to_bytes(4, "little"))
    with pytest.raises(ValueError, match="0 bytes"):
        Channel(b, environ={"RODFMU_SPIN_US": "0"}).request()
    a.sendall((P.MAX_FRAME + 1).to_bytes(4, "little"))
    with pytest.raises(ValueError):
        Channel(b, environ={"RODFMU_SPIN_US": "0"}).request()


@pytest.mark.parametrize("text, seconds", [("0", 0.0), ("250", 250e-6), ("-5", 0.0),
                                           ("many", 0.0), ("inf", 0.0), ("5e9", 1.0)])
def test_rodfmu_spin_us_sets_the_watching_bound(text, seconds):
    """What a user sets wins, bounded to 1 s; what cannot be read means no watching."""
    a, b = socket.socketpair()
    assert Channel(b, environ={"RODFMU_SPIN_US": text})._spin() == pytest.approx(seconds)


@pytest.mark.parametrize("reads, cpus, spare", [
    (["0.98 0.97 0.95 2/115 8000"] * 3, 2, True),        # the pair alone: its two tasks
    (["1.90 1.20 0.90 3/117 8001"] * 3, 2, False),       # and another job running
    (["0.10 0.20 0.30 3/117 1", "0.10 0.20 0.30 2/117 2", "0.10 0.20 0.30 4/117 3"], 2, True),
    (["0.10 0.20 0.30 5/200 1"] * 3, 4, False),
    (["0 0 0 1/100 1"] * 3, 1, False),                  # one CPU: never (the peer needs it)
    (["garbled"], 2, False)])
def test_a_core_is_spare_by_the_tasks_running_now_not_the_load_average(reads, cpus, spare):
    """The watching rule counts runnable tasks now, the least of three reads (a task that
    passes does not count), so that the pair's own load never turns it off; what cannot be
    read means no watching."""
    assert spare_core(reads, cpus) is spare


@pytest.mark.parametrize("cpu_max, cpus", [("max 100000\n", 8), ("150000 100000\n", 2),
                                           ("100000 100000", 1), ("", 8), ("garbled", 8)])
def test_usable_cpus_are_capped_by_the_cgroup_quota(cpu_max, cpus):
    """A container's CPU quota (cgroup v2 cpu.max, rounded up) caps the affinity mask's
    count; no quota ("max") or an unreadable file leaves it."""
    assert usable_cpus(affinity=8, cpu_max=cpu_max) == cpus


def test_the_rule_reads_this_machine():
    """Read from the system, the rule gives an answer (a bool) and a positive CPU count."""
    assert isinstance(spare_core(), bool)
    assert usable_cpus() >= 1
