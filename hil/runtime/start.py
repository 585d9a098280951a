"""The start protocol: the leading host (the one running the recorder) sends the start
message once every expected node is live, with t0 = now + ``lead_s``, and repeats it every
``START_REPEAT_S`` for the whole run, so that a late route, and a node restarted mid-run,
still get it; a following host learns t0 from it."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

import zenoh

from hil.net import keyexpr as kx
from hil.nodes.protocol import StartInfo
from hil.runtime.procs import POLL_S

#: The start message is repeated this often for the whole run (restarted nodes join).
START_REPEAT_S = 0.5


class StartProtocol:
    """Sends (leader) or awaits (follower) a run's start message on ``session``."""

    def __init__(self, session: zenoh.Session, run_id: str, check: Callable[[], None],
                 decls: list[object]) -> None:
        """``check`` is called while waiting: it raises to abandon the start (a stop
        request, a node that died). ``decls`` keeps the publisher and subscriber declared
        for as long as the caller keeps it."""
        self.session, self.run_id, self.check, self.decls = session, run_id, check, decls
        self._put: tuple[zenoh.Publisher, bytes] | None = None
        self._last_put = 0.0

    def send(self, start: StartInfo) -> StartInfo:
        """Put ``start`` until its t0 (repeated: a late route still gets it)."""
        pub = self.session.declare_publisher(kx.control_start(self.run_id))
        self.decls.append(pub)
        payload = start.to_json()
        self._put = (pub, payload)
        while time.time_ns() < start.t0_ns:
            pub.put(payload)
            self.check()
            time.sleep(0.1)
        self._last_put = time.monotonic()
        return start

    def repeat(self) -> None:
        """Put the start message again if ``START_REPEAT_S`` has passed (leader only)."""
        if self._put is not None and time.monotonic() - self._last_put >= START_REPEAT_S:
            pub, payload = self._put
            pub.put(payload)
            self._last_put = time.monotonic()

    def await_start(self) -> StartInfo:
        """A follower learns t0 from the leader's start message."""
        got: list[StartInfo] = []

        def on_start(s: zenoh.Sample) -> None:
            with contextlib.suppress(ValueError):
                got.append(StartInfo.from_json(s.payload.to_bytes()))

        self.decls.append(self.session.declare_subscriber(kx.control_start(self.run_id),
                                                          on_start))
        while not got:
            self.check()
            time.sleep(POLL_S)
        return got[0]
