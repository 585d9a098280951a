"""The recorder: every message of the run, byte for byte, into one MCAP file.

Subscribes to ``hil/<run>/**`` into a Zenoh FIFO channel: no Python runs per message on
arrival. The session stamps every sample on arrival, in Zenoh's receive path
(hil.net.session: the recorder alone has timestamping on, so what it receives is
unstamped), and a writer thread drains the channel in batches every few milliseconds and
writes with RecordingWriter: topic = the key after ``hil/<run>/``, ``log_time`` = that
receive stamp (ns; a sample stamped elsewhere, which a plain client with timestamps on
could send, is logged at its drain time), ``publish_time`` = the message's ``t_send``,
``sequence`` = its ``seq`` (read from the codec header only; payloads are stored as sent,
even malformed ones on a known topic, which are evidence). A pack (truth, status:
hil.nodes.packer) is split into its messages, each recorded as its own MCAP message with
its own seq and publish time, the bytes of each as encoded; a payload that is not a whole
pack is stored as it came. The writer flushes at least once
a second, so a killed recorder loses at most the last second.

Health documents (JSON, not codec messages) go to JSON channels ``node/<name>/health``
(message encoding ``json``, so Foxglove shows them); the last one of each node is also
stored as metadata ``health`` (node -> JSON) when the file is closed. With the run's health
key (hil.net.healthauth) only authentic documents go there; one whose tag is missing or
wrong goes, as it came, to ``node/<name>/health_unauthenticated``: every reader of
``node/<name>/health`` (report, clock estimate, viewers) then sees only authentic ones
without knowing of signatures, the forgeries stay evidence with their receive times, and
their count per node is that channel's length. Metadata ``health_auth`` says whether the
recorder verified (``verified``: "true"/"false") and the counts (``unauthenticated``,
JSON). The start message is metadata ``run`` (with ``t0_ns``). Other keys (control/start)
are not channels. The scenario goes in as metadata ``scenario`` and attachment
``scenario.toml``, as in hil.sim.record.write_mcap.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque

import zenoh

from hil.net import keyexpr as kx
from hil.net.codec import CARRIES, PACKED_KINDS, CodecError, peek, split
from hil.net.healthauth import UNAUTHENTICATED_LEAF, HealthVerifier
from hil.nodes.base import Node, NodeArgs, NodeError
from hil.nodes.live import live_writer
from hil.nodes.protocol import StartInfo
from hil.recording.writer import RecordingWriter
from hil.scenario.load import Scenario

#: Queue marker of the run metadata (compared by identity: no key can be this object).
RUN_META = "\0run"
FLUSH_NS = 1_000_000_000
#: Samples the FIFO channel holds; when full, Zenoh's receive path waits (nothing is lost
#: at the recorder; publishers' congestion control decides upstream).
CHANNEL_CAPACITY = 1 << 18
IDLE_S = 0.002
#: After the run's end the recorder stops once nothing has arrived for this long.
QUIET_NS = 300_000_000
#: A live run sends thousands of messages a second (every plant and controller at the tick
#: rate), so a recorder that receives nothing for this long has stalled, not idled.
STALL_NS = 500_000_000
#: Stalls said in the recorder's log (all are counted in its health).
STALLS_SAID = 5


class StallWatch:
    """Gaps in the recorder's reception during the run, so that a stall is said, not silent.

    A frozen attacker hop combined with nodes restarting has stopped the recorder's Zenoh
    receive threads for seconds at a time (README "Faults"); the publishers then drop or
    hold what the recorder should have written. Pure bookkeeping over receive times (ns):
    a gap of at least ``threshold_ns`` between two messages inside [t0, end] is a stall
    (start, length), and so is the silence from the last message to ``close``'s time.
    """

    def __init__(self, threshold_ns: int = STALL_NS) -> None:
        self.threshold_ns = threshold_ns
        self.t0_ns = 0
        self.end_ns = 0
        self.last_ns = 0
        self.stalls: list[tuple[int, int]] = []

    def start(self, t0_ns: int, end_ns: int) -> None:
        self.t0_ns, self.end_ns = t0_ns, end_ns
        self.last_ns = max(self.last_ns, t0_ns)

    def seen(self, rx_ns: int) -> tuple[int, int] | None:
        """Note a message received at ``rx_ns``; the stall it ends, if any."""
        if not self.t0_ns:
            self.last_ns = max(self.last_ns, rx_ns)
            return None
        stall = self._gap(min(rx_ns, self.end_ns))
        self.last_ns = max(self.last_ns, rx_ns)
        return stall

    def close(self, now_ns: int) -> tuple[int, int] | None:
        """The run is over (or the recorder stops at ``now_ns``): a silence up to then."""
        if not self.t0_ns:
            return None
        until = min(now_ns, self.end_ns)
        stall = self._gap(until)
        self.last_ns = max(self.last_ns, until)  # counted once, whatever arrives later
        return stall

    def ongoing_ns(self, now_ns: int) -> int:
        """How long the current silence has lasted, 0 unless it is a stall already."""
        if not self.t0_ns or now_ns > self.end_ns:
            return 0
        gap = now_ns - self.last_ns
        return gap if gap >= self.threshold_ns else 0

    def _gap(self, until_ns: int) -> tuple[int, int] | None:
        gap = until_ns - self.last_ns
        if gap < self.threshold_ns:
            return None
        stall = (self.last_ns, gap)
        self.stalls.append(stall)
        return stall

    def summary(self, now_ns: int) -> dict[str, object]:
        """Health fields: count, total seconds, first start (scenario s), ongoing stall."""
        ongoing = self.ongoing_ns(now_ns)
        doc: dict[str, object] = {
            "stalls": len(self.stalls) + (1 if ongoing else 0),
            "stalled_s": round((sum(g for _, g in self.stalls) + ongoing) / 1e9, 3)}
        starts = [s for s, _ in self.stalls] + ([self.last_ns] if ongoing else [])
        if starts:
            doc["first_stall_t"] = round((min(starts) - self.t0_ns) / 1e9, 3)
        if ongoing:
            doc["stalled_since_t"] = round((self.last_ns - self.t0_ns) / 1e9, 3)
        return doc


class RecorderNode(Node):
    kind = "recorder"
    rt_priority = 5
    linger_s = 1.0
    stamps_receive = True
    zenoh_rt_priority = 5  # its receive stamps must not wait, but below every loop node

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        if not args.out:
            raise NodeError("the recorder needs --out FILE (the run.mcap to write)")
        try:
            self.writer = RecordingWriter(args.out)
        except OSError as exc:
            raise NodeError(f"{args.out}: cannot write the recording ({exc.strerror})") from None
        if args.foxglove:  # the live view: every message also served to Foxglove (live.py)
            self.writer = live_writer(self.writer, args.foxglove, sc.n, f"hil {self.run_id}")
            print(f"{self.name}: live view on {args.foxglove}", flush=True)
        self.writer.metadata("scenario", {"name": sc.name, "path": sc.path, "toml": sc.text})
        self.writer.attachment("scenario.toml", "application/toml", sc.text.encode())
        self.prefix = f"{kx.ROOT}/{self.run_id}/"
        self.queue: deque[tuple[str, bytes, int]] = deque()
        self.health_docs: dict[str, str] = {}
        self.health_verifier = (HealthVerifier(self.health_key, self.run_id)
                                if self.health_key else None)
        self._channels: dict[str, tuple[int, bool, bool]] = {}
        self.ignored = 0
        self.max_queue = 0
        self.last_rx = 0
        self.stall = StallWatch()
        self._stall_lock = threading.Lock()  # writer thread and health thread
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._write_loop, name="writer", daemon=True)

    def declare(self) -> None:
        assert self.session is not None
        self._zid = str(self.session.zid())
        self._sub = self.session.declare_subscriber(
            kx.run_pattern(self.run_id), zenoh.handlers.FifoChannel(CHANNEL_CAPACITY))
        self._decls.append(self._sub)
        self._thread.start()

    def started(self, start: StartInfo) -> None:
        """Queue the ``run`` metadata: only the writer thread touches the writer. With
        ``--realtime`` the recorder's Zenoh threads go under SCHED_FIFO 5 (its receive
        stamps must not wait behind the loop: hil.sched.realtime_threads)."""
        with self._stall_lock:
            self.stall.start(start.t0_ns, start.end_ns)
        self.queue.append((RUN_META, start.to_json(), 0))

    def _drain(self) -> int:
        """Write everything that has arrived; returns how many messages that was."""
        q, zid, n = self.queue, self._zid, 0
        while q:  # the run metadata, queued by another thread
            self._write(*q.popleft())
        try_recv = self._sub.try_recv
        while (sample := try_recv()) is not None:
            ts = sample.timestamp
            rx = (ts.get_time_as_ntp64().as_nanos()
                  if ts is not None and str(ts.get_id()) == zid else time.time_ns())
            att = sample.attachment
            self._write(str(sample.key_expr), sample.payload.to_bytes(), rx,
                        None if att is None else att.to_bytes())
            n += 1
        return n

    def _write_loop(self) -> None:
        last_flush = time.time_ns()
        while True:
            n = self._drain()
            self.max_queue = max(self.max_queue, n)
            now = time.time_ns()
            if now - last_flush >= FLUSH_NS:
                self.writer.flush()
                last_flush = now
            if not n:
                if self._done.is_set():
                    return
                time.sleep(IDLE_S)

    def _channel(self, key: str) -> tuple[int, bool, bool]:
        """(MCAP channel id, is JSON, carries packs) of a key; (-1, False, False) for keys
        that are not recorded."""
        topic = key[len(self.prefix):] if key.startswith(self.prefix) else key
        try:
            parts = kx.parse_channel(topic)
        except ValueError:
            return -1, False, False
        if parts.topic == "node" and parts.leaf == "health":
            return self.writer.json_channel(topic), True, False
        kind = CARRIES.get((parts.topic, parts.leaf))
        if kind is None:
            return -1, False, False
        return self.writer.channel(topic, kind), False, kind in PACKED_KINDS

    def _write(self, key: str, payload: bytes, rx: int, attachment: bytes | None = None
               ) -> None:
        if key is RUN_META:
            self._run_metadata(json.loads(payload))
            return
        self.stats.msgs_in += 1
        self.last_rx = rx
        with self._stall_lock:
            stall = self.stall.seen(rx)
        if stall is not None:
            self._say_stall(stall)
        chan = self._channels.get(key)
        if chan is None:
            chan = self._channels[key] = self._channel(key)
        cid, is_json, packed = chan
        if cid < 0:
            self.ignored += 1
            return
        if packed:
            try:
                messages = split(payload)
            except CodecError:
                messages = [payload]  # stored as it came: evidence
            for m in messages:
                self._write_one(cid, m, rx)
            return
        if is_json:
            self._write_json(key, cid, payload, rx, attachment)
            return
        self._write_one(cid, payload, rx)

    def _write_json(self, key: str, cid: int, payload: bytes, rx: int,
                    attachment: bytes | None) -> None:
        seq, t_send = 0, rx
        text = payload.decode("utf-8", "replace")
        node = key.split("/")[-2]
        v = self.health_verifier
        if v is None or v.check(payload, attachment, node) == "ok":
            self.health_docs[node] = text
        else:  # kept as evidence, apart (see the module docstring)
            cid = self.writer.json_channel(f"node/{node}/{UNAUTHENTICATED_LEAF}")
        try:
            doc = json.loads(text)
            seq, t_send = int(doc.get("seq", 0)), int(doc.get("t_send_ns", rx))
        except (ValueError, TypeError, AttributeError, RecursionError, OverflowError):
            pass
        self._put(cid, payload, rx, t_send, seq)

    def _write_one(self, cid: int, payload: bytes, rx: int) -> None:
        """One codec message: seq and publish time from its header (none: 0, rx)."""
        seq, t_send = peek(payload) or (0, rx)
        self._put(cid, payload, rx, t_send, seq)

    def _put(self, cid: int, payload: bytes, rx: int, t_send: int, seq: int) -> None:
        if not 0 <= t_send < 1 << 64:  # MCAP's u64 (a forged header would kill the writer)
            t_send = rx
        self.writer.write_raw(cid, payload, rx, t_send, seq)
        self.stats.msgs_out += 1

    def _run_metadata(self, start: dict) -> None:
        meta = {"mode": "hil", "seed": self.sc.seed, "scenario_path": self.sc.path, **start,
                "nodes": ",".join(start.get("nodes", []))}
        self.writer.metadata("run", {k: str(v) for k, v in meta.items()})

    def _say_stall(self, stall: tuple[int, int], ongoing: str = "") -> None:
        """One log line per stall (the first few): when it began and how long it lasted."""
        if len(self.stall.stalls) <= STALLS_SAID:
            start, gap = stall
            print(f"{self.name}: stalled: received nothing for {gap / 1e9:.2f} s from "
                  f"t = {(start - self.stall.t0_ns) / 1e9:.2f} s{ongoing} (the run's "
                  f"messages of that time are missing from the recording)",
                  file=sys.stderr, flush=True)

    def finish(self) -> None:
        self._done.set()
        if self._thread.is_alive():
            self._thread.join(10.0)
        with self._stall_lock:
            stall = self.stall.close(time.time_ns())
        if stall is not None:
            self._say_stall(stall, " to the run's end")
        self.writer.metadata("health", dict(self.health_docs))
        self.writer.metadata("health_auth", self._health_auth())
        self.writer.close()

    def _health_auth(self) -> dict[str, str]:
        """Metadata ``health_auth``: whether documents were verified, forged ones per node."""
        v = self.health_verifier
        return {"verified": "true" if v else "false",
                "unauthenticated": json.dumps(v.forged() if v else {})}

    def busy(self) -> bool:
        return time.time_ns() - self.last_rx < QUIET_NS

    def health(self) -> dict[str, object]:
        with self._stall_lock:
            stalls = self.stall.summary(time.time_ns())
        return {"written": self.writer.count, "max_queue": self.max_queue,
                "ignored": self.ignored, **stalls}
