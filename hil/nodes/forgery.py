"""The attacker's sensor-forging mode: bad measurements on ``agent/<i>/meas``, on command.

The actuator hop is the attacker's own; the sensor link is not (the gateway signs every
measurement with the agent's HMAC key, which the attacker does not hold). This mode lets a
user *demonstrate* that: it puts measurements that the controller must refuse, each kind
landing in one of the controller's status counters:

    mode      what is put                                         counted as
    forge     a fresh measurement tagged with a random key        rejected_tag
    tamper    a captured authentic one with one value bit flipped rejected_tag
    replay    a captured authentic one, unchanged                 rejected_replay
    misroute  another agent's authentic one, on this agent's key  rejected_agent

"stale" (an authentic measurement with an old send time) needs the agent's key: without
it, any old authentic message the attacker could release is refused as a replay first (the
sequence check precedes the freshness check). The e2e tests cover stale with the key.

Command (hil.nodes.commands's language, handled here): ``{"op": "forge", "agent": 2,
"mode": "tamper", "duration": 2, "rate": 20}``; ``rate`` messages/s (default 20, at most
MAX_RATE), ``duration`` s (default 1, at most MAX_DURATION_S): a job is bounded, so a
forgotten command cannot flood the bus. Reply: ``{"ok": true, "id": "f1", "forge": {...}}``.
Health ``forged`` counts what was put, per mode; a mode that has nothing captured yet
(tamper, replay, misroute before the first measurements) skips and counts ``skipped``.
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from hil.net.auth import Signer
from hil.net.codec import HEADER_SIZE, CodecError, decode

MODES = ("forge", "tamper", "replay", "misroute")
FORGE_FIELDS = {"op", "agent", "mode", "duration", "rate"}
MAX_RATE = 1000.0
MAX_DURATION_S = 60.0
#: Authentic measurements kept per agent (replay and tamper material).
KEEP = 16
#: Forged sequence numbers start here, far above any real one, so a forgery that were
#: accepted would visibly lock the real gateway out (it is not: its tag fails first).
FORGED_SEQ0 = 1 << 40
TICK_S = 0.005


class ForgeError(ValueError):
    """A forge command the attacker refuses (its message is the reply's error)."""


@dataclass
class ForgeJob:
    id: str
    agent: int
    mode: str
    rate: float
    start_ns: int
    stop_ns: int
    sent: int = 0
    skipped: int = 0
    #: replay from the messages captured when the job began (the jammer's replay: all of
    #: them sent before its window), instead of the newest captures; None until then
    material: tuple[bytes, ...] | None = None
    snapshot: bool = False

    def due(self, now_ns: int) -> int:
        """How many messages the job owes at ``now_ns`` (paced at ``rate`` from start)."""
        if now_ns < self.start_ns:
            return 0  # a job scheduled ahead (a jam window of the scenario)
        t = (min(now_ns, self.stop_ns) - self.start_ns) / 1e9
        return max(0, math.floor(t * self.rate) + 1 - self.sent - self.skipped)

    def describe(self, now_ns: int) -> dict[str, object]:
        return {"id": self.id, "agent": self.agent, "mode": self.mode, "rate": self.rate,
                "duration": (self.stop_ns - self.start_ns) / 1e9, "sent": self.sent,
                "skipped": self.skipped, "active": now_ns < self.stop_ns}


def _bounded(cmd: dict, name: str, default: float, most: float) -> float:
    v = cmd.get(name, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= most:
        raise ForgeError(f"{name} must be a number in (0, {most:g}], got {v!r}")
    return float(v)


def flip_value_bit(payload: bytes) -> bytes:
    """The payload with one bit of its first value flipped (the tag no longer matches)."""
    b = bytearray(payload)
    b[HEADER_SIZE + 3] ^= 0x10
    return bytes(b)


class Forger:
    """Captured measurements, forge jobs, and the thread that puts their messages.

    ``put(agent, payload)`` publishes on that agent's measurement key; it is called from
    the forger's own thread, never from a Zenoh callback (which must stay tiny).
    """

    def __init__(self, run_id: str, n: int, put: Callable[[int, bytes], None],
                 clock: Callable[[], int] = time.time_ns) -> None:
        self.run_id, self.n, self._put, self._clock = run_id, n, put, clock
        self.captured: list[deque[bytes]] = [deque(maxlen=KEEP) for _ in range(n)]
        self.jobs: list[ForgeJob] = []
        self.forged: dict[str, int] = dict.fromkeys(MODES, 0)
        self._seq = FORGED_SEQ0
        self._lock = threading.Lock()
        self._signers = [Signer(secrets.token_bytes(32), run_id, a) for a in range(1, n + 1)]
        self._stop = threading.Event()
        self._wake = threading.Event()  # a job was added (or the forger stops)
        self._thread: threading.Thread | None = None

    def capture(self, payload: bytes) -> None:
        """Keep an observed measurement (Zenoh callback: decode the header, append)."""
        try:
            msg = decode(payload)
        except CodecError:
            return
        if 1 <= msg.agent <= self.n and msg.seq < FORGED_SEQ0:
            self.captured[msg.agent - 1].append(payload)

    def command(self, cmd: dict, start_ns: int | None = None,
                snapshot: bool = False) -> dict[str, object]:
        """Start a job from a forge command (at ``start_ns``, default now; ``snapshot``:
        replay what was captured at its start); ForgeError if it is refused."""
        unknown = sorted(set(cmd) - FORGE_FIELDS)
        if unknown:
            raise ForgeError(f"unknown field {unknown[0]!r} in forge")
        agent = cmd.get("agent")
        if isinstance(agent, bool) or not isinstance(agent, int) or not 1 <= agent <= self.n:
            raise ForgeError(f"agent must be an integer 1..{self.n}, got {agent!r}")
        mode = cmd.get("mode", "forge")
        if mode not in MODES:
            raise ForgeError(f"unknown forge mode {mode!r}: use one of {', '.join(MODES)}")
        if mode == "misroute" and self.n < 2:
            raise ForgeError("misroute needs a second agent")
        rate = _bounded(cmd, "rate", 20.0, MAX_RATE)
        duration = _bounded(cmd, "duration", 1.0, MAX_DURATION_S)
        now = self._clock()
        start = now if start_ns is None else max(now, start_ns)
        with self._lock:
            job = ForgeJob(f"f{len(self.jobs) + 1}", agent, mode, rate, start,
                           start + round(duration * 1e9), snapshot=snapshot)
            self.jobs.append(job)
        self._wake.set()
        return {"id": job.id, "forge": job.describe(now)}

    def payload(self, job: ForgeJob) -> bytes | None:
        """The next bad measurement of ``job``; None when its material is not there yet."""
        own = self.captured[job.agent - 1]
        if job.mode == "forge":
            self._seq += 1
            values = decode(own[-1]).values if own else [0.0]
            return self._signers[job.agent - 1].sign(self._seq, self._clock(), 0.0, values)
        if job.mode == "tamper":
            return flip_value_bit(own[-1]) if own else None
        if job.mode == "replay":
            if job.snapshot:
                if job.material is None:
                    job.material = tuple(own)
                src = job.material
                return src[job.sent % len(src)] if src else None
            return own[0] if own else None
        other = self.captured[job.agent % self.n]  # misroute: the next agent's
        return other[-1] if other else None

    def step(self) -> bool:
        """Put what every active job owes now; whether any job is still active."""
        now = self._clock()
        with self._lock:
            jobs = [j for j in self.jobs if now - j.stop_ns < 1e9]  # due() is 0 after
        for job in jobs:
            for _ in range(job.due(now)):
                b = self.payload(job)
                if b is None:
                    job.skipped += 1
                    continue
                self._put(job.agent, b)
                job.sent += 1
                self.forged[job.mode] += 1
        return bool(jobs)

    def _loop(self) -> None:
        # Idle, it sleeps until a job comes: a wake-up every TICK_S for nothing took the
        # attacker's GIL 200 times a second, beside the callbacks that forward u^c.
        while not self._stop.is_set():
            if self.step():
                self._stop.wait(TICK_S)
            else:
                self._wake.wait()
                self._wake.clear()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="forger", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def health(self) -> dict[str, object]:
        now = self._clock()
        with self._lock:
            return {"forged": dict(self.forged),
                    "forge_jobs": [j.describe(now) for j in self.jobs]}
