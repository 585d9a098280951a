"""The bus suite: hop latency and messages/s between two OS processes over Zenoh on loopback.

This process and one peer subprocess (hil.bench.bus_peer, started here, stopped by its pid)
exchange messages in three variants side by side, each on its own keys:

* ``ours``: our code path on both ends: the sender signs a MEAS (codec + HMAC,
  hil.net.auth.Signer), the receiver verifies, decodes and replay-checks it (Verifier) in the
  subscriber callback, and the session is configured by hil.net.session.make_config (peer to
  peer, lowlatency transport);
* ``raw, hil config``: the same sessions, raw bytes of the same size, no codec, no HMAC;
* ``raw, Zenoh defaults``: a stock zenoh.Config (QoS on, no lowlatency), raw bytes; multicast
  scouting is turned off only so that the benchmark never finds other Zenoh sessions on the
  machine (the endpoints are given explicitly).

Latency is measured as a ping-pong at about 1 kHz (one ping per millisecond, the rate of a
run): the peer echoes each ping through the same code path (ours: verify, decode, re-sign),
and the hop latency is half the round trip, timed on this process's monotonic clock from
before the sender's encode to after the receiver's decode, inside the Zenoh callback (so the
thread hand-off to the main thread is not counted). Variants alternate in short rounds so
they see the same machine load. Throughput is a one-way burst, sender as fast as it can,
with ``CongestionControl.BLOCK`` (no message dropped), rate counted where it is received.
"""

from __future__ import annotations

import json
import os
import queue
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

import numpy as np
import zenoh

from hil.bench.common import Row, Target, no_gc, percentile
from hil.net import keyexpr as kx
from hil.net.auth import Signer, Verifier
from hil.net.codec import HEADER_SIZE, TAG_SIZE
from hil.net.session import free_port, make_config, tcp_endpoint

SUITE = "bus"
#: variant -> (session config, code path)
VARIANTS = {"ours": ("hil", "ours"), "raw-hilcfg": ("hil", "raw"),
            "raw-default": ("default", "raw")}
P = 1  # values per measurement (the paper's agents have one output)
PAYLOAD_SIZE = HEADER_SIZE + 8 * P + TAG_SIZE
FRESHNESS_S = 60.0
HOP_TARGET = Target("ratio", "<=", 1.2, "issue 3/7: our hop within 1.2x of raw Zenoh")


def agent_keys(agent: int) -> bytes:
    """A fixed 32-byte HMAC key per agent (benchmark only; real keys come from keys/)."""
    return bytes([agent]) * 32


@dataclass(frozen=True)
class Keys:
    """The key expressions of one variant: ping, pong, burst, burst-done, burst stats."""

    ping: str
    pong: str
    burst: str
    done: str
    stats: str


def variant_keys(run_id: str, variant: str) -> Keys:
    """Ours uses the run's measurement keys (agent 1 ping, 2 pong, 3 burst), raw its own."""
    base = f"bench/{run_id}/{variant}"
    if VARIANTS[variant][1] == "ours":
        ping, pong, burst = (kx.agent_key(run_id, a, "meas") for a in (1, 2, 3))
    else:
        ping, pong, burst = f"{base}/ping", f"{base}/pong", f"{base}/burst"
    return Keys(ping, pong, burst, f"{base}/done", f"{base}/stats")


def session_config(kind: str, listen: list[str] | None = None,
                   connect: list[str] | None = None) -> zenoh.Config:
    """Our config (hil.net.session) or Zenoh's defaults with explicit endpoints only."""
    if kind == "hil":
        return make_config("peer", listen=listen or [], connect=connect or [])
    cfg = zenoh.Config()
    for path, value in (("mode", "peer"), ("listen/endpoints", listen or []),
                        ("connect/endpoints", connect or []),
                        ("scouting/multicast/enabled", False)):
        cfg.insert_json5(path, json.dumps(value))
    return cfg


