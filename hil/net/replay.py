"""Replay guard: each sequence number accepted once, plus a freshness window on send time.

The HMAC tag proves who made a measurement, not when: an attacker on the sensor link can
record authentic messages and play them back later. Two checks close that hole:

- sequence: a seq passes once. Above the highest accepted one, always; below it, only
  within the last ``WINDOW`` numbers and if not accepted before (the sliding window of
  IPsec's anti-replay, RFC 4303 3.4.3): a measurement overtaken by a later one (jitter,
  reordering: the sensor link is the attacker's to delay) is not lost, since the
  controller puts it back at its own tick (hil.core.history), and a copy of any message
  is still refused. A gateway that restarts within a run must therefore continue its
  sequence, not restart it from 0;
- freshness: ``|now - t_send| <= window``, so a message held back and released later (seq
  still in the future, e.g. after losses) is refused too. This needs sender and receiver
  clocks to agree to well within the window (one host, or NTP/PTP between hosts).

Only accepted messages advance the guard: a rejected one must not let an attacker move the
sequence forward and lock out the real sender.
"""

from __future__ import annotations

import time
from collections.abc import Callable

OK = "ok"
REPLAY = "replay"
STALE = "stale"


#: How far below the highest accepted seq a reordered one is still taken (sequence numbers
#: of one gateway: far more than a freshness window's events at any tick run here).
WINDOW = 4096


class ReplayGuard:
    """Sequence and freshness state for one sender (one agent's measurement stream)."""

    __slots__ = ("_clock", "_seen", "_window_ns", "last_seq")

    def __init__(self, freshness_s: float, clock: Callable[[], int] = time.time_ns,
                 last_seq: int = -1) -> None:
        if not freshness_s > 0:
            raise ValueError(f"freshness window must be positive, got {freshness_s!r} s")
        self._window_ns = int(freshness_s * 1e9)
        self._clock = clock
        self.last_seq = last_seq
        #: the seqs accepted within WINDOW below last_seq (last_seq itself included)
        self._seen: set[int] = set()

    @property
    def freshness_s(self) -> float:
        return self._window_ns / 1e9

    def check(self, seq: int, t_send_ns: int) -> str:
        """``"ok"``, ``"replay"`` or ``"stale"``; does not change state (see ``accept``)."""
        if seq <= self.last_seq and (seq <= self.last_seq - WINDOW or seq in self._seen
                                     or not self._seen):
            return REPLAY
        if abs(self._clock() - t_send_ns) > self._window_ns:
            return STALE
        return OK

    def accept(self, seq: int) -> None:
        """Record that the message with ``seq`` was accepted."""
        self._seen.add(seq)
        if seq > self.last_seq:
            self.last_seq = seq
            if len(self._seen) > 2 * WINDOW:
                floor = seq - WINDOW
                self._seen = {s for s in self._seen if s > floor}

    def admit(self, seq: int, t_send_ns: int) -> str:
        """``check`` and, if it passes, ``accept``: the usual one-call use."""
        reason = self.check(seq, t_send_ns)
        if reason == OK:
            self.accept(seq)
        return reason
