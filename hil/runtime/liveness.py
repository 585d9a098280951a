"""What the supervisor knows of the run's nodes from the bus: which are live (their
``node/<name>/alive`` liveliness tokens), when each one's token lapsed, and their latest
health documents (``node/<name>/health``).

Documents and tokens under the run that no node of it can have sent are counted as foreign,
never believed. With the run's health key (hil.net.healthauth) a document is believed only
when its attachment is its tag: anyone else on the bus (outside ``--secure`` anyone can put
on a node's key) has his documents counted as forged per node and ignored, before any of
their content is read, so a forged ``final``, tick count or pid changes nothing here.
Liveness itself comes from the liveliness tokens and the processes, never from health.
"""

from __future__ import annotations

import json
import time
from collections import Counter

import zenoh

from hil.net import keyexpr as kx
from hil.net.healthauth import HealthVerifier, attachment_bytes


def health_doc(key: str, payload: bytes) -> dict | None:
    """A node's health document, or None unless it is a JSON object that names the node
    of the key it came on (``node/<name>/health``)."""
    try:
        node = kx.parse(key).node
        doc = json.loads(payload)
    except (ValueError, RecursionError):
        return None
    if not isinstance(doc, dict) or node is None or doc.get("node") != node:
        return None
    return doc


class LivenessWatch:
    """The run's nodes as the bus shows them; fed by ``on_alive`` and ``on_health``
    (Zenoh callbacks, or a test), read by the supervisor's loops."""

    def __init__(self, verifier: HealthVerifier | None = None) -> None:
        #: the run's health verifier; None: every well-formed document is believed
        self.verifier = verifier
        self.live: set[str] = set()
        #: node -> wall time (s) its token lapsed, while it stays lapsed
        self.lost: dict[str, float] = {}
        #: health documents and liveliness tokens under the run that no node of it sent
        self.foreign: Counter[str] = Counter()
        self.health: dict[str, dict] = {}
        #: node -> the last health document of each of its earlier (dead) processes
        self.previous_health: dict[str, list[dict]] = {}
        self._dead_pids: set[int] = set()

    def on_alive(self, s: zenoh.Sample) -> None:
        try:
            name = kx.parse(str(s.key_expr)).node or ""
        except ValueError:  # a token under the run that no node declares: not ours
            self.foreign["alive"] += 1
            return
        if s.kind == zenoh.SampleKind.PUT:
            self.live.add(name)
            self.lost.pop(name, None)
        else:
            self.live.discard(name)
            self.lost[name] = time.time()

    def on_health(self, s: zenoh.Sample) -> None:
        self.take_health(str(s.key_expr), s.payload.to_bytes(), attachment_bytes(s))

    def forged(self) -> dict[str, int]:
        """node -> health documents that failed authentication (none without a key)."""
        return self.verifier.forged() if self.verifier else {}

    def take_health(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        if self.verifier is not None and not self._authentic(key, payload, attachment):
            return
        doc = health_doc(key, payload)
        if doc is None:
            self.foreign["health"] += 1
        elif doc.get("pid") not in self._dead_pids:
            self.health[doc["node"]] = doc

    def _authentic(self, key: str, payload: bytes, attachment: bytes | None) -> bool:
        """Whether a document's tag verifies (counted under the key's node); a key that
        names no node is foreign."""
        assert self.verifier is not None
        try:
            node = kx.parse(key).node
        except ValueError:
            node = None
        if node is None:
            self.foreign["health"] += 1
            return False
        return self.verifier.check(payload, attachment, node) == "ok"

    def forget(self, name: str, pid: int | None) -> None:
        """A node's process ``pid`` is gone (restarted): keep its last health as previous,
        ignore anything it still sends, and wait for the new process's token."""
        doc = self.health.pop(name, None)
        if doc is not None and doc.get("pid") == pid:
            self.previous_health.setdefault(name, []).append(doc)
        if pid is not None:
            self._dead_pids.add(pid)
        self.live.discard(name)
        self.lost.pop(name, None)

    def subscribe(self, session: zenoh.Session, run_id: str) -> list[object]:
        """Declare the two subscriptions on ``session``; returns the declarations."""
        return [session.liveliness().declare_subscriber(kx.nodes_pattern(run_id, "alive"),
                                                        self.on_alive, history=True),
                session.declare_subscriber(kx.nodes_pattern(run_id, "health"),
                                           self.on_health)]
