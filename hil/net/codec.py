"""The compact binary message codec shared by every node, the simulator and the recorder.

Layout (little-endian), documented in README "Message format" so that any Zenoh client can
decode and produce messages:

    offset size field
    0      2    magic   b"HL"
    2      1    version 1
    3      1    kind    see Kind
    4      2    agent   1-based agent id (0: none)
    6      2    flags   bit 0: UNSIGNED (a measurement without a real tag, simulator only);
                        bit 1: SLIP (Y: the plant applied an older command than the previous
                        tick's over the tick this sample ends; MEAS: this sample's y did;
                        hil.nodes.plant); bits 8-15: LAG of a SLIP, how many ticks older
                        the applied command was (1..253), 254: older still, 255: none
                        (fail-safe zero)
    8      8    seq     u64, the sender's sequence number on this key
    16     8    t_send  i64, sender's clock at send, ns (wall clock; virtual in hil sim)
    24     8    t_sim   f64, scenario time of the sample, s since the run's t0
    32     2    n       u16, number of float64 values
    34     8n   values  float64[n]
    34+8n  32   tag     HMAC-SHA256, kind MEAS only (see hil.net.auth)

Values per kind: Y, MEAS (ybar), YHAT, U, UC: the p-vector; TRUTH_X: the true state (m);
TRUTH_UA: the true injection (p); STATUS: STATUS_FIELDS followed by uahat (p).

A pack is one or more whole messages back to back (``pack``/``split``): the messages that
only the recorder reads (TRUTH_X, TRUTH_UA, STATUS) are put a pack at a time, every
``record.pack_s``, because on a small machine each put and each receive costs a thread
wake-up; the recorder stores each message of a pack as its own MCAP message, with its own
seq and t_send. A single message is a pack of one.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

Array = np.ndarray

MAGIC = b"HL"
VERSION = 1
HEADER = struct.Struct("<2sBBHHQqdH")
HEADER_SIZE = HEADER.size
TAG_SIZE = 32
MAX_VALUES = 4096
FLAG_UNSIGNED = 1
FLAG_SLIP = 2
LAG_SHIFT = 8
#: the LAG of a slip whose command was older than 253 ticks, and of one where none applied
LAG_OLDER, LAG_NONE = 254, 255
#: the flags a gateway carries from a y into its measurement
SLIP_BITS = FLAG_SLIP | (0xFF << LAG_SHIFT)


def slip_flags(lag: int | None) -> int:
    """The flags of a y whose plant applied a command ``lag`` ticks older than assumed
    (None: it applied none, u^c = 0)."""
    code = LAG_NONE if lag is None else min(max(1, lag), LAG_OLDER)
    return FLAG_SLIP | (code << LAG_SHIFT)


def slip_lag(flags: int) -> int | None:
    """The lag of a slip's flags: ticks, or None when no command applied; 0: no slip."""
    if not flags & FLAG_SLIP:
        return 0
    code = (flags >> LAG_SHIFT) & 0xFF
    return None if code == LAG_NONE else code


class Kind(IntEnum):
    Y = 1
    MEAS = 2
    YHAT = 3
    U = 4
    UC = 5
    STATUS = 6
    TRUTH_X = 7
    TRUTH_UA = 8


#: int -> Kind without the enum machinery (``Kind(x)`` costs ~0.5 us per call).
_KIND_BY_VALUE = {k.value: k for k in Kind}
_F8 = np.dtype("<f8")
#: Up to this many values, finiteness is checked on Python floats (struct + math.isfinite,
#: ~0.2 us); above it numpy's vectorised check is cheaper than the per-value loop.
_SMALL_N = 64
_VALUES_STRUCTS = [struct.Struct(f"<{n}d") for n in range(_SMALL_N + 1)]


#: The controller's state in a STATUS message: its mode, the switching law's alarm, then
#: the detector's terms (the names of hil.core.detector.DetectorTerms and of the
#: simulator's Trace).
STATUS_STATE = ("mode", "alarm", "flag", "armed", "violation", "S", "dS", "supply",
                "statistic", "threshold")
#: The measurement authentication counters in a STATUS message (0 in a simulated run).
STATUS_COUNTERS = ("accepted", "rejected_tag", "rejected_agent", "rejected_replay",
                   "rejected_stale", "rejected_malformed")
#: Leading values of a STATUS message, then uahat (p values).
STATUS_FIELDS = STATUS_STATE + STATUS_COUNTERS


def status_rows(columns: dict[str, object], uahat: np.ndarray) -> np.ndarray:
    """STATUS values: STATUS_FIELDS, each from ``columns`` (missing: 0), then uahat. The one
    layout that the controller node and the simulator write.

    One tick (``uahat`` of p values, scalar columns): one row, built as a list, because the
    controller node does this every tick (a few microseconds; numpy's stacking of 16
    one-value arrays cost 30 times that). Many ticks (``uahat`` ticks x p, columns of one
    value per tick): one row per tick."""
    u = np.asarray(uahat, dtype=float)
    if u.ndim == 1:
        return np.concatenate([np.array([float(columns.get(f, 0.0)) for f in STATUS_FIELDS]),
                               u])
    lead = np.zeros((u.shape[0], len(STATUS_FIELDS)))
    for k, f in enumerate(STATUS_FIELDS):
        if f in columns:
            lead[:, k] = columns[f]
    return np.hstack([lead, u])


class CodecError(ValueError):
    """A payload that is not a well-formed message (the receiver counts and drops it)."""


