"""The recording suite: messages/s into MCAP, hil.recording.RecordingWriter against mcap's own
Writer in the same run, on the message mix of a paper-sized run.

The mix is what a 5-agent run records per tick: y, yhat, u, uc, status and the two ground
truth channels of every agent, and a measurement on one tick in ten (codec payloads of the
right sizes). Both writers write the same messages to a file on the same disk with the same
chunk size and compression (zstd), flush at the recorder's cadence (once per second of a
1 kHz run, so a killed recorder loses at most a second) and finish the file (summary and
index), all inside the timed region: that is the rate a recorder sustains. The baseline has
its channels registered up front and calls ``add_message`` directly; ours goes through
``write`` (topic lookup, channel registered on first use) and ``write_raw`` (channel id).
If the recorder node exists (hil/nodes/recorder.py, being built alongside) its whole
receive-to-disk path is timed too: its Zenoh callback, its queue and its writer thread.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from mcap.writer import CompressionType, Writer

from hil.bench.common import Row, Target, interleaved, no_gc
from hil.net import keyexpr as kx
from hil.net.codec import FLAG_UNSIGNED, STATUS_FIELDS, TAG_SIZE, Kind, encode
from hil.recording.writer import RecordingWriter, channel_schema

SUITE = "record"
AGENTS = 5
TICK_HZ = 1000
RATE_TARGET = Target("ours", ">=", 50_000.0, "issue 7: recorder >= 50k messages/s")
Message = tuple[str, Kind, bytes, int, int]  # topic, kind, payload, time ns, sequence


def message_mix(count: int) -> list[Message]:
    """``count`` messages of a 5-agent run in tick order (see the module docstring)."""
    rng = np.random.default_rng(0)
    shapes = [("y", Kind.Y, 1), ("yhat", Kind.YHAT, 1), ("u", Kind.U, 1), ("uc", Kind.UC, 1),
              ("status", Kind.STATUS, len(STATUS_FIELDS) + 1)]
    out: list[Message] = []
    tick = 0
    while len(out) < count:
        ns = tick * 1_000_000
        for a in range(1, AGENTS + 1):
            chans = [(kx.agent_channel(a, leaf), kind, n) for leaf, kind, n in shapes]
            chans += [(kx.truth_channel(a, "x"), Kind.TRUTH_X, 3),
                      (kx.truth_channel(a, "ua"), Kind.TRUTH_UA, 1)]
            if tick % 10 == a % 10:
                chans.append((kx.agent_channel(a, "meas"), Kind.MEAS, 1))
            for topic, kind, n in chans:
                flags, tag = (FLAG_UNSIGNED, bytes(TAG_SIZE)) if kind is Kind.MEAS else (0, b"")
                payload = encode(kind, a, tick, ns, tick / TICK_HZ, rng.normal(size=n), flags,
                                 tag)
                out.append((topic, kind, payload, ns, tick))
        tick += 1
    return out[:count]


def _flush_every() -> int:
    """Messages per second of a 1 kHz run of the mix (the recorder flushes once a second)."""
    return AGENTS * 7 * TICK_HZ


def _timed_file(write_all: Callable[[str], None], directory: str) -> float:
    """Seconds to write one file with ``write_all(path)``; the file is removed afterwards."""
    path = os.path.join(directory, "bench.mcap")
    t0 = time.perf_counter()
    write_all(path)
    dt = time.perf_counter() - t0
    os.remove(path)
    return dt


def _cases(msgs: list[Message], directory: str) -> dict[str, Callable[[int], float]]:
    every = _flush_every()

    def ours(path: str) -> None:
        with RecordingWriter(path) as w:
            for i, (topic, kind, payload, ns, seq) in enumerate(msgs):
                w.write(topic, kind, payload, ns, ns, seq)
                if i % every == every - 1:
                    w.flush()

    def ours_raw(path: str) -> None:
        with RecordingWriter(path) as w:
            ids = [w.channel(topic, kind) for topic, kind, *_ in msgs]
            for i, ((_, _, payload, ns, seq), cid) in enumerate(zip(msgs, ids, strict=True)):
                w.write_raw(cid, payload, ns, ns, seq)
                if i % every == every - 1:
                    w.flush()

    def raw(path: str) -> None:
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
            w.start(profile="hil", library="bench")
            schemas = {k: w.register_schema(*channel_schema(k)[:3]) for k in Kind}
            chans: dict[str, int] = {}
            for topic, kind, *_ in msgs:
                if topic not in chans:
                    chans[topic] = w.register_channel(topic, channel_schema(kind)[3],
                                                      schemas[kind])
            for i, (topic, _, payload, ns, seq) in enumerate(msgs):
                w.add_message(chans[topic], ns, payload, ns, seq)
                if i % every == every - 1:
                    w.flush()
            w.finish()

    # ``n`` is the batch size of interleaved(); one batch is one file of len(msgs) messages.
    return {name: (lambda n, f=f: sum(_timed_file(f, directory) for _ in range(n)))
            for name, f in (("ours", ours), ("ours_raw", ours_raw), ("raw", raw))}


class _StubSubscriber:
    """Stands in for a subscriber declared with a FIFO channel handler: ``push`` is what
    Zenoh's receive thread does, ``try_recv`` what the recorder's writer thread calls."""

    def __init__(self) -> None:
        self._fifo: deque[object] = deque()
        self.push = self._fifo.append

    def try_recv(self) -> object | None:
        try:
            return self._fifo.popleft()
        except IndexError:
            return None

    def undeclare(self) -> None:
        pass


class _StubSession:
    """Stands in for the Zenoh session: keeps the subscribers the node declares, so the
    benchmark can feed them samples as Zenoh's receive thread would."""

    def __init__(self) -> None:
        self.subscribers: dict[str, _StubSubscriber] = {}

    def zid(self) -> str:
        return "bench"

    def declare_subscriber(self, key: str, handler: object) -> _StubSubscriber:
        self.subscribers[key] = sub = _StubSubscriber()
        return sub

    def declare_publisher(self, key: str) -> object:
        return self

    def undeclare(self) -> None:
        pass


