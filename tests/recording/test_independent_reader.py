"""A reader that is not ours opens a recording completely: mcap-ros2-support decodes every
message of every codec channel from the schema stored in the file, fields by name, and
every health document is JSON that carries what its JSON Schema requires."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.net.codec import NAMED, SEQUENCE, CodecError, Kind, decode
from hil.recording.reader import Recording, read_recording


def decode_independently(path: Path) -> tuple[dict[str, list], dict[str, list[dict]],
                                              Counter]:
    """Every message of the file by the mcap library and its ROS 2 decoder: codec
    channels as (decoded ROS 2 object, payload), JSON channels as documents, and per topic
    the number of payloads the decoder refused (a forger's garbage, kept as evidence)."""
    ros: dict[str, list] = {}
    docs: dict[str, list[dict]] = {}
    refused: Counter = Counter()
    factory, decoders = DecoderFactory(), {}
    with path.open("rb") as f:
        # in the order stored, as our reader reads it: receive stamps of different Zenoh
        # threads may be out of order by a little, and log-time order would swap them
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                assert schema is not None and schema.encoding == "jsonschema"
                docs.setdefault(channel.topic, []).append(json.loads(message.data))
                continue
            assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            try:
                obj = decoders[schema.id](message.data)
            except Exception:  # whatever the foreign decoder raises on a forger's bytes
                refused[channel.topic] += 1
                continue
            ros.setdefault(channel.topic, []).append((obj, bytes(message.data)))
    return ros, docs, refused


def _ours(payload: bytes, s) -> bool:
    """Whether our reader keeps this payload on that channel (it decodes, with the
    channel's kind, agent and size): a fuzzer's or forger's garbage that the foreign
    decoder reads anyway (trailing bytes, other encapsulation options) it does not."""
    try:
        m = decode(payload)
    except CodecError:
        return False
    return (m.kind, m.agent, m.values.size) == (s.kind, s.agent, s.values.shape[1])


def assert_decodes_completely(path: Path, rec: Recording) -> Counter:
    """The independent decode equals ours, message for message, field by field."""
    ros, docs, refused = decode_independently(path)
    assert set(ros) == set(rec.series)
    counts = Counter()
    for topic, objs in ros.items():
        s = rec.series[topic]
        if refused[topic] or len(objs) != len(s):  # a forger's channel: drop what we drop
            objs = [(o, b) for o, b in objs if _ours(b, s)]
        objs = [o for o, _ in objs]
        assert len(objs) == len(s), topic
        named = NAMED.get(s.kind, ())
        values = np.array([[getattr(o, f) for f in named] + list(getattr(o, SEQUENCE[s.kind]))
                           for o in objs])
        np.testing.assert_array_equal(values, s.values, err_msg=topic)
        assert [o.seq for o in objs] == s.seq.astype(np.uint64).tolist()  # ours: int64
        assert [o.t_sim for o in objs] == s.t_sim.tolist()
        assert {o.agent for o in objs} == {s.agent} and {o.kind for o in objs} == {s.kind}
        if s.kind is Kind.MEAS:
            assert [bytes(o.tag) for o in objs] == s.tags
        counts[topic] = len(objs)
    schema = None
    for topic, ds in docs.items():
        assert len(ds) == len(rec.json[topic])
        if schema is None:
            schema = _health_schema(path)
        for d in ds:
            spec = schema["$defs"][schema["discriminator"]["mapping"][d["kind"]].split("/")[-1]]
            assert set(spec["required"]) <= set(d), (topic, set(spec["required"]) - set(d))
        counts[topic] = len(ds)
    return counts


def _health_schema(path: Path) -> dict:
    with path.open("rb") as f:
        schemas = make_reader(f).get_summary().schemas.values()
    return json.loads(next(s.data for s in schemas if s.encoding == "jsonschema"))


def test_a_simulated_recording_decodes_completely(tmp_path: Path, sc) -> None:
    from hil.sim.run import simulate

    path = tmp_path / "run.mcap"
    simulate(sc, path, duration=1.0, twin=False)
    rec = read_recording(path)
    assert rec.undecodable == 0
    counts = assert_decodes_completely(path, rec)
    assert counts["agent/1/y"] == 1000 and len(counts) == 8 * sc.n
