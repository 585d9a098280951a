"""Absolute-deadline pacing against the wall clock shared by every node of a run.

Tick k of a node is due at ``t0 + (k + phase) * period`` (wall clock, ns): deadlines are
absolute, so lateness never accumulates (a late tick does not push the next one back; a
node that fell behind runs its overdue ticks back to back and is on time again).

How the wait is done, measured on the 2-core development VM (3000 ticks at 1 kHz):

* ``time.sleep`` alone wakes about 100 us late at the median: 50 us of that is the kernel's
  default timer slack for normal threads. ``prctl(PR_SET_TIMERSLACK, 1)`` removes it
  (median 45 us, the VM's wake-up latency);
* sleeping until ``spin`` before the deadline and busy-waiting the rest brings the median
  under 1 us. A spin costs CPU (``spin / period`` of a core per paced process), and ten
  paced processes share two cores, so plants spin a short tail (default 60 us, enough to
  cover the wake-up latency) and controllers, whose tick has a phase margin anyway, do not;
* ``--realtime`` (``hil.sched.realtime``): the pacing thread runs under SCHED_FIFO and does
  not spin.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Pacer:
    """Waits for the deadlines of one node's ticks; returns how late each wake-up was."""

    def __init__(self, t0_ns: int, period_ns: int, phase: float = 0.0, spin_ns: int = 0,
                 clock: Callable[[], int] = time.time_ns) -> None:
        self.t0_ns = t0_ns
        self.period_ns = period_ns
        self.offset_ns = round(phase * period_ns)
        self.spin_ns = spin_ns
        self._clock = clock

    def deadline(self, k: int) -> int:
        """Wall-clock ns at which tick k is due."""
        return self.t0_ns + self.offset_ns + k * self.period_ns

    def scenario_time(self, k: int) -> float:
        """Nominal scenario time of tick k, s since t0 (what the tick's messages carry)."""
        return (self.offset_ns + k * self.period_ns) / 1e9

    def wait(self, k: int, stop: Callable[[], bool] = lambda: False) -> int:
        """Sleep (then spin) until tick k is due; returns the lateness in ns (>= 0).

        Long waits are cut into slices of at most 0.1 s so that ``stop`` (a signal) is
        noticed while waiting for a distant first tick; then it returns at once (0).
        """
        due = self.deadline(k)
        clock = self._clock
        while True:
            left = due - clock() - self.spin_ns
            if left <= 0:
                break
            if stop():
                return 0
            time.sleep(min(left, 100_000_000) / 1e9)
        while clock() < due:
            pass
        return clock() - due
