"""The bus fuzzer: payloads that are invalid for the node that receives them.

``codec_garbage`` yields, for a receiver of one kind from one agent with p values, random
bytes, empty and truncated messages, valid headers with the wrong kind, agent, size or
length, NaN/inf values and t_sim, unknown kinds and versions, oversized payloads, then
random corruptions of a valid message, forever. The live fuzz test (tests/e2e/
test_fuzz_live.py) puts a fixed plan of them and checks every receiver's counters;
``hil bench soak`` puts them at a steady rate for as long as it runs (``BusFuzzer``).
"""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator

import numpy as np

from hil.net import keyexpr as kx
from hil.net.codec import (
    HEADER,
    MAGIC,
    MAX_VALUES,
    NAMED,
    TAG_SIZE,
    VERSION,
    CodecError,
    Kind,
    decode,
    encode,
)

#: The keys of an agent that a node subscribes to, and the kind each carries.
#: The size of the one huge payload of an agent's garbage (when asked for).
HUGE = 1 << 20
LEAF_KIND = {"y": Kind.Y, "meas": Kind.MEAS, "u": Kind.U, "uc": Kind.UC, "yhat": Kind.YHAT}


def valid_for(leaf: str, agent: int, p: int, payload: bytes) -> bool:
    """Whether the receiver of ``agent/<agent>/<leaf>`` would take this unsigned payload."""
    try:
        m = decode(payload)
    except CodecError:
        return False
    return m.kind is LEAF_KIND[leaf] and m.agent == agent and m.values.size == p


def header(kind: int, agent: int, n: int, t_sim: float = 1.0, ver: int = VERSION,
            magic: bytes = MAGIC) -> bytes:
    return HEADER.pack(magic, 10**9, time.time_ns(), t_sim, agent, 0, kind, ver, n)


def codec_garbage(rng: random.Random, kind: Kind, agent: int, n_agents: int, p: int,
                  huge: bool) -> Iterator[bytes]:
    """Bad messages for a receiver expecting ``kind`` from ``agent`` with p values."""
    tag = bytes(rng.getrandbits(8) for _ in range(TAG_SIZE)) if kind is Kind.MEAS else b""
    vals = [rng.uniform(-10, 10) for _ in range(p)]
    good = encode(kind, agent, 10**9, time.time_ns(), 1.0, np.array(vals)) + tag
    other = rng.choice([k for k in Kind if k is not kind])
    yield b""
    yield rng.randbytes(rng.randrange(1, HEADER.size))
    yield rng.randbytes(rng.randrange(HEADER.size, 200))
    yield good[: rng.randrange(1, len(good))]  # truncated
    yield good + rng.randbytes(rng.randrange(1, 17))  # trailing bytes
    named = np.zeros(len(NAMED.get(other, ())))  # a STATUS has its named fields first
    yield encode(other, agent, 1, time.time_ns(), 1.0, np.concatenate([named, vals])) + (
        tag if other is Kind.MEAS else b"")  # wrong kind
    yield encode(kind, rng.choice([0, agent % n_agents + 1, n_agents + 1, 65535]), 1,
                 time.time_ns(), 1.0, np.array(vals)) + tag  # wrong agent
    yield encode(kind, agent, 1, time.time_ns(), 1.0, np.zeros(rng.choice([0, p + 1, 64]))) \
        + tag  # wrong size
    yield header(int(kind), agent, p + 3) + struct.pack(f"<{p}d", *vals) + tag  # wrong n
    yield encode(kind, agent, 1, time.time_ns(), 1.0,
                 np.array([rng.choice([math.nan, math.inf, -math.inf])] * p)) + tag
    yield header(int(kind), agent, p, t_sim=rng.choice([math.nan, math.inf])) \
        + struct.pack(f"<{p}d", *vals) + tag
    yield header(rng.choice([0, 9, 200, 255]), agent, p) + struct.pack(f"<{p}d", *vals)
    yield header(int(kind), agent, p, ver=rng.choice([0, VERSION - 1, 255])) \
        + struct.pack(f"<{p}d", *vals) + tag
    yield header(int(kind), agent, p,
                  magic=rng.choice([b"\0\0\0\0", b"HL\x01\x02", b"\0\x01\0\x01"])) \
        + struct.pack(f"<{p}d", *vals) + tag
    yield header(int(kind), agent, MAX_VALUES + 1) + bytes(8 * (MAX_VALUES + 1)) + tag
    yield header(int(kind), agent, MAX_VALUES) + bytes(8 * MAX_VALUES) + tag  # 32 KiB
    if huge:
        yield rng.randbytes(HUGE)
    while True:  # then random single-byte corruptions of a valid message
        b = bytearray(good)
        for _ in range(rng.randrange(1, 4)):
            b[rng.randrange(len(b))] = rng.getrandbits(8)
        yield bytes(b)




class BusFuzzer:
    """A thread that puts ``codec_garbage`` on every agent key of a run, ``rate_hz``
    payloads a second in all, round robin over the keys (``put(key, payload)``), never
    one that its receiver would take."""

    def __init__(self, put: Callable[[str, bytes], None], run_id: str, n: int, p: int,
                 rate_hz: float, seed: int = 1) -> None:
        rng = random.Random(seed)
        self._gens = [(kx.agent_key(run_id, a, leaf), leaf, a,
                       codec_garbage(rng, kind, a, n, p, huge=False))
                      for a in range(1, n + 1) for leaf, kind in LEAF_KIND.items()]
        self._put, self._p, self._period = put, p, 1.0 / rate_hz
        self.sent: Counter = Counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bus-fuzzer", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _loop(self) -> None:
        k, due = 0, time.monotonic()
        while not self._stop.is_set():
            key, leaf, agent, gen = self._gens[k % len(self._gens)]
            payload = next(gen)
            if leaf == "meas" or not valid_for(leaf, agent, self._p, payload):
                self._put(key, payload)
                self.sent[key] += 1
            k += 1
            due += self._period
            self._stop.wait(max(0.0, due - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
