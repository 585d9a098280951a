"""A recording's payloads as stored, with their times: what a replay puts back on the bus
and what a rerun feeds its controllers (hil.recording.reader decodes into columns instead,
and drops what does not decode; these keep every byte)."""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from hil.errors import UserError

__all__ = ["RawChannel", "RawRecording", "RecordingError", "read_raw"]
READ_ERRORS = (McapError, ValueError, EOFError, AssertionError, KeyError, IndexError,
               OSError, RuntimeError, struct.error)


class RecordingError(ValueError, UserError):
    """A file that is not a readable recording at all (one line, names the file)."""


class RawChannel:
    """Messages of one topic as read, before decoding."""

    def __init__(self, encoding: str) -> None:
        self.encoding = encoding
        self.log: list[int] = []
        self.pub: list[int] = []
        self.seq: list[int] = []
        self.data: list[bytes] = []

    def add(self, log_time: int, publish_time: int, sequence: int, data: bytes) -> None:
        self.log.append(log_time)
        self.pub.append(publish_time)
        self.seq.append(sequence)
        self.data.append(bytes(data))


def _read_indexed(data: bytes, raw: dict[str, RawChannel], meta: dict, att: dict) -> None:
    reader = make_reader(io.BytesIO(data))
    if reader.get_summary() is None:
        raise McapError("no summary section")
    for _schema, channel, m in reader.iter_messages(log_time_order=False):
        r = raw.get(channel.topic)
        if r is None:
            r = raw[channel.topic] = RawChannel(channel.message_encoding)
        r.add(m.log_time, m.publish_time, m.sequence, m.data)
    for m in reader.iter_metadata():
        meta[m.name] = dict(m.metadata)
    for a in reader.iter_attachments():
        att[a.name] = bytes(a.data)


def _read_stream(data: bytes, raw: dict[str, RawChannel], meta: dict, att: dict) -> None:
    from mcap.records import Attachment, Channel, Message, Metadata

    channels: dict[int, RawChannel] = {}
    try:
        for rec in StreamReader(io.BytesIO(data)).records:
            if isinstance(rec, Channel):
                channels[rec.id] = raw.setdefault(rec.topic, RawChannel(rec.message_encoding))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                channels[rec.channel_id].add(rec.log_time, rec.publish_time, rec.sequence,
                                             rec.data)
            elif isinstance(rec, Metadata):
                meta[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                att[rec.name] = bytes(rec.data)
    except READ_ERRORS:
        pass  # the end of what the killed writer got onto disk




@dataclass
class RawRecording:
    """Every channel's messages as stored (bytes and times), the metadata and attachments."""

    path: str
    channels: dict[str, RawChannel]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    truncated: bool

    @property
    def run_id(self) -> str | None:
        return self.metadata.get("run", {}).get("run_id") or None


def read_raw(path: str | Path) -> RawRecording:
    """The recording's payloads with their times, undecoded (hil.recording.reader's two
    readers: indexed, else record by record for a file cut short)."""
    p = str(path)
    try:
        data = Path(p).read_bytes()
    except OSError as exc:
        raise RecordingError(f"{p}: cannot be read ({exc.strerror})") from None
    if not data.startswith(b"\x89MCAP"):
        raise RecordingError(f"{p}: not an MCAP file (no MCAP magic at its start)")
    raw: dict[str, RawChannel] = {}
    meta: dict[str, dict[str, str]] = {}
    att: dict[str, bytes] = {}
    truncated = False
    try:
        _read_indexed(data, raw, meta, att)
    except READ_ERRORS:
        truncated = True
        raw.clear()
        meta.clear()
        att.clear()
        _read_stream(data, raw, meta, att)
    return RawRecording(p, raw, meta, att, truncated)
