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


def _values_of(kind: Kind, p: int = 3) -> np.ndarray:
    """Values for a message of ``kind``: its named fields (STATUS's), then p more."""
    lead = len(codec.NAMED.get(kind, ()))
    return np.concatenate([np.arange(lead) * 0.5, [0.5, -1e300, 3.0][:p]])


@pytest.mark.parametrize("kind", list(Kind))
def test_round_trip_every_kind(kind: Kind) -> None:
    values = _values_of(kind)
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
    assert b[:4] == b"\x00\x01\x00\x00"  # CDR, little-endian
    assert struct.unpack_from("<QqdHHBBxxI4x", b, 4) == (42, 1_700_000_000_123_456_789, 1.25,
                                                          3, 0, 2, 3, 1)
    assert struct.unpack_from("<d", b, HEADER_SIZE) == (2.0,)
    assert b[-TAG_SIZE:] == TAG
    n = len(codec.STATUS_FIELDS)
    status = _encode(Kind.STATUS, np.arange(n + 2.0))
    assert struct.unpack_from(f"<{n}dI4x2d", status, 36) == (*np.arange(n + 2.0)[:n], 2,
                                                            float(n), n + 1.0)
    assert len(status) == HEADER_SIZE + 8 * (n + 2)


@pytest.mark.parametrize("kind", list(Kind))
def test_an_independent_ros2_reader_decodes_every_field_by_name(kind: Kind) -> None:
    """The schema is the truth a viewer relies on: mcap-ros2-support's own CDR reader,
    given only ``schema_text``, finds every field where ``encode`` put it."""
    from mcap_ros2._dynamic import generate_dynamic

    values = _values_of(kind, 2)
    b = _encode(kind, values, flags=codec.FLAG_SLIP)
    msg = generate_dynamic(codec.schema_name(kind), codec.schema_text(kind))[
        codec.schema_name(kind)](b)
    assert (msg.seq, msg.t_send_ns, msg.t_sim, msg.agent, msg.flags, msg.kind,
            msg.version) == (42, 1_700_000_000_123_456_789, 1.25, 3, codec.FLAG_SLIP,
                             int(kind), codec.VERSION)
    named = codec.NAMED.get(kind, ())
    assert [getattr(msg, f) for f in named] == values[:len(named)].tolist()
    assert list(getattr(msg, codec.SEQUENCE[kind])) == values[len(named):].tolist()
    if kind is Kind.MEAS:
        assert bytes(msg.tag) == TAG


@pytest.mark.parametrize("kind", list(Kind))
def test_the_vectorised_codec_writes_and_reads_the_same_bytes(kind: Kind) -> None:
    vals = np.stack([_values_of(kind) + k for k in range(4)])
    seq, t_ns, t = np.arange(4), np.arange(4) * 10**6, np.arange(4) * 1e-3
    many = codec.encode_many(kind, 3, seq, t_ns, t, vals, codec.FLAG_UNSIGNED)
    zero_tag = b"\0" * TAG_SIZE if kind is Kind.MEAS else b""
    assert many == [encode(kind, 3, k, int(t_ns[k]), float(t[k]), vals[k],
                           codec.FLAG_UNSIGNED, zero_tag) for k in range(4)]
    rows = codec.decode_many(b"".join(many), kind, vals.shape[1])
    assert rows.ok.all()
    np.testing.assert_array_equal(rows.values, vals)
    np.testing.assert_array_equal(rows.seq, seq)
    broken = bytearray(b"".join(many))
    broken[len(many[0]) + 33] = 9  # the second message's version
    assert codec.decode_many(bytes(broken), kind, vals.shape[1]).ok.tolist() == [
        True, False, True, True]


def _with_byte(b: bytes, offset: int, value: int) -> bytes:
    return b[:offset] + bytes([value]) + b[offset + 1:]


GOOD = _encode(Kind.U, [1.0, 2.0])
MALFORMED = {
    "empty": b"",
    "shorter than header": GOOD[: HEADER_SIZE - 1],
    "truncated values": GOOD[:-1],
    "trailing byte": GOOD + b"\0",
    "bad magic": b"XX" + GOOD[2:],
    "big-endian CDR": b"\x00\x00" + GOOD[2:],
    "bad version": _with_byte(GOOD, 33, 9),
    "unknown kind": _with_byte(GOOD, 32, 99),
    "kind zero": _with_byte(GOOD, 32, 0),
    "meas without tag": _encode(Kind.MEAS, [1.0])[:-TAG_SIZE],
    "too many values": GOOD[:36] + struct.pack("<I4x", codec.MAX_VALUES + 1),
    "status cut in its named fields":
        _encode(Kind.STATUS, np.zeros(len(codec.STATUS_FIELDS) + 1))[:80],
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
    n = len(codec.STATUS_FIELDS) + 1.0
    msgs = [encode(Kind.STATUS, 2, s, 10 * s, 0.01 * s, np.arange(n + s)) for s in range(4)]
    msgs.append(encode(Kind.MEAS, 1, 9, 0, 0.0, [1.0], tag=b"t" * TAG_SIZE))
    assert codec.split(codec.pack(msgs)) == msgs
    assert codec.split(msgs[0]) == [msgs[0]]  # a single message is a pack of one
    assert codec.split(b"") == []
    whole = codec.pack(msgs)
    for bad in (whole[:-1], whole + b"\x00\x01", b"XX" + whole[2:]):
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
