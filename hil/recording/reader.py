"""Read a recording back into per-topic columns; truncated files give what they hold."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from hil.errors import UserError
from hil.net.codec import CodecError, Kind, decode

Array = np.ndarray


class RecordingError(ValueError, UserError):
    """A file that is not a readable recording at all (one line, names the file)."""


@dataclass
class Series:
    """All messages of one topic, in receive order, as columns."""

    kind: Kind
    agent: int
    log_time: Array
    publish_time: Array
    seq: Array
    t_sim: Array
    values: Array
    flags: Array
    tags: list[bytes] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.seq)


@dataclass
class Recording:
    path: str
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    series: dict[str, Series]
    truncated: bool
    messages: int
    undecodable: int
    raw: dict[str, list[bytes]] = field(default_factory=dict)

    def get(self, topic: str) -> Series | None:
        return self.series.get(topic)

    def agents(self) -> list[int]:
        return sorted({s.agent for s in self.series.values() if s.agent > 0})


class _Columns:
    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.values: list[Array] = []
        self.tags: list[bytes] = []
        self.raw: list[bytes] = []


def read_recording(path: str | Path, keep_raw: bool = False) -> Recording:
    """Read every complete message; a truncated file (killed run) is read as far as it goes."""
    p = str(path)
    try:
        data = Path(p).read_bytes()
    except OSError as exc:
        raise RecordingError(f"{p}: cannot be read ({exc.strerror})") from None
    meta: dict[str, dict[str, str]] = {}
    att: dict[str, bytes] = {}
    cols: dict[str, _Columns] = {}
    kinds: dict[str, Kind] = {}
    state = {"bad": 0, "n": 0}
    truncated = False
    try:
        _read_indexed(data, cols, kinds, meta, att, state, keep_raw)
    except (McapError, ValueError, EOFError, AssertionError, KeyError, IndexError,
            OSError, RuntimeError):
        truncated = True
        cols.clear()
        kinds.clear()
        state.update(bad=0, n=0)
        _read_stream(p, data, cols, kinds, meta, att, state, keep_raw)
    return Recording(p, meta, att, {t: _series(c, kinds[t]) for t, c in cols.items()},
                     truncated, state["n"], state["bad"],
                     {t: c.raw for t, c in cols.items()} if keep_raw else {})


def _add(cols: dict[str, _Columns], kinds: dict[str, Kind], state: dict[str, int], topic: str,
         msg_data: bytes, log_time: int, publish_time: int, sequence: int,
         keep_raw: bool) -> None:
    try:
        m = decode(msg_data)
    except CodecError:
        state["bad"] += 1
        return
    c = cols.get(topic)
    if c is None:
        c = cols[topic] = _Columns()
        kinds[topic] = m.kind
    c.rows.append((m.agent, log_time, publish_time, m.seq, m.t_sim, m.flags))
    c.values.append(m.values)
    if m.tag:
        c.tags.append(m.tag)
    if keep_raw:
        c.raw.append(bytes(msg_data))
    state["n"] += 1


def _read_indexed(data: bytes, cols, kinds, meta, att, state, keep_raw) -> None:
    import io

    reader = make_reader(io.BytesIO(data))
    for _schema, channel, message in reader.iter_messages(log_time_order=False):
        _add(cols, kinds, state, channel.topic, message.data, message.log_time,
             message.publish_time, message.sequence, keep_raw)
    for m in reader.iter_metadata():
        meta[m.name] = dict(m.metadata)
    for a in reader.iter_attachments():
        att[a.name] = bytes(a.data)


def _read_stream(p: str, data: bytes, cols, kinds, meta, att, state, keep_raw) -> None:
    import io

    from mcap.records import Attachment, Channel, Message, Metadata

    channels: dict[int, str] = {}
    try:
        for rec in StreamReader(io.BytesIO(data)).records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message) and rec.channel_id in channels:
                _add(cols, kinds, state, channels[rec.channel_id], rec.data, rec.log_time,
                     rec.publish_time, rec.sequence, keep_raw)
            elif isinstance(rec, Metadata):
                meta[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                att[rec.name] = bytes(rec.data)
    except McapError as exc:
        if not channels and state["n"] == 0 and "magic" in str(exc).lower():
            raise RecordingError(f"{p}: not an MCAP file ({exc})") from None
    except (EOFError, ValueError, AssertionError, IndexError, KeyError, RuntimeError):
        pass


def _series(c: _Columns, kind: Kind) -> Series:
    rows = np.array(c.rows, dtype=float) if c.rows else np.zeros((0, 6))
    width = max((v.size for v in c.values), default=0)
    vals = np.full((len(c.values), width), np.nan)
    for k, v in enumerate(c.values):
        vals[k, : v.size] = v
    agent = int(rows[0, 0]) if len(rows) else 0
    return Series(kind, agent, rows[:, 1].astype(np.int64), rows[:, 2].astype(np.int64),
                  rows[:, 3].astype(np.int64), rows[:, 4], vals, rows[:, 5].astype(np.int64),
                  c.tags)
