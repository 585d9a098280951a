"""Read a recording back into per-topic columns; truncated files give what they hold.

The whole file is read once. The indexed reader is tried first; a file cut short by a kill
(no summary, a partial chunk or record at the end) is read record by record up to its last
complete one. Codec channels are decoded per topic in one vectorised pass when all their
messages have the same size (the usual case), message by message otherwise; JSON channels
(``node/<name>/health``) are kept as raw JSON documents.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.net.codec import HEADER_SIZE, TAG_SIZE, CodecError, Kind, decode, decode_many
from hil.recording.raw import RawChannel, RecordingError, read_raw

Array = np.ndarray


@dataclass
class Series:
    """All messages of one topic, in receive order, as columns (times in int64 ns)."""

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
class JsonMessage:
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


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
    json: dict[str, list[JsonMessage]] = field(default_factory=dict)

    def get(self, topic: str) -> Series | None:
        return self.series.get(topic)

    def agents(self) -> list[int]:
        return sorted({s.agent for s in self.series.values() if s.agent > 0})


def read_recording(path: str | Path, keep_raw: bool = False) -> Recording:
    """Read every complete message; a truncated file (killed run) is read as far as it goes."""
    stored = read_raw(path)
    p, raw, meta, att = stored.path, stored.channels, stored.metadata, stored.attachments
    series: dict[str, Series] = {}
    js: dict[str, list[JsonMessage]] = {}
    bad = n = 0
    for topic, r in raw.items():
        if r.encoding == "json":
            js[topic] = [JsonMessage(*row) for row in zip(r.log, r.pub, r.seq, r.data,
                                                          strict=True)]
            continue
        s, nbad = _decode_topic(r)
        bad += nbad
        if s is not None:
            series[topic] = s
            n += len(s)
    return Recording(p, meta, att, series, stored.truncated, n, bad,
                     {t: r.data for t, r in raw.items()} if keep_raw else {}, js)


def _decode_topic(r: RawChannel) -> tuple[Series | None, int]:
    """Decode one topic's payloads; returns the series and the count of undecodable ones."""
    sizes = {len(d) for d in r.data}
    if len(sizes) == 1 and r.data and len(r.data[0]) >= HEADER_SIZE:
        s = _decode_uniform(r)
        if s is not None:
            return s
    return _decode_each(r)


def _decode_uniform(r: RawChannel) -> tuple[Series, int] | None:
    """Vectorised decode when every payload has the same size and a consistent header."""
    try:
        m0 = decode(r.data[0])
    except CodecError:
        return None
    rows = decode_many(b"".join(r.data), m0.kind, len(m0.values))
    idx = np.flatnonzero(rows.ok)
    s = Series(m0.kind, int(rows.agent[idx[0]]) if idx.size else m0.agent,
               np.asarray(r.log, dtype=np.int64)[idx], np.asarray(r.pub, dtype=np.int64)[idx],
               rows.seq[idx], rows.t_sim[idx], rows.values[idx], rows.flags[idx],
               [rows.tags[k] for k in idx] if rows.tags else [])
    return s, int(len(rows.ok) - idx.size)


def _decode_each(r: RawChannel) -> tuple[Series | None, int]:
    """Decode message by message. A topic's stream has one (kind, agent, size): decodable
    messages of another (a foreign client's, kept by the recorder as evidence) are counted
    as undecodable instead of being mixed into the columns."""
    decoded = []
    for k, d in enumerate(r.data):
        try:
            decoded.append((k, decode(d)))
        except CodecError:
            continue
    if not decoded:
        return None, len(r.data)
    shape = Counter((m.kind, m.agent, m.values.size) for _, m in decoded).most_common(1)[0][0]
    rows = [(k, m) for k, m in decoded if (m.kind, m.agent, m.values.size) == shape]
    bad = len(r.data) - len(rows)
    tags = [m.tag for _, m in rows if m.tag]
    V = np.array([m.values for _, m in rows], dtype=float).reshape(len(rows), shape[2])
    ks = np.array([k for k, _ in rows])
    ms = [m for _, m in rows]
    return Series(ms[0].kind, ms[0].agent, np.asarray(r.log, dtype=np.int64)[ks],
                  np.asarray(r.pub, dtype=np.int64)[ks],
                  np.array([m.seq for m in ms], dtype=np.uint64).astype(np.int64),
                  np.array([m.t_sim for m in ms]), V,
                  np.array([m.flags for m in ms], dtype=np.int64), tags), bad


__all__ = ["TAG_SIZE", "JsonMessage", "Recording", "RecordingError", "Series", "read_recording"]
