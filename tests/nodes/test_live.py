"""The live view's parts without a run: the address, the bind failure, the tee."""

from __future__ import annotations

import asyncio
import io
import socket

import numpy as np
import pytest

from hil.net.address import parse_address, url
from hil.net.codec import NAMED, Kind, decode, encode
from hil.nodes.base import NodeError
from hil.nodes.live import LiveView, LiveWriter, live_writer, run_channels
from hil.recording.writer import RecordingWriter, channel_schema
from tests.e2e.live_client import Session, watch


def test_addresses() -> None:
    assert parse_address("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    assert url("::1", 9000) == "ws://[::1]:9000"
    for bad in ("8765", "host", "host:", ":80", "h:0", "h:65536", "h:x1"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            parse_address(bad)
    with pytest.raises(NodeError, match="--foxglove"):
        live_writer(RecordingWriter(io.BytesIO()), "nope", 5)


def test_a_port_in_use_is_one_line() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(NodeError, match="Address already in use") as exc:
            LiveView("127.0.0.1", port)
    assert "\n" not in str(exc.value)


def test_the_tee_records_and_serves_the_same_bytes() -> None:
    view = LiveView("127.0.0.1", 0)
    buf = io.BytesIO()
    tee = LiveWriter(RecordingWriter(buf), view)
    payload = encode(Kind.Y, 1, 7, 1_000, 0.5, np.array([2.5]))

    async def client() -> Session:
        task = asyncio.create_task(watch(f"ws://127.0.0.1:{view.port}", lambda t: True,
                                         done=lambda s: any(s.messages.values())))
        cid = tee.channel("agent/1/y", Kind.Y)  # advertised to the client already there
        await asyncio.sleep(0.5)  # let it subscribe
        tee.write_raw(cid, payload, 123_456, 1_000, 7)
        return await asyncio.wait_for(task, 10)

    try:
        s = asyncio.run(client())
    finally:
        tee.close()
    name, schema_encoding, data, encoding = channel_schema(Kind.Y)
    ch = s.channels["agent/1/y"]
    assert (ch["schemaName"], ch["schemaEncoding"], ch["encoding"], ch["schema"]) == (
        name, schema_encoding, encoding, data.decode())
    assert s.messages["agent/1/y"] == [(123_456, payload)]
    assert decode(payload).values.tolist() == [2.5]
    assert tee.count == 1 and buf.getvalue()  # recorded as well


def test_a_viewer_there_from_the_start_gets_every_first_message() -> None:
    """The run's channels are advertised before any message, so a client connected at the
    start is subscribed when the first message of each channel comes (one advertised with
    its first message would lose it)."""
    view = LiveView("127.0.0.1", 0)
    channels = run_channels(2)
    view.advertise(channels)
    tee = LiveWriter(RecordingWriter(io.BytesIO()), view)
    wanted = {t for t, k in channels if k is not None}

    async def client() -> Session:
        task = asyncio.create_task(watch(
            f"ws://127.0.0.1:{view.port}", wanted.__contains__,
            done=lambda s: all(s.messages.get(t) for t in wanted)))
        await asyncio.sleep(0.5)  # connected and subscribed, as a viewer opened at start
        for t, k in channels:
            if k is not None:
                vals = np.zeros(len(NAMED.get(k, ())) + 1)
                tee.write_raw(tee.channel(t, k), encode(k, 1, 0, 1, 0.0, vals), 1, 1, 0)
        return await asyncio.wait_for(task, 10)

    try:
        s = asyncio.run(client())
    finally:
        tee.close()
    assert {t for t, _ in channels} <= set(s.channels)  # health channels too, before use
    assert all(len(s.messages[t]) == 1 for t in wanted)  # each channel's very first one
    assert len(wanted) == 2 * 8
