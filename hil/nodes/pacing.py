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
* ``--realtime`` (``realtime``): the pacing thread runs under SCHED_FIFO and does not spin.
"""

from __future__ import annotations

import ctypes
import os
import time
from collections.abc import Callable

PR_SET_TIMERSLACK = 29


def set_timer_slack(ns: int = 1) -> bool:
    """Ask the kernel to wake this process's sleeps ``ns`` after their deadline at most.

    Linux only; elsewhere (or if refused) sleeps keep the default slack and pacing is
    merely less precise, so a failure is not an error.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def realtime(priority: int) -> str | None:
    """Put the calling thread under SCHED_FIFO at ``priority`` (1-99); None, or why not.

    A real-time thread is woken at its deadline ahead of every normal thread, so a paced
    tick keeps time on a loaded machine without spinning. Only the pacing thread is moved:
    Zenoh's threads and the receive callbacks stay normal, and the kernel's real-time
    throttling (``sched_rt_runtime_us``, 95% by default) keeps the machine usable even if a
    tick overran. Needs CAP_SYS_NICE (root) or an RLIMIT_RTPRIO of at least ``priority``
    (``ulimit -r``; ``ulimits: {rtprio: N}`` in a compose file), which lets an
    unprivileged user do it (sched(7)).
    """
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError) as exc:
        return (f"SCHED_FIFO refused ({exc.strerror or exc}); needs CAP_SYS_NICE or an "
                f"RLIMIT_RTPRIO of at least {priority} (ulimit -r)")
    return None


#: Zenoh's runtime threads, by the names they give themselves (``rx-0``, ``tx-0``, ...).
ZENOH_THREADS = ("rx-", "tx-", "net-", "acc-", "app-")


def realtime_threads(priority: int) -> str | None:
    """Put Zenoh's threads of this process under SCHED_FIFO at ``priority``; None, or why
    not. For the recorder (priority 5, below every node of the loop): its receive stamps
    are taken in Zenoh's receive threads (hil.nodes.recorder), and a normal thread waits
    behind the loop's real-time threads on a loaded machine, which made every recorded
    latency a backlog (three-host run at 250 Hz: p50 25-90 ms against the receivers' 1-3
    ms). Its Python threads (the writer) stay normal, so that the recorder's bulk work never
    delays a normal-priority node such as the attacker hop. Not for the loop's nodes: with
    all their threads real-time, ticks kept time worse (case A at 100 Hz: 1.9% of
    deadlines missed against 1.0%)."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError as exc:
        return f"cannot list the process's threads ({exc.strerror})"
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                if not f.read().startswith(ZENOH_THREADS):
                    continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (ProcessLookupError, FileNotFoundError):
            continue  # the thread ended meanwhile
        except (OSError, ValueError) as exc:
            return (f"SCHED_FIFO refused ({exc.strerror or exc}); needs CAP_SYS_NICE or an "
                    f"RLIMIT_RTPRIO of at least {priority} (ulimit -r)")
    return None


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
