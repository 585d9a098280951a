"""The codec round-trips every kind and turns every malformation into a CodecError."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from hil.net import codec
from hil.net.codec import HEADER_SIZE, TAG_SIZE, CodecError, Kind, decode, encode

TAG = bytes(range(TAG_SIZE))


def _encode(kind: Kind, values: object, **kw: object) -> bytes:
    tag = TAG if kind is Kind.MEAS else b""
    return encode(kind, 3, 42, 1_700_000_000_123_456_789, 1.25, values, tag=tag, **kw)


@pytest.mark.parametrize("kind", list(Kind))
def test_round_trip_every_kind(kind: Kind) -> None:
    values = np.array([0.5, -1e300, 3.0])
    m = decode(_encode(kind, values, flags=codec.FLAG_UNSIGNED))
    assert (m.kind, m.agent, m.seq, m.t_send_ns, m.t_sim) == (kind, 3, 42,
                                                              1_700_000_000_123_456_789, 1.25)
    assert m.flags == codec.FLAG_UNSIGNED
    np.testing.assert_array_equal(m.values, values)
    assert m.tag == (TAG if kind is Kind.MEAS else b"")


@pytest.mark.parametrize("n", [0, 1, codec._SMALL_N, codec._SMALL_N + 1, 1000])
def test_round_trip_sizes_and_input_types(n: int) -> None:
    values = [float(i) / 7 for i in range(n)]
    b = _encode(Kind.Y, values)
    assert len(b) == HEADER_SIZE + 8 * n
    np.testing.assert_array_equal(decode(memoryview(b)).values, values)
    assert decode(bytearray(b)).values.dtype == np.float64


def test_layout_is_the_documented_one() -> None:
    b = _encode(Kind.MEAS, [2.0])
    assert b[:4] == b"HL\x01\x02"
    assert struct.unpack_from("<HHQqdH", b, 4) == (3, 0, 42, 1_700_000_000_123_456_789, 1.25, 1)
    assert struct.unpack_from("<d", b, HEADER_SIZE) == (2.0,)
    assert b[-TAG_SIZE:] == TAG


def _with_byte(b: bytes, offset: int, value: int) -> bytes:
    return b[:offset] + bytes([value]) + b[offset + 1:]


GOOD = _encode(Kind.U, [1.0, 2.0])
MALFORMED = {
    "empty": b"",
    "shorter than header": GOOD[: HEADER_SIZE - 1],
    "truncated values": GOOD[:-1],
    "trailing byte": GOOD + b"\0",
    "bad magic": b"XX" + GOOD[2:],
    "bad version": _with_byte(GOOD, 2, 9),
    "unknown kind": _with_byte(GOOD, 3, 99),
    "kind zero": _with_byte(GOOD, 3, 0),
    "meas without tag": _encode(Kind.MEAS, [1.0])[:-TAG_SIZE],
    "too many values": GOOD[:32] + struct.pack("<H", codec.MAX_VALUES + 1),
    "nan value": _encode(Kind.U, [1.0, float("nan")]),
    "inf value": _encode(Kind.U, [float("-inf")]),
    "nan in large vector": _encode(Kind.TRUTH_X, [0.0] * 100 + [float("nan")]),
    "nan t_sim": encode(Kind.U, 1, 1, 1, float("nan"), [1.0]),
}


@pytest.mark.parametrize("name", list(MALFORMED))
def test_malformed_payloads_raise_codec_error(name: str) -> None:
    with pytest.raises(CodecError) as info:
        decode(MALFORMED[name])
    assert "\n" not in str(info.value)


def test_codec_error_is_a_value_error() -> None:
    assert issubclass(CodecError, ValueError)


def test_slip_flags_carry_the_lag_of_the_applied_command() -> None:
    assert codec.slip_lag(0) == 0 and codec.slip_lag(codec.FLAG_UNSIGNED) == 0
    for lag in (1, 2, 17, 253):
        assert codec.slip_lag(codec.slip_flags(lag)) == lag
    assert codec.slip_lag(codec.slip_flags(1000)) == codec.LAG_OLDER  # older still: unknown
    assert codec.slip_lag(codec.slip_flags(None)) is None  # none applied (fail-safe zero)
    flags = codec.slip_flags(5)
    assert flags & codec.FLAG_SLIP and flags & ~codec.SLIP_BITS == 0
    assert decode(encode(Kind.Y, 1, 3, 0, 0.0, [1.0], flags)).flags == flags


def test_a_pack_splits_into_the_messages_put_in_it() -> None:
    msgs = [encode(Kind.STATUS, 2, s, 10 * s, 0.01 * s, np.arange(s + 1.0)) for s in range(4)]
    msgs.append(encode(Kind.MEAS, 1, 9, 0, 0.0, [1.0], tag=b"t" * TAG_SIZE))
    assert codec.split(codec.pack(msgs)) == msgs
    assert codec.split(msgs[0]) == [msgs[0]]  # a single message is a pack of one
    assert codec.split(b"") == []
    whole = codec.pack(msgs)
    for bad in (whole[:-1], whole + b"HL", b"XX" + whole[2:]):
        with pytest.raises(CodecError):
            codec.split(bad)


def test_decode_expected_takes_only_what_the_key_carries() -> None:
    """Every receiving node's one check: right kind, right agent (or any of a range), right
    size; anything else is a CodecError saying which (counted "malformed")."""
    from hil.net.codec import decode_expected

    good = encode(Kind.UC, 2, 7, 1, 0.5, [1.0, 2.0])
    assert decode_expected(good, Kind.UC, 2, 2).seq == 7
    assert decode_expected(good, Kind.UC, range(1, 4), 2).agent == 2
    for kind, agent, size, says in [(Kind.Y, 2, 2, "where Y was expected"),
                                    (Kind.UC, 3, 2, "agent 2, not 3"),
                                    (Kind.UC, range(3, 6), 2, "agent 2"),
                                    (Kind.UC, 2, 3, "2 values, not 3")]:
        with pytest.raises(CodecError, match=says):
            decode_expected(good, kind, agent, size)
    with pytest.raises(CodecError, match="shorter"):
        decode_expected(good[:10], Kind.UC, 2, 2)