class Peer:
    """The echo subprocess, stopped by its pid however the benchmark ends.

    Its stdin stays open as a lifeline: if this process dies, the peer reads EOF and exits,
    so no peer outlives a crashed benchmark either.
    """

    def __init__(self, run_id: str, endpoints: dict[str, str], timeout_s: float = 20.0) -> None:
        args = [sys.executable, "-m", "hil.bench.bus_peer", "--run", run_id,
                "--hil", endpoints["hil"], "--default", endpoints["default"]]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        try:
            self._wait_ready(timeout_s)
        except BaseException:
            self.stop()
            raise

    def _wait_ready(self, timeout_s: float) -> None:
        assert self.proc.stdout is not None
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.1)
            if ready:
                line = self.proc.stdout.readline()
                if line.strip() == "ready":
                    return
                if not line:  # EOF: the peer died during start-up
                    break
        err = self.proc.stderr.read() if self.proc.poll() is not None and self.proc.stderr else ""
        raise RuntimeError(f"bench peer (pid {self.proc.pid}) did not start: {err.strip()[-500:]}")

    def stop(self) -> int | None:
        """SIGTERM the peer by pid, SIGKILL after 5 s; returns its exit status."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5.0)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()
        return self.proc.returncode


class Endpoint:
    """This process's side of one variant: publishers, callbacks, and what arrived."""

    def __init__(self, session: zenoh.Session, run_id: str, variant: str) -> None:
        self.variant, self.run_id = variant, run_id
        self.ours = VARIANTS[variant][1] == "ours"
        self.keys = variant_keys(run_id, variant)
        self.arrivals: queue.SimpleQueue[int] = queue.SimpleQueue()
        self.stats: queue.SimpleQueue[dict] = queue.SimpleQueue()
        self.ping = session.declare_publisher(self.keys.ping)
        self.burst = session.declare_publisher(self.keys.burst,
                                               congestion_control=zenoh.CongestionControl.BLOCK)
        self.done = session.declare_publisher(self.keys.done)
        self.signer = Signer(agent_keys(1), run_id, 1)
        self.burst_signer = Signer(agent_keys(3), run_id, 3)
        self.verifier = Verifier(agent_keys(2), run_id, 2, FRESHNESS_S)
        self.seq = 0
        self.raw = bytes(PAYLOAD_SIZE)
        self.ybar = np.zeros(P)
        self.subs = [session.declare_subscriber(self.keys.pong, self._on_pong),
                     session.declare_subscriber(
                         self.keys.stats, lambda s: self.stats.put(json.loads(
                             s.payload.to_bytes())))]

    def _on_pong(self, sample: zenoh.Sample) -> None:
        if self.ours:
            msg, _ = self.verifier.check(sample.payload.to_bytes())
            if msg is None:
                return  # counted by the verifier; a lost pong shows up as a timeout
        else:
            sample.payload.to_bytes()
        self.arrivals.put(time.perf_counter_ns())

    def send_ping(self) -> int:
        """Publish one ping through the variant's path; returns its start time (ns)."""
        t0 = time.perf_counter_ns()
        self.seq += 1
        if self.ours:
            self.ping.put(self.signer.sign(self.seq, time.time_ns(), 0.0, self.ybar))
        else:
            self.ping.put(self.raw)
        return t0

    def round_trip(self, timeout_s: float = 0.5) -> float | None:
        """One ping-pong; the round trip in seconds, or None if the pong never came."""
        t0 = self.send_ping()
        try:
            return (self.arrivals.get(timeout=timeout_s) - t0) / 1e9
        except queue.Empty:
            return None

    def send_burst(self, count: int) -> float:
        """``count`` messages back to back; returns the sender's seconds."""
        t0 = time.perf_counter()
        if self.ours:
            now = time.time_ns()
            for s in range(self.seq + 1, self.seq + 1 + count):
                self.burst.put(self.burst_signer.sign(s, now, 0.0, self.ybar))
            self.seq += count
        else:
            for _ in range(count):
                self.burst.put(self.raw)
        return time.perf_counter() - t0

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        for p in (self.ping, self.burst, self.done):
            p.undeclare()


