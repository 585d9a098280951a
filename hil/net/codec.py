"""The message codec shared by every node, the simulator, the recorder and the reader.

Every message is a CDR (ROS 2, XCDR1 little-endian) serialisation of a ROS 2 message type
whose definition (``schema_text``) the recording stores as the channel's ``ros2msg``
schema, with message encoding ``cdr``: Foxglove, ``mcap-ros2-support`` and any ROS 2 tool
decode every field by name, and the bytes are still the ones sent (the recorder does not
re-encode, the HMAC covers exactly what went on the wire). This module is the one home of
the layout: the recorder, the reader and the simulator's writer use its functions.

Layout (offsets in bytes; CDR aligns each field to its size counted from byte 4):

    offset size field
    0      4    encapsulation  00 01 00 00 (CDR, little-endian)
    4      8    seq        uint64, the sender's sequence number on this key
    12     8    t_send_ns  int64, sender's clock at send, ns (wall clock; virtual in hil sim)
    20     8    t_sim      float64, scenario time of the sample, s since the run's t0
    28     2    agent      uint16, 1-based agent id (0: none)
    30     2    flags      uint16; bit 0: UNSIGNED (a measurement without a real tag,
                           simulator only); bit 1: SLIP (Y: the plant applied an older
                           command than the previous tick's over the tick this sample ends;
                           MEAS: this sample's y did; hil.nodes.plant); bits 8-15: LAG of a
                           SLIP, how many ticks older the applied command was (1..253),
                           254: older still, 255: none (fail-safe zero)
    32     1    kind       uint8, see Kind
    33     1    version    uint8, 2 (1 was the hand-made layout before CDR)
    34     2    (padding)
    36     8L   the L named float64 fields of the kind (STATUS: STATUS_FIELDS; others none)
    36+8L  4    n          uint32, length of the value sequence
    40+8L  4    (padding)
    44+8L  8n   values     float64[n]
    44+8L+8n 32 tag        uint8[32], HMAC-SHA256, kind MEAS only (see hil.net.auth)

So a message of N = L + n values (as ``Message.values`` holds them: the named fields, then
the sequence) is ``HEADER_SIZE + 8 N`` bytes (plus the tag). Values per kind: Y, MEAS
(ybar), YHAT, U, UC: the p-vector; TRUTH_X: the true state (m); TRUTH_UA: the true
injection (p); STATUS: STATUS_FIELDS followed by uahat (p).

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

#: The CDR encapsulation header (representation CDR_LE, options 0): the message's magic.
MAGIC = b"\x00\x01\x00\x00"
VERSION = 3
#: The fields every message starts with, up to the kind's named fields.
COMMON = struct.Struct("<4sQqdHHBBxx")
#: A value sequence's length and the padding that aligns its float64s.
SEQ_LEN = struct.Struct("<I4x")
#: Bytes before the values of a kind without named fields (all but STATUS).
HEADER_SIZE = COMMON.size + SEQ_LEN.size
#: The 36-byte common fields and the sequence length of a kind without named fields.
HEADER = struct.Struct("<4sQqdHHBBxxI4x")
TAG_SIZE = 32
MAX_VALUES = 4096
FLAG_UNSIGNED = 1
FLAG_SLIP = 2
#: a gateway's heartbeat: ybar sent again unchanged, not an event (hil.nodes.gateway)
FLAG_HEARTBEAT = 4
LAG_SHIFT = 8
#: the LAG of a slip whose command was older than 253 ticks, and of one where none applied
LAG_OLDER, LAG_NONE = 254, 255
#: the flags a gateway carries from a y into its measurement
SLIP_BITS = FLAG_SLIP | (0xFF << LAG_SHIFT)
_KIND_AT = 32  # the kind's byte, in a message's header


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
                "statistic", "threshold", "drift", "drift_threshold", "tests")
#: The measurement authentication counters in a STATUS message (0 in a simulated run).
STATUS_COUNTERS = ("accepted", "rejected_tag", "rejected_agent", "rejected_replay",
                   "rejected_stale", "rejected_malformed")
#: A networked controller's view of its own detector (0 in a simulated run): ``degraded``,
#: the bits of the reasons it could not flag an attack in time at this tick
#: (hil.nodes.control_loop.DEGRADED), and ``timing_alarm``, raised by a rate of timing
#: faults above the platform's (hil.core.timing_alarm).
STATUS_NETWORK = ("degraded", "timing_alarm")
#: Leading values of a STATUS message, then uahat (p values).
STATUS_FIELDS = STATUS_STATE + STATUS_COUNTERS + STATUS_NETWORK


#: ROS 2 field names are lower case: the schema's names of the fields that are not.
_SCHEMA_NAME = {"S": "storage", "dS": "storage_rate"}
#: The named float64 fields of each kind, before its value sequence (names of the schema).
NAMED: dict[Kind, tuple[str, ...]] = {
    Kind.STATUS: tuple(_SCHEMA_NAME.get(f, f) for f in STATUS_FIELDS)}
#: The name of each kind's value sequence in its schema.
SEQUENCE = {Kind.Y: "y", Kind.MEAS: "ybar", Kind.YHAT: "yhat", Kind.U: "u", Kind.UC: "uc",
            Kind.STATUS: "uahat", Kind.TRUTH_X: "x", Kind.TRUTH_UA: "ua"}
#: kind value -> number of named fields (also: which kind values exist).
_LEAD = {k.value: len(NAMED.get(k, ())) for k in Kind}
#: encode and decode test for STATUS by identity, the one kind with named fields.
_STATUS_LEAD = _LEAD[Kind.STATUS]
assert set(NAMED) == {Kind.STATUS}
_TYPE_NAME = {Kind.Y: "Output", Kind.MEAS: "Measurement", Kind.YHAT: "OutputEstimate",
              Kind.U: "Command", Kind.UC: "AppliedCommand", Kind.STATUS: "Status",
              Kind.TRUTH_X: "TrueState", Kind.TRUTH_UA: "TrueInjection"}
_SEQUENCE_DOC = {Kind.Y: "the plant's output y_i (p)",
                 Kind.MEAS: "the event-triggered measurement ybar_i (p)",
                 Kind.YHAT: "the observer's output estimate yhat_i (p)",
                 Kind.U: "the controller's command u_i (p)",
                 Kind.UC: "the command the plant applies, u_i + u^a_i (p)",
                 Kind.STATUS: "the attack estimate uahat_i (p)",
                 Kind.TRUTH_X: "the true state x_i (m), for evaluation only",
                 Kind.TRUTH_UA: "the true injection u^a_i (p), for evaluation only"}
_HEADER_SCHEMA = """uint64 seq        # the sender's sequence number on this key
int64 t_send_ns   # the sender's clock at send, ns since the Unix epoch
float64 t_sim     # scenario time of the sample, s since the run's t0
uint16 agent      # 1-based agent id (0: none)
uint16 flags      # bit 0 UNSIGNED (simulator), bit 1 SLIP, bits 8-15 LAG (hil.net.codec)
uint8 kind        # the hil.net.codec.Kind
uint8 version     # the codec's version
"""


def schema_name(kind: Kind) -> str:
    """The ROS 2 type name of a kind's messages (the MCAP schema's name)."""
    return f"hil_msgs/msg/{_TYPE_NAME[kind]}"


def schema_text(kind: Kind) -> str:
    """The ROS 2 message definition (``ros2msg``) whose CDR serialisation ``encode``
    writes: every field named, in wire order."""
    lines = [f"# hil message kind {kind.name} ({int(kind)}), codec version {VERSION}",
             _HEADER_SCHEMA.rstrip("\n")]
    lines += [f"float64 {name}" for name in NAMED.get(kind, ())]
    lines.append(f"float64[] {SEQUENCE[kind]}   # {_SEQUENCE_DOC[kind]}")
    if kind is Kind.MEAS:
        lines.append("uint8[32] tag     # HMAC-SHA256 of the bytes before it (hil.net.auth)")
    return "\n".join(lines) + "\n"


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
    """Serialise one message (``values``: the kind's named fields, then its sequence);
    ``tag`` (32 bytes) is appended for MEAS."""
    vals = np.ascontiguousarray(values, dtype=_F8).ravel()
    if kind is not Kind.STATUS:  # no named fields: one pack (identity: Enum hashing is slow)
        return HEADER.pack(MAGIC, seq, t_send_ns, t_sim, agent, flags, kind, VERSION,
                           vals.size) + vals.tobytes() + tag
    n = vals.size - _STATUS_LEAD
    if n < 0:
        raise ValueError(f"STATUS needs at least {_STATUS_LEAD} values, got {vals.size}")
    raw, cut = vals.tobytes(), 8 * _STATUS_LEAD
    return (COMMON.pack(MAGIC, seq, t_send_ns, t_sim, agent, flags, kind, VERSION)
            + raw[:cut] + SEQ_LEN.pack(n) + raw[cut:] + tag)


def _status_values(n: int) -> struct.Struct:
    """A STATUS message's values when its sequence has n: the named fields, the sequence's
    length and padding skipped, the sequence (one unpack from byte COMMON.size)."""
    s = _STATUS_VALUES.get(n)
    if s is None:
        s = _STATUS_VALUES[n] = struct.Struct(f"<{_STATUS_LEAD}d8x{n}d")
    return s


_STATUS_VALUES: dict[int, struct.Struct] = {}


def _all_finite(b: bytes, at: int, n: int) -> bool:
    """Whether the n float64 values at byte ``at`` are finite (NaN/inf are rejected)."""
    if n <= _SMALL_N:
        return all(map(math.isfinite, _VALUES_STRUCTS[n].unpack_from(b, at)))
    return bool(np.isfinite(np.frombuffer(b, dtype=_F8, count=n, offset=at)).all())


def decode(buf: bytes | bytearray | memoryview) -> Message:
    """Parse one message; any malformation is a CodecError with a one-line reason."""
    b = bytes(buf)
    if len(b) < HEADER_SIZE:
        raise CodecError(f"payload of {len(b)} bytes is shorter than the {HEADER_SIZE}-byte header")
    # n is right for every kind but STATUS, whose named fields come first (read again below)
    magic, seq, t_send, t_sim, agent, flags, kind, ver, n = HEADER.unpack_from(b)
    if magic != MAGIC:
        raise CodecError(f"bad encapsulation {magic!r} (not little-endian CDR)")
    if ver != VERSION:
        raise CodecError(f"unsupported version {ver}")
    k = _KIND_BY_VALUE.get(kind)
    if k is None:
        raise CodecError(f"unknown kind {kind}")
    if k is Kind.STATUS:
        return _decode_status(b, seq, t_send, t_sim, agent, flags)
    if n > MAX_VALUES:
        raise CodecError(f"{n} values is more than {MAX_VALUES}")
    want = HEADER_SIZE + 8 * n + (TAG_SIZE if k is Kind.MEAS else 0)
    if len(b) != want:
        raise CodecError(f"{k.name} payload is {len(b)} bytes, its header says {want}")
    if not _all_finite(b, HEADER_SIZE, n):
        raise CodecError("non-finite value")
    if not math.isfinite(t_sim):
        raise CodecError("non-finite t_sim")
    # A writable copy: a read-only view is another type to numba, so every kernel fed a
    # received value would compile a second signature in the middle of a run (measured on
    # a first run: three controllers and two gateways compiling at once, 61% of deadlines
    # missed); the copy costs well under a microsecond for a few values.
    vals = np.frombuffer(b, dtype=_F8, count=n, offset=HEADER_SIZE).copy()
    tag = b[want - TAG_SIZE:] if k is Kind.MEAS else b""
    return Message(k, agent, seq, t_send, t_sim, vals, flags, tag)


def _decode_status(b: bytes, seq: int, t_send: int, t_sim: float, agent: int,
                   flags: int) -> Message:
    """The rest of ``decode`` for STATUS: named fields, then the sequence (one unpack)."""
    at = COMMON.size + 8 * _STATUS_LEAD
    if len(b) < at + SEQ_LEN.size:
        raise CodecError(f"STATUS payload of {len(b)} bytes ends before its values")
    (n,) = SEQ_LEN.unpack_from(b, at)
    if _STATUS_LEAD + n > MAX_VALUES:
        raise CodecError(f"{_STATUS_LEAD + n} values is more than {MAX_VALUES}")
    want = HEADER_SIZE + 8 * (_STATUS_LEAD + n)
    if len(b) != want:
        raise CodecError(f"STATUS payload is {len(b)} bytes, its header says {want}")
    values = _status_values(n).unpack_from(b, COMMON.size)
    if not all(map(math.isfinite, values)):
        raise CodecError("non-finite value")
    if not math.isfinite(t_sim):
        raise CodecError("non-finite t_sim")
    return Message(Kind.STATUS, agent, seq, t_send, t_sim, np.array(values), flags)


_PEEK = struct.Struct("<4sQq")


def peek(buf: bytes) -> tuple[int, int] | None:
    """(seq, t_send_ns) of a payload that starts like a message, else None: what the
    recorder stores as an MCAP message's sequence and publish time, without decoding."""
    if len(buf) < HEADER_SIZE:
        return None
    magic, seq, t_send = _PEEK.unpack_from(buf)
    return (seq, t_send) if magic == MAGIC else None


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
        lead = _LEAD.get(buf[at + _KIND_AT])
        if buf[at: at + 4] != MAGIC or lead is None or end - at < HEADER_SIZE + 8 * lead:
            raise CodecError(f"pack: no message header at byte {at}")
        (n,) = SEQ_LEN.unpack_from(buf, at + COMMON.size + 8 * lead)
        if lead + n > MAX_VALUES:
            raise CodecError(f"pack: no message header at byte {at}")
        size = (HEADER_SIZE + 8 * (lead + n)
                + (TAG_SIZE if buf[at + _KIND_AT] == Kind.MEAS else 0))
        if at + size > end:
            raise CodecError(f"pack: the message at byte {at} runs past the payload's end")
        out.append(buf[at: at + size])
        at += size
    return out


def dtype(kind: Kind, n: int) -> np.dtype:
    """The numpy record of one message of ``kind`` with ``n`` values (named fields
    included): an array of it has the bytes of ``encode``, message after message."""
    lead = _LEAD[kind]
    fields: list[tuple] = [("magic", "S4"), ("seq", "<u8"), ("t_send", "<i8"),
                           ("t_sim", "<f8"), ("agent", "<u2"), ("flags", "<u2"),
                           ("kind", "u1"), ("ver", "u1"), ("pad", "V2")]
    if lead:
        fields.append(("lead", "<f8", (lead,)))
    fields += [("n", "<u4"), ("pad2", "V4"), ("v", "<f8", (n - lead,))]
    if kind is Kind.MEAS:
        fields.append(("tag", "V32"))  # raw: "S32" would strip trailing zero bytes
    return np.dtype(fields)


def encode_many(kind: Kind, agent: int, seq: Array, t_send_ns: Array, t_sim: Array,
                values: Array, flags: int = 0) -> list[bytes]:
    """``encode`` of many messages of one channel in one vectorised pass (the same bytes;
    MEAS tags all zero): what the simulator writes."""
    vals = np.asarray(values, dtype=_F8).reshape(len(seq), -1)
    lead = _LEAD[kind]
    arr = np.zeros(len(seq), dtype=dtype(kind, vals.shape[1]))
    arr["magic"], arr["ver"], arr["kind"], arr["agent"] = MAGIC, VERSION, int(kind), agent
    arr["flags"], arr["seq"], arr["t_send"], arr["t_sim"] = flags, seq, t_send_ns, t_sim
    arr["n"] = vals.shape[1] - lead
    if lead:
        arr["lead"] = vals[:, :lead]
    arr["v"] = vals[:, lead:]
    buf, size = arr.tobytes(), arr.dtype.itemsize
    return [buf[k * size:(k + 1) * size] for k in range(len(seq))]


@dataclass(frozen=True)
class Rows:
    """Many messages of one channel as columns (``decode_many``); ``ok`` marks the rows
    that are well-formed messages of the kind and size asked for."""

    ok: Array
    agent: Array
    flags: Array
    seq: Array
    t_send_ns: Array
    t_sim: Array
    values: Array
    tags: list[bytes]


def decode_many(data: bytes, kind: Kind, n: int) -> Rows:
    """Decode back-to-back messages that all have ``n`` values (``len(data)`` a multiple of
    the message size) in one vectorised pass, with ``decode``'s checks per row."""
    arr = np.frombuffer(data, dtype=dtype(kind, n))
    lead = _LEAD[kind]
    values = (np.hstack([arr["lead"], arr["v"].reshape(len(arr), -1)]) if lead
              else arr["v"].reshape(len(arr), -1))
    ok = ((arr["magic"] == MAGIC) & (arr["ver"] == VERSION) & (arr["kind"] == int(kind))
          & (arr["n"] == n - lead) & np.isfinite(arr["t_sim"])
          & np.all(np.isfinite(values), axis=1))
    tags = [bytes(t) for t in arr["tag"]] if kind is Kind.MEAS else []
    return Rows(ok, arr["agent"].astype(np.int64), arr["flags"].astype(np.int64),
                arr["seq"].astype(np.int64), arr["t_send"], arr["t_sim"].astype(float),
                values.astype(float), tags)
