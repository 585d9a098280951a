"""Replay a recording onto a Zenoh bus: the recorded bytes, at the recorded times.

What a replay puts, and when:

* the payloads exactly as the recorder stored them (its MCAP messages are the bytes that
  were on the bus), so a measurement's HMAC tag still verifies with the run's key and run
  id (the tag binds the run id of the recorded run, whatever key prefix the replay uses);
* on the bus key of each channel, ``hil/<run-id>/<topic>`` (hil.net.keyexpr.run_key, the
  inverse of what the recorder does to a key); the run id is the recorded one unless
  another is given;
* at the recorder's receive times (``log_time``), relative to the first message put,
  divided by ``speed``;
* a pack (truth and status travel as packs, hil.nodes.packer) as one pack again: the
  recorder stored each message of a pack as its own MCAP message with the pack's receive
  time, so the consecutive messages of a packed channel with one receive time are put
  together (hil.net.codec.pack), as they came; a subscriber splits them as it would the
  run's;
* each channel's messages in their recorded order (the channels are merged by receive
  time, a channel's own order is never changed).

A truncated recording (a killed run) replays what it holds. Planning (``plan``) is pure;
``replay`` does the puts with an injected clock and sleep.
"""

from __future__ import annotations

import fnmatch
import heapq
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from hil.errors import UserError
from hil.net import keyexpr as kx
from hil.net.codec import CARRIES, PACKED_KINDS, pack
from hil.recording.raw import RawChannel, RawRecording


@dataclass(frozen=True)
class Put:
    """One put of a replay: a channel's payload (``messages`` recorded messages in it) and
    the receive time it had in the run (ns)."""

    topic: str
    log_time: int
    payload: bytes
    messages: int = 1


def select(topics: Iterable[str], only: str | None) -> list[str]:
    """The channels to replay: those matching one of the comma-separated globs of ``only``
    (``agent/*/meas,agent/1/yhat``; None: every channel), that are keys of a run."""
    known = sorted(t for t in topics if _is_key(t))
    if not only:
        return known
    globs = [g.strip() for g in only.split(",") if g.strip()]
    chosen = [t for t in known if any(fnmatch.fnmatchcase(t, g) for g in globs)]
    if not chosen:
        shown = ", ".join(known[:6]) + (", ..." if len(known) > 6 else "")
        raise UserError(f"--only {only}: no recorded channel matches (the recording has "
                        f"{len(known)}: {shown})")
    return chosen


def _is_key(topic: str) -> bool:
    try:
        kx.parse_channel(topic)
    except ValueError:
        return False
    return True


def _packed(topic: str) -> bool:
    parts = kx.parse_channel(topic)
    return CARRIES.get((parts.topic, parts.leaf)) in PACKED_KINDS


def _channel_puts(topic: str, r: RawChannel) -> Iterator[Put]:
    """One channel's puts in recorded order; a packed channel's runs of messages with one
    receive time put as the one pack they came in."""
    if not _packed(topic):
        for t, d in zip(r.log, r.data, strict=True):
            yield Put(topic, t, d)
        return
    k, n = 0, len(r.data)
    while k < n:
        end = k + 1
        while end < n and r.log[end] == r.log[k]:
            end += 1
        yield Put(topic, r.log[k], pack(r.data[k:end]), end - k)
        k = end


def plan(rec: RawRecording, topics: Iterable[str]) -> list[Put]:
    """Every put of the replay of ``topics``, in receive-time order (a stable merge: each
    channel keeps its recorded order)."""
    streams = [_channel_puts(t, rec.channels[t]) for t in topics]
    return list(heapq.merge(*streams, key=lambda p: p.log_time))


def messages_per_channel(puts: Iterable[Put]) -> Counter[str]:
    """Recorded messages each channel's puts carry."""
    out: Counter[str] = Counter()
    for p in puts:
        out[p.topic] += p.messages
    return out


class Publish:
    """Put payloads on a run's keys, one declared publisher per key."""

    def __init__(self, session: object, run_id: str) -> None:
        import zenoh

        self._declare = lambda key: session.declare_publisher(  # type: ignore[attr-defined]
            key, congestion_control=zenoh.CongestionControl.BLOCK)  # late, never lost
        self.run_id = run_id
        self._pubs: dict[str, object] = {}

    def __call__(self, topic: str, payload: bytes) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            pub = self._pubs[topic] = self._declare(kx.run_key(self.run_id, topic))
        pub.put(payload)  # type: ignore[attr-defined]

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()  # type: ignore[attr-defined]
        self._pubs.clear()


def replay(puts: list[Put], put: Callable[[str, bytes], None], speed: float = 1.0,
           clock: Callable[[], int] = time.monotonic_ns,
           sleep: Callable[[float], None] = time.sleep,
           progress: Callable[[Put], None] = lambda _p: None) -> float:
    """Put each payload at its recorded receive time since the first, divided by
    ``speed`` (absolute deadlines: a late put does not delay the later ones); returns the
    seconds the replay took."""
    if not puts:
        return 0.0
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed!r}")
    first, start = puts[0].log_time, clock()
    for p in puts:
        due = start + (p.log_time - first) / speed
        wait = (due - clock()) / 1e9
        if wait > 0:
            sleep(wait)
        put(p.topic, p.payload)
        progress(p)
    return (clock() - start) / 1e9
