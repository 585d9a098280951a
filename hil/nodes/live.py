"""The live view: the recorder's channels served over the Foxglove WebSocket protocol.

``hil run --foxglove [HOST:PORT]`` has the recorder, which receives every message of the
run already, serve them to the Foxglove app (or any client of the protocol,
``foxglove.websocket.v1``) while the run goes on: one channel per recorded topic, with the
schema and message encoding of the recording (hil.recording.writer.channel_schema, the one
place they come from), each payload as it was received (never re-encoded), log time = the
recorder's receive time. ``LiveWriter`` tees the recorder's writer, so the recorder gains
the view by wrapping its writer and nothing else.

Why this never holds up the recording: ``Channel.log`` hands the payload to the SDK's
per-client outbox without waiting (foxglove-sdk: a bounded queue per client,
``message_backlog_size``; when a slow client's queue is full the oldest message is dropped,
``send_lossy``); the WebSocket I/O runs on the SDK's own threads. Measured here (2 cores):
0.2 us a message with no client, 1.0 us with a client subscribed to every channel, also
while that client fell behind: of 200,000 messages logged back to back it received 115,000,
the rest dropped from its queue, and no call waited.
"""

from __future__ import annotations

from typing import Any

import foxglove

from hil.net import keyexpr as kx
from hil.net.address import parse_address
from hil.net.codec import CARRIES, Kind
from hil.nodes.base import NodeError
from hil.nodes.protocol import KINDS, PER_AGENT, node_name
from hil.recording.writer import RecordingWriter, channel_schema

#: Messages buffered per client before the oldest are dropped: about 2 s of case A at a
#: 100 Hz tick (37 messages a tick), so that a browser tab that hiccups loses nothing.
BACKLOG = 8192


class LiveView:
    """A Foxglove WebSocket server with one channel per recording channel id."""

    def __init__(self, host: str, port: int, name: str = "hil") -> None:
        self._ctx = foxglove.Context()  # its own context: nothing else logs to this server
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self._ctx,
                                                 message_backlog_size=BACKLOG)
        except RuntimeError as exc:  # the SDK's FoxgloveError: bind failures, bad hosts
            raise NodeError(f"--foxglove {host}:{port}: cannot serve the live view "
                            f"({str(exc).removeprefix('FoxgloveError: ')})") from None
        self.port = self._server.port
        #: recording channel id -> the SDK channel's log (the unwrapped call: the wrapper
        #: re-checks the encoding on every message, 0.5 against 0.1 us)
        self._log: dict[int, Any] = {}
        #: channels advertised before their first message, by topic
        self._early: dict[str, Any] = {}

    def advertise(self, topics: list[tuple[str, Kind | None]]) -> None:
        """Advertise the run's channels before any message: a viewer that connects at the
        start subscribes to them before data flows (a channel first advertised with its
        first message loses that message, and more while the subscription is on its way,
        to every client already connected)."""
        for topic, kind in topics:
            if topic not in self._early:
                self._early[topic] = self._make(topic, kind)

    def _make(self, topic: str, kind: Kind | None) -> Any:
        name, schema_encoding, data, message_encoding = channel_schema(kind)
        return foxglove.Channel(
            topic, schema=foxglove.Schema(name=name, encoding=schema_encoding, data=data),
            message_encoding=message_encoding, context=self._ctx,
            metadata={"kind": kind.name if kind is not None else "health"}).base

    def channel(self, cid: int, topic: str, kind: Kind | None) -> None:
        """Serve recording channel ``cid`` on ``topic``, advertised as the recording
        declares it (kind None: health JSON)."""
        ch = self._early.get(topic)
        self._log[cid] = (ch if ch is not None else self._make(topic, kind)).log

    def has(self, cid: int) -> bool:
        return cid in self._log

    def log(self, cid: int, payload: bytes, log_time_ns: int) -> None:
        log = self._log.get(cid)
        if log is not None:
            log(payload, log_time_ns, None)

    def close(self) -> None:
        self._server.stop()


class LiveWriter:
    """A RecordingWriter whose every message also goes to a LiveView, on the same channel
    ids; everything else (metadata, attachments, flush, count) is the writer's own."""

    def __init__(self, writer: RecordingWriter, view: LiveView) -> None:
        self._writer = writer
        self.view = view

    def channel(self, topic: str, kind: Kind) -> int:
        return self._advertised(self._writer.channel(topic, kind), topic, kind)

    def json_channel(self, topic: str) -> int:
        return self._advertised(self._writer.json_channel(topic), topic, None)

    def _advertised(self, cid: int, topic: str, kind: Kind | None) -> int:
        if not self.view.has(cid):
            self.view.channel(cid, topic, kind)
        return cid

    def write(self, topic: str, kind: Kind, payload: bytes, log_time_ns: int,
              publish_time_ns: int, sequence: int) -> None:
        self.write_raw(self.channel(topic, kind), payload, log_time_ns, publish_time_ns,
                       sequence)

    def write_raw(self, channel_id: int, payload: bytes, log_time_ns: int,
                  publish_time_ns: int, sequence: int) -> None:
        self._writer.write_raw(channel_id, payload, log_time_ns, publish_time_ns, sequence)
        self.view.log(channel_id, payload, log_time_ns)

    def close(self) -> None:
        try:
            self._writer.close()
        finally:
            self.view.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._writer, name)


def run_channels(n: int) -> list[tuple[str, Kind | None]]:
    """Every channel of a run of n agents with its kind (None: a node's health)."""
    out: list[tuple[str, Kind | None]] = [
        (kx.channel(topic, i, leaf), kind) for i in range(1, n + 1)
        for (topic, leaf), kind in CARRIES.items()]
    names = [node_name(k, i) for k in KINDS
             for i in (range(1, n + 1) if k in PER_AGENT else (None,))]
    return out + [(kx.node_channel(name, "health"), None) for name in names]


def live_writer(writer: RecordingWriter, address: str, n: int,
                name: str = "hil") -> LiveWriter:
    """The recorder's writer, teed to a live view served on ``address`` (HOST:PORT) that
    advertises the channels of a run of n agents at once."""
    try:
        host, port = parse_address(address)
    except ValueError as exc:
        raise NodeError(f"--foxglove: {exc}") from None
    view = LiveView(host, port, name)
    view.advertise(run_channels(n))
    return LiveWriter(writer, view)
