"""A delay line: items released to a callback at their due wall-clock time, by one thread.

``push`` (from a Zenoh callback) is one ``queue.SimpleQueue.put``: C code that takes no
Python-level lock and never waits, whatever the thread is doing. Only the thread touches
the heap of pending items, and it calls ``send`` itself, so a slow send delays later
releases but never a push (a Condition shared with the releasing thread, as the first
version had, made a callback wait whenever the thread was switched out holding it).
``send(item, lateness_ns)`` gets how late the release was against its due time (the
thread's wake-up and the GIL): the line's own measured error, which each user records
(hil.nodes.link's ``lateness``).
"""

from __future__ import annotations

import heapq
import queue
import threading
import time
from collections.abc import Callable

from hil.sched import realtime

#: The longest the thread sleeps without a due item (it re-checks the stop flag).
IDLE_S = 0.1
_STOP = object()


class DelayLine:
    """Calls ``send(item, lateness_ns)`` for each pushed item at its due time (one thread,
    in due order; items due at the same ns in push order). ``rt_priority``: the thread
    asks for SCHED_FIFO at it (as the node's pacing thread does; unprivileged, it stays
    normal): among a run's real-time threads a normal one released 150-280 ms late at p99
    on the 2-core machine, a delay line's whole error."""

    def __init__(self, send: Callable[[object, int], None], name: str = "delay-line",
                 clock: Callable[[], int] = time.time_ns,
                 rt_priority: int | None = None) -> None:
        self._send = send
        self._rt = rt_priority
        self._clock = clock
        self._inbox: queue.SimpleQueue[object] = queue.SimpleQueue()
        self.max_queued = 0
        self.realtime = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def push(self, due_ns: int, item: object) -> None:
        self._inbox.put((due_ns, item))

    def _take(self, heap: list[tuple[int, int, object]], n: int, wait_s: float) -> int | None:
        """Move what was pushed onto the heap, waiting up to ``wait_s`` for the first;
        the new count, or None when the line is closed."""
        try:
            got = self._inbox.get(timeout=wait_s) if wait_s > 0 else self._inbox.get_nowait()
            while True:
                if got is _STOP:
                    return None
                due, item = got  # type: ignore[misc]
                n += 1
                heapq.heappush(heap, (due, n, item))
                got = self._inbox.get_nowait()
        except queue.Empty:
            self.max_queued = max(self.max_queued, len(heap))
            return n

    def _loop(self) -> None:
        if self._rt is not None:
            self.realtime = realtime(self._rt) is None
        heap: list[tuple[int, int, object]] = []
        n: int | None = 0
        while n is not None:
            wait = (heap[0][0] - self._clock()) / 1e9 if heap else IDLE_S
            n = self._take(heap, n, min(wait, IDLE_S))
            now = self._clock()
            while n is not None and heap and heap[0][0] <= now:
                due, _k, item = heapq.heappop(heap)
                self._send(item, self._clock() - due)

    def close(self) -> None:
        self._inbox.put(_STOP)
        self._thread.join(1.0)
