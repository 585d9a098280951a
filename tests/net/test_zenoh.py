"""Real Zenoh on loopback: config, a router, and a signed measurement end to end."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from hil.net import keyexpr as kx
from hil.net.auth import Signer, Verifier
from hil.net.router import Router, serve
from hil.net.session import free_port, make_config, open_session, tcp_endpoint

pytestmark = pytest.mark.net
KEY = bytes(range(32))
RUN = "t1"


def wait_until(pred: Callable[[], bool], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


@pytest.fixture
def router() -> Iterator[Router]:
    with Router([tcp_endpoint("127.0.0.1", free_port())]) as r:
        yield r


def test_make_config_settings() -> None:
    cfg = make_config("client", connect=["tcp/127.0.0.1:7447"], timestamps=True)
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/delay")) == 0
    assert json.loads(cfg.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(cfg.get_json("transport/unicast/qos/enabled")) is False
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("timestamping/enabled")) is True
    plain = make_config(lowlatency=False)
    assert json.loads(plain.get_json("transport/unicast/qos/enabled")) is True


def test_make_config_errors_are_value_errors() -> None:
    with pytest.raises(ValueError, match="mode"):
        make_config("server")
    with pytest.raises(ValueError, match="listen/endpoints"):
        make_config(listen=["not-an-endpoint"])


def test_open_session_closes_on_error() -> None:
    opened: list[zenoh.Session] = []
    with pytest.raises(RuntimeError), open_session(make_config()) as s:
        opened.append(s)
        raise RuntimeError("boom")
    assert opened[0].is_closed()


def _subscribe_verified(session: zenoh.Session, k: str, out: queue.Queue) -> zenoh.Subscriber:
    """A controller-like subscriber: verify in the callback (it is fast), hand over results."""
    v = Verifier(KEY, RUN, agent=1, freshness_s=2.0)
    return session.declare_subscriber(k, lambda s: out.put(v.check(s.payload.to_bytes())))


def _publish_when_matched(session: zenoh.Session, k: str, payloads: list[bytes]) -> None:
    pub = session.declare_publisher(k)
    assert wait_until(lambda: pub.matching_status.matching), "subscriber never matched"
    for p in payloads:
        pub.put(p)


def _signed(seqs: list[int]) -> list[bytes]:
    s = Signer(KEY, RUN, 1)
    return [s.sign(q, time.time_ns(), 0.01 * q, np.array([1.0, 2.0])) for q in seqs]


def test_signed_measurement_round_trip_via_router(router: Router) -> None:
    k = kx.agent_key(RUN, 1, "meas")
    got: queue.Queue = queue.Queue()
    with open_session(make_config("peer", connect=router.listen)) as peer:
        sub = _subscribe_verified(router.session, k, got)
        _publish_when_matched(peer, k, _signed([1, 1, 2]))  # the second copy is a replay
        results = [got.get(timeout=5) for _ in range(3)]
        del sub
    assert [r for _, r in results] == ["ok", "replay", "ok"]
    msg = results[2][0]
    assert msg is not None and msg.seq == 2 and msg.values.tolist() == [1.0, 2.0]


def test_plain_default_client_interoperates_with_lowlatency_router(router: Router) -> None:
    """A stock Zenoh config (QoS on, no lowlatency) must still be able to watch a run."""
    plain = zenoh.Config()
    plain.insert_json5("mode", '"client"')
    plain.insert_json5("connect/endpoints", json.dumps(router.listen))
    plain.insert_json5("scouting/multicast/enabled", "false")
    k = kx.agent_key(RUN, 1, "meas")
    got: queue.Queue = queue.Queue()
    with open_session(plain) as watcher, \
            open_session(make_config("peer", connect=router.listen)) as gateway:
        sub = _subscribe_verified(watcher, kx.agents_pattern(RUN, "meas"), got)
        _publish_when_matched(gateway, k, _signed([7]))
        msg, reason = got.get(timeout=5)
        del sub
    assert reason == "ok" and msg is not None and msg.seq == 7


def test_liveliness_and_queryable_through_router(router: Router) -> None:
    events: queue.Queue = queue.Queue()
    with open_session(make_config("peer", connect=router.listen)) as node:
        watch = router.session.liveliness().declare_subscriber(
            kx.nodes_pattern(RUN), lambda s: events.put((kx.parse(str(s.key_expr)).node, s.kind)))
        token = node.liveliness().declare_token(kx.node_key(RUN, "plant-1", "alive"))
        assert events.get(timeout=5) == ("plant-1", zenoh.SampleKind.PUT)
        qbl = node.declare_queryable(kx.attacker_cmd(RUN),
                                     lambda q: q.reply(q.key_expr, b"ack " + q.payload.to_bytes()))
        assert wait_until(lambda: _query(router.session) == [b"ack stop"])
        token.undeclare()
        assert events.get(timeout=5) == ("plant-1", zenoh.SampleKind.DELETE)
        del watch, qbl


def _query(session: zenoh.Session) -> list[bytes]:
    replies = session.get(kx.attacker_cmd(RUN), payload=b"stop", timeout=1.0)
    return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]


def test_serve_returns_and_closes_when_stopped() -> None:
    r = Router([tcp_endpoint("127.0.0.1", free_port())])
    stop = threading.Event()
    t = threading.Thread(target=serve, args=(r, stop))
    t.start()
    stop.set()
    t.join(5)
    assert not t.is_alive() and r.session.is_closed()
    r.close()  # idempotent


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_router_process_stops_cleanly_on_signal(sig: signal.Signals) -> None:
    endpoint = tcp_endpoint("127.0.0.1", free_port())
    proc = subprocess.Popen([sys.executable, "-m", "hil.net.router", "--listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        assert line.startswith("router ") and endpoint in line
        with open_session(make_config("client", connect=[endpoint])) as s:
            assert wait_until(lambda: len(list(s.info.routers_zid())) == 1)
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in (proc.stderr.read() if proc.stderr else "")
