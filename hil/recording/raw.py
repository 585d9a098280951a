"""A recording's payloads as stored, with their times: what a replay puts back on the bus
and what a rerun feeds its controllers (hil.recording.reader decodes into columns instead,
and drops what does not decode; these keep every byte)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hil.recording.reader import READ_ERRORS, RecordingError, _Raw, _read_indexed, _read_stream

__all__ = ["RawRecording", "read_raw"]


@dataclass
class RawRecording:
    """Every channel's messages as stored (bytes and times), the metadata and attachments."""

    path: str
    channels: dict[str, _Raw]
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
    raw: dict[str, _Raw] = {}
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
