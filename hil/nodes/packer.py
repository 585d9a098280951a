"""Messages only the recorder reads, put a pack at a time (hil.net.codec.pack).

Truth (x, u^a) and status exist to be recorded. Put one by one, they were four of the
seven messages per agent and tick, and on a small machine each put and each receive costs
a thread wake-up of tens of microseconds (README, "Timing on a small machine"). Packed
every ``record.pack_s`` they cost one put and one receive per pack; the recorder stores
every message of a pack as its own MCAP message with its own seq and send time, so the
recording is the same, each sample reaching it up to ``pack_s`` later. A node flushes its
packs when it stops; a killed node loses the pack it was filling.
"""

from __future__ import annotations

import threading
from typing import Protocol

from hil.net.codec import pack


class Putter(Protocol):
    def put(self, payload: bytes, count: int = 1) -> object: ...


def pack_size(pack_s: float, rate_hz: float) -> int:
    """Messages per pack for a key sent at ``rate_hz``: at least one."""
    return max(1, round(pack_s * rate_hz))


class Packer:
    """Collects encoded messages for one key and puts them as one payload every ``size``.

    Thread-safe: the attacker adds from Zenoh callbacks while its health thread may flush.
    """

    def __init__(self, pub: Putter, size: int) -> None:
        self.pub = pub
        self.size = max(1, int(size))
        self._buf: list[bytes] = []
        self._lock = threading.Lock()
        self.puts = 0

    def add(self, message: bytes) -> None:
        with self._lock:
            self._buf.append(message)
            if len(self._buf) >= self.size:
                self._put()

    def flush(self) -> None:
        """Put what is held (when the node stops)."""
        with self._lock:
            if self._buf:
                self._put()

    def _put(self) -> None:
        # under the lock: packs go out in the order their messages came
        payload, n, self._buf = pack(self._buf), len(self._buf), []
        self.pub.put(payload, n)
        self.puts += 1
