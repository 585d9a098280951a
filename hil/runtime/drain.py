"""The end of a run's recording: the recorder ends by itself once its backlog is written
(quiet after the end); it is asked to stop (SIGTERM: write what it has) only if that takes
longer than ``RECORDER_DRAIN_S``."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

from hil.runtime.failure import RunFailedError
from hil.runtime.procs import POLL_S, Child

#: How long the recorder may take to write its backlog after the run's end.
RECORDER_DRAIN_S = 60.0
#: After SIGTERM, how long it may take to write what it has.
RECORDER_TERM_S = 15.0


def drain_recorder(rec: Child, check_stop: Callable[[], None]) -> None:
    """Wait for the recorder to finish (see the module docstring); a failure is raised."""
    deadline = time.monotonic() + RECORDER_DRAIN_S
    while rec.running() and time.monotonic() < deadline:
        check_stop()
        time.sleep(POLL_S)
    if rec.running():
        rec.signal(signal.SIGTERM)
        while rec.running() and time.monotonic() < deadline + RECORDER_TERM_S:
            time.sleep(POLL_S)
    if rec.poll() not in (0, None):
        raise RunFailedError(f"the recorder exited with status {rec.poll()}:\n{rec.tail()}")
