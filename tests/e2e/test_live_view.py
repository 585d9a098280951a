"""The live view of ``hil run --foxglove``: a real short run of case A served over the
Foxglove WebSocket protocol, read by a client written against the protocol
(tests/e2e/live_client.py), its channels declared as the recording declares them and its
payloads the codec's messages as received."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import time

import pytest

from hil.net.codec import Kind, decode
from hil.recording.writer import channel_schema
from tests.e2e.conftest import output_of
from tests.e2e.live_client import Session, watch

pytestmark = pytest.mark.net

DURATION = 3.0
#: Channels the test subscribes to, and their kinds (None: health JSON).
TOPICS = {"agent/1/y": Kind.Y, "agent/1/status": Kind.STATUS,
          "node/controller-1/health": None}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check_schema(s: Session, topic: str, kind: Kind | None) -> None:
    """The channel is advertised with the schema and encoding of the recording."""
    name, schema_encoding, data, message_encoding = channel_schema(kind)
    ch = s.channels[topic]
    assert (ch["schemaName"], ch["schemaEncoding"], ch["encoding"]) == (
        name, schema_encoding, message_encoding)
    assert ch["schema"] == data.decode()


def check_codec_messages(s: Session, topic: str, kind: Kind, t0_ns: int) -> int:
    """Every payload decodes, for agent 1, with finite values and increasing seq, logged at
    a receive time of this run."""
    got = s.messages[topic]
    assert got, f"nothing received on {topic}"
    seqs = []
    for log_ns, payload in got:
        m = decode(payload)
        assert (m.kind, m.agent) == (kind, 1)
        assert all(math.isfinite(v) for v in m.values)
        assert t0_ns <= log_ns <= time.time_ns()
        seqs.append(m.seq)
    assert seqs == sorted(set(seqs)), f"{topic}: seq not strictly increasing"
    return len(got)


def test_live_view_serves_the_recordings_channels(start_run) -> None:
    port = free_port()
    t0_ns = time.time_ns()
    run = start_run("live", DURATION, "--foxglove", f"127.0.0.1:{port}")
    try:
        s = asyncio.run(watch(f"ws://127.0.0.1:{port}", TOPICS.__contains__,
                              connect_timeout_s=90.0))
    finally:
        run.snapshot_pids()
    assert run.wait(60) == 0, output_of(run.out.parent, run.run_id)
    out = output_of(run.out.parent, run.run_id)
    assert f"live view: ws://127.0.0.1:{port}" in out
    assert s.info["op"] == "serverInfo" and s.channels, "no serverInfo or no channel"
    assert {"agent/5/yhat", "truth/3/ua", "agent/2/meas"} <= set(s.channels)
    counts = {}
    for topic, kind in TOPICS.items():
        check_schema(s, topic, kind)
        if kind is not None:
            counts[topic] = check_codec_messages(s, topic, kind, t0_ns)
    health = [json.loads(p) for _, p in s.messages["node/controller-1/health"]]
    assert health and all(h["node"] == "controller-1" for h in health)
    # 100 Hz for 3 s: every y of agent 1 and every status (packs split by the recorder)
    assert counts["agent/1/y"] >= 0.9 * DURATION * 100, counts
    assert counts["agent/1/status"] >= 0.9 * DURATION * 100, counts
    print(f"live view: {counts}, health {len(health)}, subprotocol {s.subprotocol}")


def test_foxglove_address_errors_are_one_line(start_run) -> None:
    """A malformed address or a port in use stops ``hil run`` before any node starts."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for arg, says in ((f"127.0.0.1:{port}", "cannot listen there"),
                          ("localhost", "is not HOST:PORT")):
            run = start_run(f"bad{len(says)}", 1.0, "--foxglove", arg)
            assert run.wait(30) == 2
            text = output_of(run.out.parent, run.run_id)
            assert says in text and "Traceback" not in text, text
