"""The common life of every node process: session, start protocol, pacing, health, stop.

A node is a thin loop around core objects (built by hil.scenario.assemble); this base owns
everything that is not the node's own job, identically for every kind:

1. open one Zenoh session (peer, listening on loopback so that peers link directly: a
   peer mesh was about twice as fast as routing every message through a Python router);
2. let the subclass declare its publishers (once per key) and subscribers;
3. warm up (run the core objects once on copies: the first call of a compiled kernel
   costs about 0.3 s), subscribe to ``control/start``, declare the liveliness token
   ``node/<name>/alive`` (last, so that a live token means the node is ready and every
   subscription declared), and wait for the start message that fixes t0;
4. run: paced nodes (plant, controller) call ``tick(k, t)`` at absolute deadlines
   ``t0 + (k + phase) / tick_hz``, measuring the lateness of every tick; event-driven nodes
   (gateway, attacker, recorder) work in their Zenoh callbacks until the run is over;
5. publish health about once a second and a final one, then close the session explicitly
   (a session left open with callback subscribers can hang interpreter exit).

SIGTERM and SIGINT set the stop flag; every wait is sliced (at most 0.1 s), so a node stops
within a tick or 0.1 s, publishes its final health and exits 0.

Callbacks run in Zenoh's receive thread (``Callback(indirect=False)``): no hand-over to a
second Python thread, which measured 185 -> 125 us median one-way latency. They must stay
tiny because one slow callback stalls the session: plant, controller and recorder only
append the payload to a deque that their own loop drains; the gateway and the attacker,
pure relays whose whole job is a few microseconds of work per message, do it in place.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from types import FrameType
from typing import ClassVar

import zenoh
from zenoh.handlers import Callback

from hil.errors import UserError
from hil.net import keyexpr as kx
from hil.net.acl import CredentialsError, client_security
from hil.net.healthauth import HealthKeyError, HealthSigner, key_from_env
from hil.net.keys import KeyFileError, KeyFilePermissionWarning, load_key
from hil.net.session import Security, make_config
from hil.nodes.options import NodeArgs
from hil.nodes.pacing import Pacer
from hil.nodes.packer import Packer, pack_size
from hil.nodes.protocol import StartInfo, node_name, scenario_digest
from hil.nodes.stats import NodeStats
from hil.scenario.load import Scenario
from hil.sched import realtime, realtime_threads, set_timer_slack

HEALTH_PERIOD_S = 1.0
SLICE_S = 0.1
MAX_DRAIN_S = 60.0


class NodeError(UserError):
    """A node cannot run as asked (bad arguments, missing key, no start): one line."""


def default_listen(connect: tuple[str, ...]) -> tuple[str, ...]:
    """Where a peer accepts direct links from the other peers of the run.

    Loopback when the run's endpoint is on loopback (nothing leaves the host), every
    interface otherwise (peers on other hosts must reach it). Port 0: any free port; the
    peers learn it from the router by gossip.
    """
    local = all("127.0.0.1" in ep or "localhost" in ep or "[::1]" in ep for ep in connect)
    return ("tcp/127.0.0.1:0",) if local else ("tcp/0.0.0.0:0",)


class Outlet:
    """A publisher declared once per key that counts what it sends (health ``sent``: the
    recorder's count of the key is then checked against it, so losses are visible)."""

    __slots__ = ("_pub", "_stats", "label")

    def __init__(self, pub: zenoh.Publisher, stats: NodeStats, label: str) -> None:
        self._pub, self._stats, self.label = pub, stats, label

    def put(self, payload: bytes, count: int = 1, attachment: bytes | None = None) -> None:
        """Put one payload holding ``count`` messages (a pack, hil.nodes.packer)."""
        if attachment is None:
            self._pub.put(payload)
        else:
            self._pub.put(payload, attachment=attachment)
        self._stats.sent(self.label, count)


class Node:
    """Base of every node kind; subclasses set the class constants and the hooks."""

    kind: ClassVar[str] = ""
    #: Paced nodes get ``tick`` calls; the others do their work in callbacks.
    paced: ClassVar[bool] = False
    #: Tick k is due at t0 + (k + phase) / tick_hz.
    phase: ClassVar[float] = 0.0
    #: Busy-wait this long before each deadline (see hil.nodes.pacing).
    spin_us: ClassVar[float] = 0.0
    #: SCHED_FIFO priority of the pacing thread with ``--realtime`` (plants above controllers).
    rt_priority: ClassVar[int] = 10
    #: An event-driven node keeps serving this long after the run's end (trailing messages).
    linger_s: ClassVar[float] = 0.2
    #: The session stamps what it receives (hil.net.session): the recorder's receive times.
    stamps_receive: ClassVar[bool] = False
    #: With ``--realtime``, the SCHED_FIFO priority of the node's Zenoh threads, where its
    #: receive callbacks run (hil.sched.realtime_threads): the gateway (the sensor
    #: path, 25) and the attacker (the actuator hop, 15) work in callbacks; the recorder's
    #: receive stamps (5) must not wait behind the loop. None: they stay normal.
    zenoh_rt_priority: ClassVar[int | None] = None

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        self.args = args
        self.sc = sc
        self.run_id = kx.check_run_id(args.run_id)
        if args.agent is not None and not 1 <= args.agent <= sc.n:
            raise NodeError(f"--agent {args.agent} is not an agent of {sc.name} (1..{sc.n})")
        try:
            self.name = node_name(self.kind, args.agent)
        except ValueError as exc:
            raise NodeError(str(exc)) from None
        self.agent = args.agent or 0
        self.i0 = self.agent - 1
        self.stats = NodeStats()
        self.stop = threading.Event()
        self.start: StartInfo | None = None
        self.session: zenoh.Session | None = None
        self._decls: list[object] = []
        self._packers: list[Packer] = []
        self._start_seen = threading.Event()
        self._start_payload = b""
        self._callback_errors = 0
        self._health_seq = 0
        self.rt_active = False  # the pacing thread got SCHED_FIFO
        self._cpu0 = 0.0  # process CPU time at the start message (health: CPU of the run)
        #: the first tick this process paced (0, or later for one that began after t0)
        self.first_tick: int | None = None
        self.health_key = self._health_key()
        self._health_signer = (HealthSigner(self.health_key, self.run_id)
                               if self.health_key else None)

    # ----- helpers for subclasses -------------------------------------------------------

    def key(self, leaf: str, agent: int | None = None) -> str:
        """``hil/<run>/agent/<i>/<leaf>`` of this node's agent (or of ``agent``)."""
        return kx.agent_key(self.run_id, agent or self.agent, leaf)

    def publisher(self, key: str, remote_only: bool = False) -> Outlet:
        """Declare a publisher once per key (a put on a declared publisher is cheaper);
        its messages are counted under the key's last segment (``y``, ``uc``, ...).
        ``remote_only``: not delivered to this node's own subscribers of the key."""
        assert self.session is not None
        pub = self.session.declare_publisher(
            key, allowed_destination=zenoh.Locality.REMOTE if remote_only else None)
        self._decls.append(pub)
        return Outlet(pub, self.stats, key.rsplit("/", 1)[-1])

    def packed(self, key: str, rate_hz: float) -> Packer:
        """A publisher on ``key`` (sent at about ``rate_hz``) whose messages are put a pack
        at a time, every ``record.pack_s`` (hil.nodes.packer); flushed when the node
        stops."""
        p = Packer(self.publisher(key), pack_size(self.sc.cfg.record.pack_s, rate_hz))
        self._packers.append(p)
        return p

    def subscribe(self, key: str, fn: Callable[[zenoh.Sample], None]) -> None:
        """Run ``fn(sample)`` in Zenoh's receive thread for every sample on ``key``.

        An exception in ``fn`` is counted (health ``callback_errors``) and reported once
        on stderr instead of being lost in Zenoh's thread.
        """
        assert self.session is not None

        def guarded(sample: zenoh.Sample) -> None:
            try:
                fn(sample)
            except Exception as exc:  # a bad message must not kill the receive thread
                self._callback_errors += 1
                if self._callback_errors == 1:
                    print(f"{self.name}: error in callback for {sample.key_expr}: {exc!r}",
                          file=sys.stderr, flush=True)

        self._decls.append(self.session.declare_subscriber(key, Callback(guarded,
                                                                          indirect=False)))

    def load_key(self) -> bytes:
        """This agent's HMAC key from ``--keys``; a missing or bad file is one line.

        A key file readable by group or others is used, but said once in the node's log
        as one plain line (a Python warning would print the source line with it).
        """
        if not self.args.keys:
            raise NodeError(f"{self.name} needs --keys DIR (make keys with: hil keys gen)")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", KeyFilePermissionWarning)
            try:
                key = load_key(self.args.keys, self.agent)
            except KeyFileError as exc:
                raise NodeError(str(exc)) from None
        for w in caught[:1]:
            print(f"{self.name}: warning: {w.message}", file=sys.stderr, flush=True)
        return key

    def _health_key(self) -> bytes | None:
        """The run's health key (hil.net.healthauth) from ``HIL_HEALTH_KEY_FILE``; without
        one the node's health goes out unsigned, said once in its log."""
        try:
            key, loose = key_from_env()
        except HealthKeyError as exc:
            raise NodeError(str(exc)) from None
        if key is None:
            print(f"{self.name}: health documents unsigned (no health key: "
                  "HIL_HEALTH_KEY_FILE is not set)", flush=True)
        elif loose:
            print(f"{self.name}: warning: {loose}", file=sys.stderr, flush=True)
        return key

    def scenario_time(self, now_ns: int | None = None) -> float:
        """Seconds since t0 (negative before the start)."""
        assert self.start is not None
        return ((time.time_ns() if now_ns is None else now_ns) - self.start.t0_ns) / 1e9

    # ----- hooks ------------------------------------------------------------------------

    def declare(self) -> None:
        """Declare publishers and subscribers (the session is open)."""

    def warm_up(self) -> None:
        """Run the node's core objects once on copies, before the node declares itself live.

        The core's per-tick kernels are compiled (numba, cached on disk): their first call
        loads the machine code, about 0.3 s, which on the first tick would be a 300-tick
        deadline miss. Copies, so that the run starts from the scenario's state.
        """

    def started(self, start: StartInfo) -> None:
        """The start message has arrived; t0 is ``start.t0_ns``."""

    def tick(self, k: int, t: float) -> None:
        """Paced nodes: the work of tick k, nominally at scenario time t."""
        raise NotImplementedError

    def finish(self) -> None:
        """The run is over or stopped: flush and release what the node holds."""

    def health(self) -> dict[str, object]:
        """Per-kind fields added to the health document."""
        return {}

    def busy(self) -> bool:
        """Event-driven nodes: still receiving after the run's end (keep serving)."""
        return False

    # ----- the life of a node -----------------------------------------------------------

    def health_doc(self, final: bool = False) -> dict[str, object]:
        now = time.time_ns()
        t = self.scenario_time(now) if self.start else None
        doc: dict[str, object] = {"node": self.name, "kind": self.kind, "pid": os.getpid(),
                                  "agent": self.agent or None, "seq": self._health_seq,
                                  "t_send_ns": now, "t": t, "final": final,
                                  "cpu_s": time.process_time() - self._cpu0,
                                  "realtime": self.rt_active, "first_tick": self.first_tick,
                                  **self.stats.as_dict(), **self.health()}
        self._health_seq += 1
        if self._callback_errors:
            doc["callback_errors"] = self._callback_errors
        return doc

    def _on_start(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if self._start_seen.is_set():
            if payload != self._start_payload:  # the leader's repeats are byte-identical
                self.stats.reject("start")
            return
        try:
            info = StartInfo.from_json(payload)
        except ValueError as exc:
            self.stats.reject("start")
            print(f"{self.name}: ignoring start message: {exc}", file=sys.stderr, flush=True)
            return
        self.start = info
        self._start_payload = payload
        self._start_seen.set()

    def _check_start(self, info: StartInfo) -> None:
        sc = self.sc
        if info.run_id != self.run_id:
            raise NodeError(f"start message is for run {info.run_id!r}, not {self.run_id!r}")
        if info.digest != scenario_digest(sc.text) or info.tick_hz != sc.cfg.tick_hz:
            raise NodeError(f"start message is for another scenario ({info.scenario}, "
                            f"{info.tick_hz:g} Hz, digest {info.digest}); this node has "
                            f"{sc.path} ({sc.cfg.tick_hz:g} Hz, digest "
                            f"{scenario_digest(sc.text)})")

    def _wait_start(self) -> StartInfo | None:
        deadline = time.monotonic() + self.args.start_timeout_s
        while not self._start_seen.wait(SLICE_S):
            if self.stop.is_set():
                return None
            if time.monotonic() > deadline:
                raise NodeError(f"{self.name}: no start message on "
                                f"{kx.control_start(self.run_id)} within "
                                f"{self.args.start_timeout_s:g} s")
        assert self.start is not None
        self._check_start(self.start)
        return self.start

    def _put_health(self, pub: zenoh.Publisher, final: bool = False) -> None:
        """One health document, its tag as the put's attachment when the node has the key."""
        payload = json.dumps(self.health_doc(final)).encode()
        signer = self._health_signer
        pub.put(payload, attachment=signer.tag(payload) if signer else None)

    def _health_loop(self, pub: zenoh.Publisher) -> None:
        while not self.stop.wait(HEALTH_PERIOD_S):
            self._put_health(pub)

    def _run_paced(self, start: StartInfo) -> None:
        sc = self.sc
        period = round(1e9 / sc.cfg.tick_hz)
        spin = self.spin_us if self.args.spin_us is None else self.args.spin_us
        if self.args.realtime:
            why = realtime(self.rt_priority)
            self.rt_active = why is None
            if why is None and self.args.spin_us is None:
                spin = 0.0  # woken ahead of normal threads: no need to spin
            how = (f"under SCHED_FIFO {self.rt_priority}" if why is None
                   else f"as a normal thread: {why}")
            print(f"{self.name}: pacing {how}", flush=True)
        pacer = Pacer(start.t0_ns, period, self.phase, round(spin * 1e3))
        stop = self.stop.is_set
        self.first_tick = first_tick(pacer, time.time_ns())
        for k in range(self.first_tick, sc.ticks(start.duration_s)):
            late = pacer.wait(k, stop)
            if stop():
                break
            woke = time.perf_counter_ns()
            self.tick(k, pacer.scenario_time(k))
            self.stats.tick(late, period, time.perf_counter_ns() - woke)


    def _run_events(self, start: StartInfo) -> None:
        """Serve until the run's end plus ``linger_s``, and on while ``busy()`` (at most
        MAX_DRAIN_S more): a recorder that fell behind drains its backlog first."""
        end = start.end_ns + round(self.linger_s * 1e9)
        cap = end + round(MAX_DRAIN_S * 1e9)
        while not self.stop.wait(SLICE_S):
            now = time.time_ns()
            if now >= cap or (now >= end and not self.busy()):
                break

    def _security(self) -> Security | None:
        """Credentials and/or the TLS CA of a secure run (None: a plain run)."""
        try:
            return client_security(self.args.credentials or None, self.args.tls_ca or None)
        except CredentialsError as exc:
            raise NodeError(str(exc)) from None

    def _open_session(self) -> zenoh.Session:
        """A peer with its own listener, or a client of the router; in a secure run a
        refused login or certificate is one line, not a traceback."""
        a = self.args
        peer = a.mode == "peer"
        security = self._security()
        cfg = make_config(a.mode, connect=a.connect,
                          listen=(a.listen or default_listen(a.connect)) if peer else (),
                          lowlatency=a.lowlatency, lease_s=self.sc.cfg.network.lease_s,
                          security=security, timestamps=self.stamps_receive)
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as exc:
            if security is None:
                raise
            raise NodeError(f"{self.name}: the router at {', '.join(a.connect)} refused the "
                            f"connection (credentials or TLS CA): "
                            f"{str(exc).split(' at /')[0]}") from None

    def run(self) -> int:
        """The whole life of the node process; returns its exit status."""
        set_timer_slack(1)
        _stop_on_signals(self.stop)
        self.session = self._open_session()
        health_pub = None
        try:
            self.declare()
            self.warm_up()
            self.subscribe(kx.control_start(self.run_id), self._on_start)
            health_pub = self.session.declare_publisher(
                kx.node_key(self.run_id, self.name, "health"))
            self._decls.append(health_pub)
            self._decls.append(self.session.liveliness().declare_token(
                kx.node_key(self.run_id, self.name, "alive")))
            start = self._wait_start()
            if start is None:
                return 0
            quiet_gc()
            self._cpu0 = time.process_time()
            if self.args.realtime and self.zenoh_rt_priority is not None:
                why = realtime_threads(self.zenoh_rt_priority)
                self.rt_active = why is None
                how = f"under SCHED_FIFO {self.zenoh_rt_priority}" if why is None else why
                print(f"{self.name}: Zenoh threads {how}", flush=True)
            self.started(start)
            beat = threading.Thread(target=self._health_loop, args=(health_pub,),
                                    name="health", daemon=True)
            beat.start()
            (self._run_paced if self.paced else self._run_events)(start)
            self.stop.set()
            beat.join(2.0)
            return 0
        finally:
            self.stop.set()
            try:
                for p in self._packers:  # at once: the recorder lingers only briefly
                    p.flush()
                self.finish()
                for p in self._packers:  # what callbacks added meanwhile (the attacker)
                    p.flush()
            finally:
                if health_pub is not None:
                    self._put_health(health_pub, final=True)
                self._decls.clear()
                self.session.close()


def quiet_gc() -> None:
    """Keep Python's cyclic garbage collector off the tick path.

    A node holds a few hundred thousand long-lived objects (numpy, scipy, numba, zenoh,
    the scenario) and allocates small ones every tick and message; each collection of the
    oldest generation walks all of them. Profiled at 1 kHz, collections were 30-90% of the
    CPU time of plants, controllers and the attacker. Everything alive before the run is
    moved out of the collector's sight (``gc.freeze``), and young collections happen ten
    times less often; the loops create no reference cycles, so nothing piles up.
    """
    gc.collect()
    gc.freeze()
    _, g1, g2 = gc.get_threshold()
    gc.set_threshold(7000, g1, g2)


def first_tick(pacer: Pacer, now_ns: int) -> int:
    """The first tick a node runs: 0, or for a node (re)started after t0 the first one not
    yet due, so that a restarted plant continues the run's tick index (its y sequence) and
    does not replay the ticks it missed back to back."""
    missed = now_ns - pacer.deadline(0)
    return 0 if missed <= 0 else -(-missed // pacer.period_ns)


def _stop_on_signals(stop: threading.Event) -> None:
    """SIGTERM/SIGINT end the node cleanly (final health, session closed) instead of
    killing it mid-write; a second signal still stops it (the flag is already set)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, handler)
