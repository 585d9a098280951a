"""The codec as it was before CDR (version 1, message encoding ``hil-v1``), frozen as the
baseline that ``hil bench crypto`` measures today's codec against (issue 11: the standard
encoding may cost no more than 1.2x the hand-made one). Not used by any node: the code of
hil/net/codec.py at commit 97c8697, reduced to encode and decode.

Layout: ``<2sBBHHQqdH`` (magic b"HL", version 1, kind, agent, flags, seq, t_send_ns, t_sim,
n), n float64 values, a 32-byte tag for MEAS.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from hil.net.codec import (
    _KIND_BY_VALUE,
    _SMALL_N,
    _VALUES_STRUCTS,
    MAX_VALUES,
    TAG_SIZE,
    CodecError,
    Kind,
    Message,
)

HEADER = struct.Struct("<2sBBHHQqdH")
HEADER_SIZE = HEADER.size
_F8 = np.dtype("<f8")


def encode(kind: Kind, agent: int, seq: int, t_send_ns: int, t_sim: float, values: np.ndarray,
           flags: int = 0, tag: bytes = b"") -> bytes:
    vals = np.ascontiguousarray(values, dtype=_F8).ravel()
    head = HEADER.pack(b"HL", 1, int(kind), agent, flags, seq, t_send_ns, t_sim, vals.size)
    return head + vals.tobytes() + tag


def _all_finite(b: bytes, n: int) -> bool:
    if n <= _SMALL_N:
        return all(map(math.isfinite, _VALUES_STRUCTS[n].unpack_from(b, HEADER_SIZE)))
    return bool(np.isfinite(np.frombuffer(b, dtype=_F8, count=n, offset=HEADER_SIZE)).all())


def decode(buf: bytes | bytearray | memoryview) -> Message:
    b = bytes(buf)
    if len(b) < HEADER_SIZE:
        raise CodecError("short")
    magic, ver, kind, agent, flags, seq, t_send, t_sim, n = HEADER.unpack_from(b)
    if magic != b"HL":
        raise CodecError("magic")
    if ver != 1:
        raise CodecError("version")
    k = _KIND_BY_VALUE.get(kind)
    if k is None:
        raise CodecError("kind")
    if n > MAX_VALUES:
        raise CodecError("n")
    tag_len = TAG_SIZE if k is Kind.MEAS else 0
    want = HEADER_SIZE + 8 * n + tag_len
    if len(b) != want:
        raise CodecError("size")
    if not _all_finite(b, n):
        raise CodecError("non-finite value")
    if not math.isfinite(t_sim):
        raise CodecError("non-finite t_sim")
    vals = np.frombuffer(b, dtype=_F8, count=n, offset=HEADER_SIZE).copy()
    tag = b[HEADER_SIZE + 8 * n:] if tag_len else b""
    return Message(k, agent, seq, t_send, t_sim, vals, flags, tag)