class _Sample:
    """What the recorder reads of a zenoh.Sample: ``key_expr``, ``timestamp`` (none here:
    the recorder then stamps with its own clock), ``attachment`` (none: no health tag) and
    ``payload.to_bytes()`` (the sample is its own payload object)."""

    __slots__ = ("_bytes", "attachment", "key_expr", "payload", "timestamp")

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = self
        self.timestamp = None
        self.attachment = None
        self._bytes = payload

    def to_bytes(self) -> bytes:
        return self._bytes


def _recorder_rate(msgs: list[Message], directory: str) -> tuple[float, int]:
    """Messages/s through the recorder node's own path, and how many it failed to write.

    The node (hil.nodes.recorder.RecorderNode) declares its subscription on a stub session;
    its FIFO is then fed every message back to back from this thread while the node's
    writer thread drains it, and the clock stops when ``finish`` returns (queue
    drained, file closed): the same work as in a run, without the network.
    """
    from hil.bench.sim import scenario_dir
    from hil.nodes.base import NodeArgs
    from hil.nodes.recorder import RecorderNode
    from hil.scenario import load_scenario

    sc = load_scenario(scenario_dir() / "paper_case_a.toml")
    run_id = "bench"
    node = RecorderNode(NodeArgs("recorder", sc.path, run_id,
                                 out=os.path.join(directory, "recorder.mcap")), sc)
    node.session = _StubSession()  # type: ignore[assignment]
    samples = [_Sample(f"hil/{run_id}/{topic}", payload) for topic, _, payload, _, _ in msgs]
    with no_gc():
        t0 = time.perf_counter()
        node.declare()
        (sub,) = node.session.subscribers.values()  # type: ignore[attr-defined]
        push = sub.push
        for sample in samples:
            push(sample)
        node.finish()
        dt = time.perf_counter() - t0
    written = int(node.health().get("written", 0))  # type: ignore[call-overload]
    os.remove(os.path.join(directory, "recorder.mcap"))
    return len(msgs) / dt, len(msgs) - written


def _recorder_rows(msgs: list[Message], directory: str, rounds: int,
                   raw_rate: float) -> list[Row]:
    """The recorder node's write path (its callback and writer thread, no network)."""
    results = sorted((_recorder_rate(msgs, directory) for _ in range(rounds)),
                     key=lambda r: r[0])
    rate, lost = results[len(results) // 2]
    return [Row(SUITE, "recorder node (FIFO + writer thread)", "msg/s", rate, raw_rate,
                "raw mcap Writer.add_message", "higher", RATE_TARGET,
                f"median of {rounds}; FIFO fed back to back while its writer thread drains; "
                f"{lost} not written")]


def run(quick: bool) -> list[Row]:
    count, rounds = (20_000, 3) if quick else (200_000, 7)
    msgs = message_mix(count)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as d:
        r = interleaved(_cases(msgs, d), 1, rounds, 5.0 if quick else 30.0)
        raw_rate = 1.0 / r["raw"] * count
        note = f"{count} messages, {AGENTS}-agent mix, zstd, flush every {_flush_every()}"
        rows.append(Row(SUITE, "RecordingWriter.write (by topic)", "msg/s",
                        count / r["ours"], raw_rate, "raw mcap Writer.add_message", "higher",
                        RATE_TARGET, note))
        rows.append(Row(SUITE, "RecordingWriter.write_raw (by channel id)", "msg/s",
                        count / r["ours_raw"], raw_rate, "raw mcap Writer.add_message",
                        "higher", RATE_TARGET, note))
        rows += _recorder_rows(msgs, d, rounds, raw_rate)
    return rows
