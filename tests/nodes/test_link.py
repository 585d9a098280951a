"""The delay line (never blocks the caller) and the receiving end of an impaired link."""

from __future__ import annotations

import threading
import time

from hil.net.impair import LinkSpec
from hil.net.jam import JamWindow
from hil.nodes.delayline import DelayLine
from hil.nodes.link import ImpairedLink

MS = 1_000_000
SLOW_SEND_S = 0.05


def test_push_never_waits_for_a_release() -> None:
    """Each send sleeps 50 ms; a push that waited for one would take >= 50 ms. Pushes take
    the lock only while the thread pops (microseconds), so the slowest of 200 pushes
    stays below a tenth of a send."""
    got: list[tuple[object, int]] = []

    def slow(item: object, late: int) -> None:
        got.append((item, late))
        time.sleep(SLOW_SEND_S)

    line = DelayLine(slow)
    try:
        worst = 0
        now = time.time_ns()
        for k in range(200):
            t = time.perf_counter_ns()
            line.push(now + k * 100_000, k)  # due every 0.1 ms: the sends fall behind
            worst = max(worst, time.perf_counter_ns() - t)
            time.sleep(0.001)
        assert worst < SLOW_SEND_S * 1e9 / 10
        assert len(got) < 200  # the sends really were still going on
    finally:
        line.close()
    assert [i for i, _ in got] == list(range(len(got)))  # in due order


def test_release_at_due_time() -> None:
    done = threading.Event()
    got: list[tuple[int, int]] = []
    line = DelayLine(lambda item, late: (got.append((item, late)), done.set()))
    try:
        due = time.time_ns() + 30 * MS
        line.push(due, 1)
        assert done.wait(2.0)
        assert time.time_ns() >= due and got[0][0] == 1 and 0 <= got[0][1] < 20 * MS
    finally:
        line.close()


def test_impaired_link_delays_and_jams() -> None:
    """20 ms of latency: every message delivered 20 ms (+ the line's lateness) after its
    arrival; a drop window loses what arrives in it."""
    out: list[tuple[int, int]] = []
    link = ImpairedLink("sensor/1", LinkSpec(latency_ns=20 * MS), 0,
                        lambda item, rx: out.append((item, rx)),
                        sent_ns=lambda p: 0)
    t0 = time.time_ns()
    link.t0_ns = t0
    link.jam((JamWindow("j1", 1, "drop", 0.1, 0.2),))
    try:
        sent = []
        while (now := time.time_ns()) < t0 + 300 * MS:
            link.arrive(now, now, 8)  # the item is its own arrival time
            sent.append(now)
            time.sleep(0.01)
        time.sleep(0.1)
    finally:
        link.close()
    h = link.health()
    jammed = sum(0.1 <= (s - t0) / 1e9 < 0.2 for s in sent)
    assert h["jammed"]["dropped"] == jammed and len(out) == len(sent) - jammed
    assert all(rx - arrival >= 20 * MS for arrival, rx in out)
    assert 20_000 <= h["delay"]["p50_us"] < 20_000 * 1.05
    assert h["callback"]["max_us"] < SLOW_SEND_S * 1e6 / 10
