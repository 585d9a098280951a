"""The run's own Zenoh router process (``python -m hil.net.router``), when no ``--connect``
joins an existing one."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

from hil.runtime.failure import RunFailedError
from hil.runtime.procs import POLL_S, Child

ROUTER_READY_S = 15.0


def local_endpoint(listen: str) -> str:
    """Where a process on this host connects to a router listening on ``listen``."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(f"/{wildcard}:", "/127.0.0.1:")
    return listen


def start_router(listen: str, options: list[str], log: Path, check_stop: Callable[[], None],
                 lowlatency: bool = False, realtime: bool = False) -> Child:
    """Start the router on ``listen`` and wait until it says it listens."""
    router = Child("router", [sys.executable, "-m", "hil.net.router", "--listen", listen,
                              *([] if lowlatency else ["--no-lowlatency"]),
                              *(["--realtime"] if realtime else []), *options], log)
    router.start()
    deadline = time.monotonic() + ROUTER_READY_S
    while "listening" not in router.tail(3):
        if router.poll() is not None or time.monotonic() > deadline:
            raise RunFailedError(f"the Zenoh router on {listen} did not start: "
                                 f"{router.tail(3) or 'no output'}")
        check_stop()
        time.sleep(POLL_S)
    return router