def _wait_matched(ep: Endpoint, timeout_s: float = 10.0) -> None:
    """Until a ping is echoed back (routes declared both ways), or a RuntimeError."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if ep.ping.matching_status.matching and ep.round_trip(0.2) is not None:
            return
        time.sleep(0.01)
    raise RuntimeError(f"bench peer never echoed the {ep.variant} ping")


@contextmanager
def _sessions() -> Iterator[tuple[str, dict[str, Endpoint], Peer]]:
    """Both local sessions (listening), the peer (connected), one Endpoint per variant."""
    run_id = f"bench{os.getpid()}"
    endpoints = {k: tcp_endpoint("127.0.0.1", free_port()) for k in ("hil", "default")}
    with ExitStack() as stack:
        sessions = {}
        for kind, ep in endpoints.items():
            s = zenoh.open(session_config(kind, listen=[ep]))
            stack.callback(s.close)
            sessions[kind] = s
        eps = {v: Endpoint(sessions[cfg], run_id, v) for v, (cfg, _) in VARIANTS.items()}
        for ep in eps.values():
            stack.callback(ep.close)
        peer = Peer(run_id, endpoints)
        stack.callback(peer.stop)
        for ep in eps.values():
            _wait_matched(ep)
        yield run_id, eps, peer


def _latencies(eps: dict[str, Endpoint], rounds: int, per_round: int,
               period_s: float = 1e-3) -> dict[str, tuple[list[float], int]]:
    """Interleaved paced ping-pongs: per variant (sorted hop latencies in s, pongs lost)."""
    hops: dict[str, list[float]] = {v: [] for v in eps}
    lost = dict.fromkeys(eps, 0)
    with no_gc():
        for _ in range(rounds):
            for v, ep in eps.items():
                nxt = time.perf_counter()
                for _ in range(per_round):
                    rtt = ep.round_trip()
                    if rtt is None:
                        lost[v] += 1
                    else:
                        hops[v].append(rtt / 2)
                    nxt += period_s
                    wait = nxt - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
    return {v: (sorted(h), lost[v]) for v, h in hops.items()}


def _throughput(ep: Endpoint, count: int) -> tuple[float, float, int]:
    """(received msg/s, sent msg/s, lost) of one burst, as the peer counted it."""
    with no_gc():
        sent_s = ep.send_burst(count)
    time.sleep(0.2)
    ep.done.put(b"done")
    st = ep.stats.get(timeout=10.0)
    span = max(1e-9, (st["last_ns"] - st["first_ns"]) / 1e9)
    return st["count"] / span, count / sent_s, count - st["count"]


def _rows(lat: dict[str, tuple[list[float], int]],
          thr: dict[str, tuple[float, float, int]]) -> list[Row]:
    def q(v: str, p: float) -> float:
        return percentile(lat[v][0], p) * 1e6

    n = len(lat["ours"][0])
    lost = ", ".join(f"{v} {lat[v][1]}" for v in lat)
    note = f"{n} hops per variant at ~1 kHz, half round trip; pongs lost: {lost}"
    rows = []
    for label, base in (("same session config", "raw-hilcfg"), ("Zenoh defaults", "raw-default")):
        for name, p in (("p50", 0.5), ("p99", 0.99)):
            rows.append(Row(SUITE, f"hop {name}: ours vs raw, {label}", "µs", q("ours", p),
                            q(base, p), f"raw Zenoh pub/sub ({base})", "lower", HOP_TARGET,
                            note if (name, base) == ("p50", "raw-hilcfg") else ""))
    rows.append(Row(SUITE, "hop p50: raw, hil config vs Zenoh defaults", "µs",
                    q("raw-hilcfg", 0.5), q("raw-default", 0.5), "raw, Zenoh defaults", "lower",
                    None, "what the session config alone buys"))
    for label, base in (("same session config", "raw-hilcfg"), ("Zenoh defaults", "raw-default")):
        recv, sent, gone = thr["ours"]
        rows.append(Row(SUITE, f"burst: ours vs raw, {label}", "msg/s", recv, thr[base][0],
                        f"raw Zenoh pub/sub ({base})", "higher", None,
                        f"one way, received rate; sender {sent:,.0f}/s; lost ours {gone}, "
                        f"raw {thr[base][2]}"))
    return rows


def run(quick: bool) -> list[Row]:
    rounds, per_round, burst = (3, 100, 2000) if quick else (10, 300, 20000)
    with _sessions() as (_, eps, _peer):
        lat = _latencies(eps, rounds, per_round)
        thr = {v: _throughput(ep, burst) for v, ep in eps.items()}
    return _rows(lat, thr)
