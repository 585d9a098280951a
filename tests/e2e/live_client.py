"""A minimal client of the Foxglove WebSocket protocol (``foxglove.sdk.v1``), written
against the protocol, not the SDK: what the live-view test and the cost measurement of
README "Open in Foxglove" connect with.

``python -m tests.e2e.live_client ws://HOST:PORT`` subscribes to every channel until the
server closes, then prints the messages received per topic as JSON.
"""

from __future__ import annotations

import asyncio
import json
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

#: The protocol's subprotocol names: foxglove-sdk 0.30 accepts only its own,
#: ``foxglove.sdk.v1``; ``foxglove.websocket.v1`` is the ws-protocol name of older servers.
#: The frames are the same (message data: opcode 1, subscription id, log time, payload).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
#: Binary server message: opcode 1 (message data), subscription id u32, log time u64.
MESSAGE_DATA = struct.Struct("<BIQ")


@dataclass
class Session:
    """What one connection saw: the server's info, its channels, messages per topic."""

    info: dict = field(default_factory=dict)
    subprotocol: str = ""
    channels: dict[str, dict] = field(default_factory=dict)  # topic -> advertised channel
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # (log ns, data)
    _topic_of: dict[int, str] = field(default_factory=dict)  # subscription id -> topic


async def _connect(url: str, timeout_s: float) -> ClientConnection:
    """Connect, retrying while the server is not up yet (the recorder starts it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def _subscribe(ws: ClientConnection, s: Session, channels: list[dict],
                     wanted: Callable[[str], bool]) -> None:
    subs = []
    for ch in channels:
        s.channels[ch["topic"]] = ch
        if wanted(ch["topic"]):
            sid = len(s._topic_of) + 1
            s._topic_of[sid] = ch["topic"]
            s.messages.setdefault(ch["topic"], [])
            subs.append({"id": sid, "channelId": ch["id"]})
    if subs:
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


async def watch(url: str, wanted: Callable[[str], bool], *, connect_timeout_s: float = 120.0,
                done: Callable[[Session], bool] = lambda s: False) -> Session:
    """Subscribe to every advertised topic that ``wanted`` accepts and collect its messages
    until ``done`` says so or the server closes the connection (the run ended)."""
    s = Session()
    ws = await _connect(url, connect_timeout_s)
    s.subprotocol = ws.subprotocol or ""
    try:
        async for frame in ws:
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    s.info = msg
                elif msg["op"] == "advertise":
                    await _subscribe(ws, s, msg["channels"], wanted)
            elif frame[0] == 1:
                _, sid, log_ns = MESSAGE_DATA.unpack_from(frame)
                s.messages[s._topic_of[sid]].append((log_ns, bytes(frame[MESSAGE_DATA.size:])))
            if done(s):
                break
    except ConnectionClosed:
        pass
    finally:
        await ws.close()
    return s


def main(url: str) -> None:
    s = asyncio.run(watch(url, lambda topic: True))
    print(json.dumps({t: len(m) for t, m in sorted(s.messages.items())}))


if __name__ == "__main__":
    main(sys.argv[1])
