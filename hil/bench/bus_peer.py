"""The far end of the bus benchmark: ``python -m hil.bench.bus_peer --run ID --hil EP
--default EP``, started and stopped (by pid) by hil.bench.bus.

For every variant it echoes pings as pongs through the variant's code path (ours: verify,
decode, re-sign with the pong agent's key) and counts burst messages (ours: each one
verified), answering a ``done`` with the burst's count and first/last arrival times. It
prints ``ready`` once every subscriber is declared, and exits 0 on SIGTERM or SIGINT, or
when its stdin reaches EOF (the benchmark process is gone).
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import threading
import time
from collections.abc import Callable

import zenoh

from hil.bench.bus import FRESHNESS_S, VARIANTS, agent_keys, session_config, variant_keys
from hil.net.auth import Signer, Verifier


class BurstCounter:
    """How many burst messages arrived (and were valid), first and last arrival, ns."""

    def __init__(self) -> None:
        self.count = 0
        self.first_ns = 0
        self.last_ns = 0

    def hit(self) -> None:
        now = time.perf_counter_ns()
        if self.count == 0:
            self.first_ns = now
        self.last_ns = now
        self.count += 1

    def take(self) -> bytes:
        """The counts as JSON, then reset for the next burst."""
        out = json.dumps({"count": self.count, "first_ns": self.first_ns,
                          "last_ns": self.last_ns}).encode()
        self.count = self.first_ns = self.last_ns = 0
        return out


def _declare(session: zenoh.Session, run_id: str, variant: str, keep: list) -> None:
    """Echo, burst and done handlers of one variant; declared objects go into ``keep``."""
    keys = variant_keys(run_id, variant)
    ours = VARIANTS[variant][1] == "ours"
    pong = session.declare_publisher(keys.pong)
    stats = session.declare_publisher(keys.stats)
    counter = BurstCounter()
    if ours:
        ping_v = Verifier(agent_keys(1), run_id, 1, FRESHNESS_S)
        burst_v = Verifier(agent_keys(3), run_id, 3, FRESHNESS_S)
        signer = Signer(agent_keys(2), run_id, 2)

        def on_ping(s: zenoh.Sample) -> None:
            msg, _ = ping_v.check(s.payload.to_bytes())
            if msg is not None:
                pong.put(signer.sign(msg.seq, time.time_ns(), msg.t_sim, msg.values))

        def on_burst(s: zenoh.Sample) -> None:
            if burst_v.check(s.payload.to_bytes())[0] is not None:
                counter.hit()
    else:
        def on_ping(s: zenoh.Sample) -> None:
            pong.put(s.payload.to_bytes())

        def on_burst(s: zenoh.Sample) -> None:
            s.payload.to_bytes()
            counter.hit()

    keep += [pong, stats,
             session.declare_subscriber(keys.ping, on_ping),
             session.declare_subscriber(keys.burst, on_burst),
             session.declare_subscriber(keys.done, lambda _s: stats.put(counter.take()))]


def _watch_stdin(stop: Callable[[], None]) -> None:
    """Stop when the parent closes our stdin (or dies)."""
    sys.stdin.read()
    stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.bus_peer")
    ap.add_argument("--run", required=True)
    ap.add_argument("--hil", required=True, help="endpoint of the benchmark's hil session")
    ap.add_argument("--default", required=True, help="endpoint of its Zenoh-defaults session")
    a = ap.parse_args(argv)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    threading.Thread(target=_watch_stdin, args=(done.set,), daemon=True).start()
    sessions = {"hil": zenoh.open(session_config("hil", connect=[a.hil])),
                "default": zenoh.open(session_config("default", connect=[a.default]))}
    keep: list = []
    try:
        for variant, (cfg, _) in VARIANTS.items():
            _declare(sessions[cfg], a.run, variant, keep)
        gc.disable()  # the echo path allocates little; a collection would be a latency spike
        print("ready", flush=True)
        while not done.wait(0.2):
            pass
    finally:
        for obj in keep:
            obj.undeclare()
        for s in sessions.values():
            s.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