@dataclass(frozen=True)
class Message:
    kind: Kind
    agent: int
    seq: int
    t_send_ns: int
    t_sim: float
    values: Array
    flags: int = 0
    tag: bytes = b""

    @property
    def signed_part_len(self) -> int:
        return HEADER_SIZE + 8 * len(self.values)


def encode(kind: Kind, agent: int, seq: int, t_send_ns: int, t_sim: float, values: Array,
           flags: int = 0, tag: bytes = b"") -> bytes:
    """Serialise one message; ``tag`` (32 bytes) is appended for MEAS."""
    vals = np.ascontiguousarray(values, dtype=_F8).ravel()
    head = HEADER.pack(MAGIC, VERSION, int(kind), agent, flags, seq, t_send_ns, t_sim, vals.size)
    return head + vals.tobytes() + tag


def _all_finite(b: bytes, n: int) -> bool:
    """Whether the n float64 values after the header are finite (NaN/inf are rejected)."""
    if n <= _SMALL_N:
        return all(map(math.isfinite, _VALUES_STRUCTS[n].unpack_from(b, HEADER_SIZE)))
    return bool(np.isfinite(np.frombuffer(b, dtype=_F8, count=n, offset=HEADER_SIZE)).all())


def decode(buf: bytes | bytearray | memoryview) -> Message:
    """Parse one message; any malformation is a CodecError with a one-line reason."""
    b = bytes(buf)
    if len(b) < HEADER_SIZE:
        raise CodecError(f"payload of {len(b)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, ver, kind, agent, flags, seq, t_send, t_sim, n = HEADER.unpack_from(b)
    if magic != MAGIC:
        raise CodecError(f"bad magic {magic!r}")
    if ver != VERSION:
        raise CodecError(f"unsupported version {ver}")
    k = _KIND_BY_VALUE.get(kind)
    if k is None:
        raise CodecError(f"unknown kind {kind}")
    if n > MAX_VALUES:
        raise CodecError(f"{n} values is more than {MAX_VALUES}")
    tag_len = TAG_SIZE if k is Kind.MEAS else 0
    want = HEADER_SIZE + 8 * n + tag_len
    if len(b) != want:
        raise CodecError(f"{k.name} payload is {len(b)} bytes, its header says {want}")
    if not _all_finite(b, n):
        raise CodecError("non-finite value")
    if not math.isfinite(t_sim):
        raise CodecError("non-finite t_sim")
    # A writable copy: a read-only view is another type to numba, so every kernel fed a
    # received value would compile a second signature in the middle of a run (measured on
    # a first run: three controllers and two gateways compiling at once, 61% of deadlines
    # missed); the copy costs well under a microsecond for a few values.
    vals = np.frombuffer(b, dtype=_F8, count=n, offset=HEADER_SIZE).copy()
    tag = b[HEADER_SIZE + 8 * n:] if tag_len else b""
    return Message(k, agent, seq, t_send, t_sim, vals, flags, tag)


def decode_expected(buf: bytes | bytearray | memoryview, kind: Kind, agent: int | range,
                    size: int) -> Message:
    """``decode``, and the message must be the one its key carries: of ``kind``, for
    ``agent`` (one agent, or any of a range for a wildcard subscription) and with ``size``
    values. Every receiving node checks this way, and counts a CodecError as "malformed"."""
    msg = decode(buf)
    if msg.kind is not kind:
        raise CodecError(f"a {msg.kind.name} message where {kind.name} was expected")
    if msg.agent not in (agent if isinstance(agent, range) else (agent,)):
        raise CodecError(f"{kind.name} for agent {msg.agent}, not {agent}")
    if msg.values.size != size:
        raise CodecError(f"{kind.name} with {msg.values.size} values, not {size}")
    return msg


#: The kind of message each key carries, by its topic and leaf (``agent/<i>/y``: Y).
CARRIES = {("agent", "y"): Kind.Y, ("agent", "meas"): Kind.MEAS, ("agent", "yhat"): Kind.YHAT,
           ("agent", "u"): Kind.U, ("agent", "uc"): Kind.UC, ("agent", "status"): Kind.STATUS,
           ("truth", "x"): Kind.TRUTH_X, ("truth", "ua"): Kind.TRUTH_UA}

#: The kinds that travel a pack at a time (only the recorder reads them).
PACKED_KINDS = frozenset({Kind.TRUTH_X, Kind.TRUTH_UA, Kind.STATUS})


def pack(messages: list[bytes]) -> bytes:
    """Whole encoded messages as one payload (see the module docstring)."""
    return b"".join(messages)


def split(buf: bytes) -> list[bytes]:
    """The messages of a pack, each as it was encoded; CodecError if the payload is not a
    sequence of whole messages (the headers' sizes are checked, not the values)."""
    out, at, end = [], 0, len(buf)
    while at < end:
        if end - at < HEADER_SIZE:
            raise CodecError(f"pack ends in {end - at} bytes that are not a whole header")
        magic, _, kind, *_, n = HEADER.unpack_from(buf, at)
        if magic != MAGIC or n > MAX_VALUES:
            raise CodecError(f"pack: no message header at byte {at}")
        size = HEADER_SIZE + 8 * n + (TAG_SIZE if kind == Kind.MEAS else 0)
        if at + size > end:
            raise CodecError(f"pack: the message at byte {at} runs past the payload's end")
        out.append(buf[at: at + size])
        at += size
    return out
