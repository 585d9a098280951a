"""The replay's plan and pacing without a bus: packs, order, channel choice, timing."""

from __future__ import annotations

import pytest

from hil.errors import UserError
from hil.net.codec import STATUS_FIELDS, Kind, encode, split
from hil.recording.raw import RawChannel, RawRecording
from hil.recording.replay import Put, messages_per_channel, plan, replay, select


def _channel(kind: Kind, agent: int, times: list[int]) -> RawChannel:
    r = RawChannel("hil")
    for k, t in enumerate(times):
        r.add(t, t, k, encode(kind, agent, k, t, k * 0.01, [float(k)] * (len(STATUS_FIELDS) + 1)
                              if kind is Kind.STATUS else [float(k)]))
    return r


def _recording() -> RawRecording:
    return RawRecording("x.mcap", {
        "agent/1/u": _channel(Kind.U, 1, [10, 20, 30]),
        # a pack of three (one receive time), then one of two; and one put out of time
        # order, which must keep its place in its channel
        "agent/1/status": _channel(Kind.STATUS, 1, [15, 15, 15, 40, 40]),
        "agent/2/y": _channel(Kind.Y, 2, [5, 25, 22]),
    }, {}, {}, False)


def test_plan_merges_by_receive_time_keeping_each_channels_order_and_its_packs() -> None:
    rec = _recording()
    puts = plan(rec, select(rec.channels, None))
    assert [(p.topic, p.log_time, p.messages) for p in puts] == [
        ("agent/2/y", 5, 1), ("agent/1/u", 10, 1), ("agent/1/status", 15, 3),
        ("agent/1/u", 20, 1), ("agent/2/y", 25, 1), ("agent/2/y", 22, 1),
        ("agent/1/u", 30, 1), ("agent/1/status", 40, 2)]
    status = [m for p in puts if p.topic == "agent/1/status" for m in split(p.payload)]
    assert status == rec.channels["agent/1/status"].data  # the recorded bytes, in order
    assert messages_per_channel(puts) == {"agent/1/u": 3, "agent/1/status": 5, "agent/2/y": 3}


def test_only_selects_channels_by_glob_and_refuses_a_choice_of_none() -> None:
    rec = _recording()
    assert select(rec.channels, "agent/*/u, agent/2/*") == ["agent/1/u", "agent/2/y"]
    with pytest.raises(UserError, match="no recorded channel matches"):
        select(rec.channels, "truth/*/x")


def test_replay_puts_at_the_recorded_times_scaled_by_speed() -> None:
    now = [1_000]
    sent: list[tuple[int, str]] = []

    def sleep(s: float) -> None:
        now[0] += round(s * 1e9)

    puts = [Put("agent/1/u", t, b"") for t in (100, 100, 2_000_100, 4_000_100)]
    took = replay(puts, lambda topic, _b: sent.append((now[0], topic)), speed=2.0,
                  clock=lambda: now[0], sleep=sleep)
    assert [t for t, _ in sent] == [1_000, 1_000, 1_001_000, 2_001_000]
    assert took == pytest.approx(2e-3)
    with pytest.raises(ValueError, match="speed"):
        replay(puts, lambda *_: None, speed=0.0)
