"""Replay guard: strictly increasing sequence numbers plus a freshness window on send time.

The HMAC tag proves who made a measurement, not when: an attacker on the sensor link can
record authentic messages and play them back later. Two checks close that hole:

- sequence: only a seq strictly greater than the last *accepted* one passes, so a copy of
  any earlier message (or a reordered late one) is refused. A gateway that restarts within
  a run must therefore continue its sequence, not restart it from 0;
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


class ReplayGuard:
    """Sequence and freshness state for one sender (one agent's measurement stream)."""

    __slots__ = ("_clock", "_window_ns", "last_seq")

    def __init__(self, freshness_s: float, clock: Callable[[], int] = time.time_ns,
                 last_seq: int = -1) -> None:
        if not freshness_s > 0:
            raise ValueError(f"freshness window must be positive, got {freshness_s!r} s")
        self._window_ns = int(freshness_s * 1e9)
        self._clock = clock
        self.last_seq = last_seq

    @property
    def freshness_s(self) -> float:
        return self._window_ns / 1e9

    def check(self, seq: int, t_send_ns: int) -> str:
        """``"ok"``, ``"replay"`` or ``"stale"``; does not change state (see ``accept``)."""
        if seq <= self.last_seq:
            return REPLAY
        if abs(self._clock() - t_send_ns) > self._window_ns:
            return STALE
        return OK

    def accept(self, seq: int) -> None:
        """Record that the message with ``seq`` was accepted."""
        self.last_seq = seq

    def admit(self, seq: int, t_send_ns: int) -> str:
        """``check`` and, if it passes, ``accept``: the usual one-call use."""
        reason = self.check(seq, t_send_ns)
        if reason == OK:
            self.last_seq = seq
        return reason
