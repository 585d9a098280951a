"""Write a run's messages to MCAP (see hil.recording for the layout)."""

from __future__ import annotations

from typing import IO

from mcap.writer import CompressionType, Writer

from hil.net.codec import Kind, schema_name, schema_text

#: Codec messages are CDR serialisations of ROS 2 message types (see hil.net.codec).
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"


HEALTH_SCHEMA_NAME = "hil_msgs/NodeHealth"


def channel_schema(kind: Kind | None) -> tuple[str, str, bytes, str]:
    """(schema name, schema encoding, schema data, message encoding) of the channels of a
    kind (None: a node's health documents, JSON): what the recording and the live view
    declare, so that a viewer decodes both the same way."""
    if kind is None:
        from hil.net.health import json_schema  # pydantic: only for a recording with health

        return HEALTH_SCHEMA_NAME, "jsonschema", json_schema(), "json"
    return schema_name(kind), SCHEMA_ENCODING, schema_text(kind).encode(), MESSAGE_ENCODING


class RecordingWriter:
    """Appends raw codec payloads to an MCAP file; channels are registered on first use."""

    def __init__(self, out: str | IO[bytes], chunk_size: int = 1 << 20,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        self._own = isinstance(out, str)
        self._stream: IO[bytes] = open(out, "wb") if isinstance(out, str) else out  # noqa: SIM115
        self._w = Writer(self._stream, chunk_size=chunk_size, compression=compression)
        self._w.start(profile="hil", library="hil")
        self._schemas: dict[Kind | None, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def channel(self, topic: str, kind: Kind) -> int:
        """Channel id of a topic (registered with its kind's schema on first use)."""
        cid = self._channels.get(topic)
        return cid if cid is not None else self._register(topic, kind)

    def json_channel(self, topic: str) -> int:
        """Channel id of a JSON topic (node health), encoded so that Foxglove decodes it."""
        cid = self._channels.get(topic)
        return cid if cid is not None else self._register(topic, None)

    def _register(self, topic: str, kind: Kind | None) -> int:
        """Register a topic's channel, and its kind's schema on the kind's first channel
        (kind None: health JSON), as ``channel_schema`` declares them."""
        name, encoding, data, message_encoding = channel_schema(kind)
        sid = self._schemas.get(kind)
        if sid is None:
            sid = self._schemas[kind] = self._w.register_schema(name, encoding, data)
        cid = self._channels[topic] = self._w.register_channel(
            topic, message_encoding, sid, {"kind": kind.name if kind is not None else "health"})
        return cid

    def write(self, topic: str, kind: Kind, payload: bytes, log_time_ns: int,
              publish_time_ns: int, sequence: int) -> None:
        self._w.add_message(self.channel(topic, kind), log_time_ns, payload, publish_time_ns,
                            sequence & 0xFFFFFFFF)
        self.count += 1

    def write_raw(self, channel_id: int, payload: bytes, log_time_ns: int,
                  publish_time_ns: int, sequence: int) -> None:
        """write() for a channel id already obtained from channel() (the hot path)."""
        self._w.add_message(channel_id, log_time_ns, payload, publish_time_ns,
                            sequence & 0xFFFFFFFF)
        self.count += 1

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    def attachment(self, name: str, media_type: str, data: bytes, time_ns: int = 0) -> None:
        self._w.add_attachment(time_ns, time_ns, name, media_type, data)

    def flush(self) -> None:
        """Close the chunk in progress so that a killed process loses at most this chunk."""
        self._w.flush()

    def close(self) -> None:
        self._w.finish()
        if self._own:
            self._stream.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
