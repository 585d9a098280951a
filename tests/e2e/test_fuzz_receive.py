"""The receive-path fixes the live fuzzer (test_fuzz_live.py) found, each pinned without a
network: hostile attack commands, nested JSON, foreign start messages, forged headers that
MCAP cannot store. Fast; the codec itself is fuzzed in tests/net/test_fuzz_codec.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.net.codec import Kind, encode
from hil.nodes.attacker import _op
from hil.nodes.base import NodeArgs
from hil.nodes.commands import START_FIELDS, AttackBook
from hil.nodes.protocol import StartInfo
from hil.nodes.recorder import RecorderNode
from hil.recording.reader import read_recording
from tests.builders import Sample, make_node
from tests.e2e.conftest import SCENARIO

NESTED = b"[" * 100_000 + b"]" * 100_000




#: Any JSON value a hostile client could put in a field, including overflowing floats.
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70),
                   st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([1e308, -1e308, 5e-324, 1e-300, 1e9, 1e10]),
                   st.text(max_size=5), st.lists(st.integers(), max_size=2))
FIELDS = st.sampled_from([*sorted(START_FIELDS - {"op"}), "kind", "agent", "colour"])


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(FIELDS, VALUES, max_size=6),
       st.sampled_from(["sine", "step", "ramp", "random", "decaying", None]),
       st.integers(1, 5))
def test_no_start_command_makes_the_injection_non_finite_or_raises(sc, fields, kind, agent):
    """A command is refused with a reason or makes an attack whose u^a is finite at any
    time: NaN or inf on u^c would be refused by the plant, turning the attack into a
    silent loss of the actuator link (frequency 1e308 made omega inf; seed -1 made every
    injection raise in the attacker's callback)."""
    book = AttackBook(sc, [])
    cmd = {"agent": agent, **fields, "op": "start"}
    if kind is not None:
        cmd.setdefault("kind", kind)
    reply = book.handle(json.dumps(cmd).encode(), 1.0)
    assert isinstance(reply["ok"], bool)
    if not reply["ok"]:
        assert reply["error"] and "\n" not in reply["error"]
        return
    for t in (1.0, 1.5, 2.0, 1e3, 1e7):
        assert np.isfinite(book.inject(t)).all()


def test_deeply_nested_json_is_refused_not_raised(sc) -> None:
    assert _op(NESTED) is None
    assert AttackBook(sc, []).handle(NESTED, 0.0) == {
        "ok": False, "error": "a command nested too deeply to parse", "t": 0.0}
    with pytest.raises(ValueError, match="nested too deeply"):
        StartInfo.from_json(NESTED)


class _Query:
    def __init__(self, payload: bytes) -> None:
        self.payload = type("Z", (), {"to_bytes": lambda _self: payload})()
        self.replies: list[dict] = []

    def reply(self, _key: str, data: bytes) -> None:
        self.replies.append(json.loads(data))


def test_the_attacker_counts_refused_commands_and_answers_each(sc, tmp_path) -> None:
    att = make_node("attacker", sc, tmp_path, agent=None)
    bad = [NESTED, b"\xff", b"[]", b'{"op": "start", "agent": 1, "frequency": 1e308}',
           b'{"op": "forge", "agent": 99}', b'{"op": "stop"}']
    for payload in [*bad, b'{"op": "list"}']:
        q = _Query(payload)
        att._on_cmd(q)
        assert len(q.replies) == 1
    assert att.commands == len(bad) + 1
    assert att.stats.rejected == {"command": len(bad)}
    assert not att.book.entries[len(sc.attacks):]  # nothing was started


def test_only_foreign_start_messages_are_counted_after_the_start(sc, tmp_path) -> None:
    gw = make_node("gateway", sc, tmp_path)
    start = StartInfo("r", 10**18, 1.0, sc.cfg.tick_hz, sc.name, "d").to_json()
    gw._on_start(Sample(b"not json"))
    gw._on_start(Sample(start))
    for _ in range(3):
        gw._on_start(Sample(start))  # the leader repeats it until t0: not bad input
    for payload in (b"", NESTED, start.replace(b'"r"', b'"x"'), b'{"run_id": 1}'):
        gw._on_start(Sample(payload))
    assert gw.start is not None and gw.start.run_id == "r"
    assert gw.stats.rejected == {"start": 5}


@pytest.mark.parametrize("t_send", [-1, -2**63])
def test_a_forged_send_time_does_not_kill_the_recorder(sc, tmp_path, t_send) -> None:
    """MCAP stores publish_time as u64: a negative t_send in a forged header made
    add_message raise in the writer thread, which then wrote nothing more."""
    out = tmp_path / "run.mcap"
    rec = RecorderNode(NodeArgs("recorder", SCENARIO, "r", out=str(out)), sc)
    forged = encode(Kind.Y, 1, 7, t_send, 0.0, [1.0])
    good = encode(Kind.Y, 1, 8, 5_000, 0.0, [2.0])
    health = json.dumps({"seq": 1, "t_send_ns": -5}).encode()
    for key, payload in (("agent/1/y", forged), ("agent/1/y", good),
                         ("node/plant-1/health", health),
                         ("node/plant-1/health", b'{"t_send_ns": 1e999}')):
        rec._write(f"hil/r/{key}", payload, 1_000)
    rec.finish()
    r = read_recording(out)
    y = r.series["agent/1/y"]
    assert y.seq.tolist() == [7, 8] and y.publish_time.tolist() == [1_000, 5_000]
    assert len(r.json["node/plant-1/health"]) == 2 and math.isfinite(y.values.sum())


def test_a_signed_measurement_of_the_wrong_size_spends_no_sequence_number(sc, tmp_path):
    """It used to pass the verifier (counted accepted, seq 1000 admitted) and be dropped
    after it, locking the real gateway's seq 1..1000 out."""
    import time

    from hil.net.auth import Signer
    from hil.net.keys import load_key

    ctl = make_node("controller", sc, tmp_path, agent=3)
    sign = Signer(load_key(tmp_path / "keys", 3), "r", 3).sign
    now = time.time_ns()
    ctl.meas_in.extend([(sign(1000, now, 0.0, [1.0, 2.0]), now), (sign(1, now, 0.0, [4.0]), now)])
    ctl._receive_meas()
    assert ctl.verifier.counts["malformed"] == 1 and ctl.verifier.counts["ok"] == 1
    assert ctl.loop.ybar_at(0).tolist() == [4.0]


def test_the_attacker_forwards_a_u_only_on_its_own_agents_key(sc, tmp_path) -> None:
    """A foreign u for agent 3 put on agent 1's key used to reach plant 3."""
    import time

    att = make_node("attacker", sc, tmp_path, agent=None)
    att.t0_ns = time.time_ns()
    sent: list[tuple[int, bytes]] = []

    def sink(a: int):
        return type("P", (), {"put": lambda _self, b: sent.append((a, b)),
                              "add": lambda _self, b: sent.append((a, b))})()

    att.pub_uc = [sink(a) for a in range(1, sc.n + 1)]
    att.pub_ua = [sink(-a) for a in range(1, sc.n + 1)]
    u3 = encode(Kind.U, 3, 0, time.time_ns(), 0.0, [1.0])
    att._on_u(Sample(u3, "hil/r/agent/1/u"))
    att._on_u(Sample(u3, "hil/r/agent/13/u"))
    assert sent == [] and att.stats.rejected == {"malformed": 2}
    att._on_u(Sample(u3, "hil/r/agent/3/u"))
    assert [a for a, _ in sent if a > 0] == [3]


def test_foreign_messages_in_a_recorded_topic_are_set_apart(sc, tmp_path) -> None:
    """A u64 seq above 2**63 crashed the reader (and so summary.json and hil report), and a
    decodable message of another kind, agent or size was mixed into the topic's columns."""
    from hil.recording.writer import RecordingWriter

    out = tmp_path / "run.mcap"
    with RecordingWriter(str(out)) as w:
        real = [encode(Kind.Y, 1, k, 1_000 + k, k / 250, [float(k)]) for k in range(5)]
        foreign = [encode(Kind.Y, 1, 2**64 - 1, 1, 0.0, [0.0, 1.0]),
                   encode(Kind.U, 1, 3, 1, 0.0, [9.0]), encode(Kind.Y, 4, 3, 1, 0.0, [9.0]), b""]
        for k, b in enumerate([real[0], *foreign, *real[1:]]):
            w.write("agent/1/y", Kind.Y, b, 10 + k, 10 + k, 0)
    r = read_recording(out)
    y = r.series["agent/1/y"]
    assert y.seq.tolist() == list(range(5)) and y.values[:, 0].tolist() == [0, 1, 2, 3, 4]
    assert (y.kind, y.agent, r.undecodable) == (Kind.Y, 1, len(foreign))
