"""The wire format between RodFMU's C face (in the host) and its model process (the child).

The host's FMI calls reach the child as requests on one stream socket (the child's fd 3);
every request gets exactly one reply, which any number of notes may precede: a note carries
log messages that must reach the host while the call is still running (a notice of a wait,
"computing the base state ..."), so a reply's messages would come too late for them.
Standard library only: the frozen runtime and the tests import it, never the host.

Frames, little-endian:
    request  = u32 length | u8 op | payload
    reply    = u32 length | i32 status | u32 n_logs | n_logs × (i32 status, str category,
               str text) | payload (only if status <= fmi2Warning)
    note     = a reply with status NOTE and no payload; the call's reply is still to come
    str      = u32 n | n bytes of UTF-8;   bytes = u32 n | n bytes
    values   = u32 n | n × (f64 | i32 | u8 | str) by type

The C half (rodfmu/fmu/native/rodfmu_fmi2.c) writes and reads the same frames; the op
numbers and types below are its ``enum op``/``enum value_type`` (a test compares them).
"""
from __future__ import annotations

import struct

# requests (the C half's enum op)
NEW, CALL, SETUP, GET, SET, STEP, GET_STATE, SET_STATE, FREE_STATE, STATE_BYTES, \
    STATE_FROM_BYTES, QUIT = range(1, 13)
# value types (the C half's enum value_type)
REAL, INTEGER, BOOLEAN, STRING = range(4)

NOTE = -1                    # the status of a note frame (the C half's STATUS_NOTE)
NOTICE = "logNotice"         # the log category of notices: sent even with debug logging off

MAX_FRAME = 1 << 30          # a frame above 1 GiB is a broken peer, not a message

_U32, _I32, _F64, _U64 = struct.Struct("<I"), struct.Struct("<i"), struct.Struct("<d"), \
    struct.Struct("<Q")


class Reader:
    """Sequential reads of a request's payload; a short payload is a ValueError."""

    def __init__(self, data: bytes):
        self.data, self.pos = memoryview(data), 0

    def _take(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise ValueError("RodFMU: a request from the FMI face is shorter than its content")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def u8(self) -> int:
        return self._take(1)[0]

    def u32(self) -> int:
        return _U32.unpack(self._take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self._take(8))[0]

    def f64(self) -> float:
        return _F64.unpack(self._take(8))[0]

    def raw(self) -> bytes:
        return bytes(self._take(self.u32()))

    def str(self) -> str:
        return self.raw().decode("utf-8")

    def values(self, kind: int, n: int) -> list:
        if kind == REAL:
            return list(struct.unpack(f"<{n}d", self._take(8 * n)))
        if kind == INTEGER:
            return list(struct.unpack(f"<{n}i", self._take(4 * n)))
        if kind == BOOLEAN:
            return [b != 0 for b in self._take(n)]
        return [self.str() for _ in range(n)]


class Writer:
    """A reply's payload, built in pieces."""

    def __init__(self):
        self.parts: list = []

    def u8(self, v: int) -> "Writer":
        self.parts.append(bytes((v & 0xFF,)))
        return self

    def u32(self, v: int) -> "Writer":
        self.parts.append(_U32.pack(v))
        return self

    def i32(self, v: int) -> "Writer":
        self.parts.append(_I32.pack(v))
        return self

    def u64(self, v: int) -> "Writer":
        self.parts.append(_U64.pack(v))
        return self

    def f64(self, v: float) -> "Writer":
        self.parts.append(_F64.pack(v))
        return self

    def raw(self, data: bytes) -> "Writer":
        self.parts.append(_U32.pack(len(data)))
        self.parts.append(bytes(data))
        return self

    def str(self, text: str) -> "Writer":
        return self.raw(text.encode("utf-8", "replace"))

    def values(self, kind: int, values) -> "Writer":
        n = len(values)
        if kind == REAL:
            self.parts.append(struct.pack(f"<{n}d", *values))
        elif kind == INTEGER:
            self.parts.append(struct.pack(f"<{n}i", *values))
        elif kind == BOOLEAN:
            self.parts.append(bytes(1 if v else 0 for v in values))
        else:
            for v in values:
                self.str(v)
        return self

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def frame_length(head: bytes) -> int:
    """The length a frame's 4-byte head announces; ValueError if no peer would send it."""
    (length,) = _U32.unpack(head)
    if not 1 <= length <= MAX_FRAME:
        raise ValueError(f"RodFMU: a frame of {length} bytes announced")
    return length


def note(logs) -> bytes:
    """A note frame: log messages for the host now, ahead of the call's reply."""
    return reply(NOTE, logs)


def reply(status: int, logs, payload: bytes = b"") -> bytes:
    """A whole reply frame: its length, then status, logs and payload."""
    w = Writer().i32(status).u32(len(logs))
    for st, category, text in logs:
        w.i32(st).str(category).str(text)
    body = w.bytes() + payload
    return _U32.pack(len(body)) + body
