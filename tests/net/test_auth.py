"""Signing and verification: a good measurement passes, every attack is named and counted."""

from __future__ import annotations

import numpy as np
import pytest

from hil.net.auth import DOMAIN, REASONS, Signer, Verifier, sign_measurement
from hil.net.codec import TAG_SIZE, Kind, encode
from hil.net.replay import ReplayGuard

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
RUN = "run-1"
NOW = 1_800_000_000_000_000_000
YBAR = np.array([0.25, -1.5])


class FakeClock:
    def __init__(self, t: int = NOW) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def verifier(clock: FakeClock) -> Verifier:
    return Verifier(KEY, RUN, agent=2, freshness_s=0.5, clock=clock)


def meas(seq: int = 1, t_send: int = NOW, agent: int = 2, key: bytes = KEY,
         run: str = RUN) -> bytes:
    return sign_measurement(key, run, agent, seq, t_send, 0.1 * seq, YBAR)


def expect(v: Verifier, payload: bytes, reason: str) -> None:
    msg, got = v.check(payload)
    assert got == reason
    assert (msg is not None) == (reason == "ok")


def test_valid_measurement_verifies(verifier: Verifier) -> None:
    msg, reason = verifier.check(meas(seq=7))
    assert reason == "ok" and msg is not None
    assert (msg.kind, msg.agent, msg.seq, msg.t_send_ns) == (Kind.MEAS, 2, 7, NOW)
    np.testing.assert_array_equal(msg.values, YBAR)
    assert verifier.counts == {**dict.fromkeys(REASONS, 0), "ok": 1}
    assert (verifier.accepted, verifier.rejected) == (1, 0)


def test_tag_is_hmac_over_domain_run_and_body() -> None:
    from cryptography.hazmat.primitives import hashes, hmac
    payload = meas()
    h = hmac.HMAC(KEY, hashes.SHA256())
    h.update(DOMAIN + RUN.encode() + b"|" + payload[:-TAG_SIZE])
    assert payload[-TAG_SIZE:] == h.finalize()
    assert payload[:-TAG_SIZE] == encode(Kind.MEAS, 2, 1, NOW, 0.1, YBAR)


def test_signer_matches_one_shot_signing() -> None:
    assert Signer(KEY, RUN, 2).sign(1, NOW, 0.1, YBAR) == meas()


def _flip(b: bytes, i: int) -> bytes:
    i %= len(b)
    return b[:i] + bytes([b[i] ^ 0x01]) + b[i + 1:]


ATTACKS = {
    "forged tag": (meas()[:-TAG_SIZE] + bytes(TAG_SIZE), "tag"),
    "wrong key": (meas(key=OTHER_KEY), "tag"),
    "different run id": (meas(run="run-2"), "tag"),
    "tampered value byte": (_flip(meas(), 40), "tag"),
    "tampered seq byte": (_flip(meas(), 8), "tag"),
    "tampered tag byte": (_flip(meas(), -1), "tag"),
    "another agent, same key (misconfigured)": (meas(agent=3), "agent"),
    "signed for another agent with its key": (meas(agent=3, key=OTHER_KEY), "agent"),
    "truncated": (meas()[:-1], "malformed"),
    "too short for a tag": (meas()[:20], "malformed"),
    "bad magic": (b"XX" + meas()[2:], "malformed"),
    "not a measurement": (encode(Kind.U, 2, 1, NOW, 0.0, YBAR), "malformed"),
    "empty": (b"", "malformed"),
}


@pytest.mark.parametrize("name", list(ATTACKS))
def test_attacks_are_rejected_with_reason(verifier: Verifier, name: str) -> None:
    payload, reason = ATTACKS[name]
    expect(verifier, payload, reason)
    assert verifier.counts[reason] == 1
    assert verifier.rejected == 1 and verifier.accepted == 0
    assert verifier.guard.last_seq == -1  # a rejected message never advances the guard


def test_a_replay_is_rejected_and_a_reordered_measurement_taken_once(verifier: Verifier) -> None:
    """Each seq passes once: a copy is a replay, an overtaken one (seq 4 after 5: the link
    reordered) is taken, once, within the sliding window; below it, a replay."""
    from hil.net.replay import WINDOW

    first = meas(seq=5)
    expect(verifier, first, "ok")
    expect(verifier, first, "replay")
    expect(verifier, meas(seq=4), "ok")
    expect(verifier, meas(seq=4), "replay")
    expect(verifier, meas(seq=6 + WINDOW), "ok")
    expect(verifier, meas(seq=3), "replay")  # below the window
    assert verifier.counts["replay"] == 3 and verifier.counts["ok"] == 3


def test_stale_and_future_timestamps_are_rejected(verifier: Verifier, clock: FakeClock) -> None:
    expect(verifier, meas(seq=1, t_send=NOW - 600_000_000), "stale")
    expect(verifier, meas(seq=2, t_send=NOW + 600_000_000), "stale")
    expect(verifier, meas(seq=3, t_send=NOW - 400_000_000), "ok")
    clock.t += 10**9
    expect(verifier, meas(seq=4, t_send=NOW), "stale")
    assert verifier.counts["stale"] == 3


def test_held_back_message_is_stale_even_with_a_new_seq(verifier: Verifier,
                                                         clock: FakeClock) -> None:
    held = meas(seq=10)
    clock.t += 2 * 10**9
    expect(verifier, held, "stale")
    expect(verifier, meas(seq=10, t_send=clock.t), "ok")  # the stale copy did not burn seq 10


def test_unsigned_simulator_flag_does_not_bypass_verification(verifier: Verifier) -> None:
    body = encode(Kind.MEAS, 2, 1, NOW, 0.0, YBAR, flags=1)
    expect(verifier, body + bytes(TAG_SIZE), "tag")


def test_short_key_and_bad_ids_are_refused() -> None:
    with pytest.raises(ValueError, match="shorter"):
        Signer(b"short", RUN, 1)
    with pytest.raises(ValueError, match="run id"):
        Verifier(KEY, "bad/run", 1, 0.5)
    with pytest.raises(ValueError, match="agent"):
        Signer(KEY, RUN, 0)


def test_replay_guard_check_does_not_change_state() -> None:
    g = ReplayGuard(0.1, clock=lambda: NOW)
    assert g.check(0, NOW) == "ok" and g.last_seq == -1
    assert g.admit(0, NOW) == "ok" and g.last_seq == 0
    assert g.admit(0, NOW) == "replay"
    assert g.freshness_s == pytest.approx(0.1)
    with pytest.raises(ValueError):
        ReplayGuard(0.0)

