"""Real-time scheduling of this process's threads on Linux: timer slack, SCHED_FIFO for the
calling thread, and for Zenoh's runtime threads. Used by the paced nodes (hil.nodes.pacing),
the other nodes' Zenoh threads and the router process (hil.net.router); below every layer
that starts a process, so that none of them imports another's.
"""

from __future__ import annotations

import ctypes
import os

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
