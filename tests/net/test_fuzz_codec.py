"""Hostile bytes never crash the decoder or the verifier: each is rejected with a reason."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.net.auth import Signer, Verifier
from hil.net.codec import NAMED, CodecError, Kind, decode, encode

KEY = bytes(range(32))


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_decode_or_raise_codec_error(buf):
    try:
        m = decode(buf)
    except CodecError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert encode(m.kind, m.agent, m.seq, m.t_send_ns, m.t_sim, m.values, m.flags,
                      m.tag) == buf


@settings(max_examples=1000, deadline=None)
@given(st.integers(0, 83), st.integers(0, 255))  # a p=1 measurement is 44 + 8 + 32 bytes
def test_every_single_byte_change_of_a_signed_measurement_is_rejected(pos, value):
    now = 10**18
    good = Signer(KEY, "run", 3).sign(5, now, 1.0, np.array([2.5]))
    bad = bytearray(good)
    if bad[pos % len(bad)] == value:
        return
    bad[pos % len(bad)] = value
    v = Verifier(KEY, "run", 3, 1.0, clock=lambda: now)
    msg, reason = v.check(bytes(bad))
    assert msg is None and reason in {"malformed", "tag", "agent"}
    assert v.check(good)[1] == "ok"


@settings(max_examples=500, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=8),
       st.sampled_from(list(Kind)))
def test_non_finite_values_are_refused(vals, kind):
    lead = len(NAMED.get(kind, ()))
    arr = np.resize(np.array(vals, dtype=float), lead + len(vals))  # STATUS: named ones too
    tag = bytes(32) if kind is Kind.MEAS else b""
    buf = encode(kind, 1, 1, 1, 0.0, arr, 0, tag)
    if np.all(np.isfinite(arr)):
        assert np.array_equal(decode(buf).values, arr)
    else:
        try:
            decode(buf)
        except CodecError:
            pass
        else:
            raise AssertionError("a non-finite value was accepted")
