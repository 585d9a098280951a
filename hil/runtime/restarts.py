"""The restart policy: a local node that dies, ends early, or freezes (its liveliness lapses
while its process runs: the token lapses after the scenario's ``network.lease_s``) is named
with its pid. If ``network.restart`` lists its kind and it has restarts left
(``max_restarts``), it is killed if frozen and started afresh, said in the progress output,
and counted; the new process joins the running run from the repeated start message and must
be live within ``live_timeout_s``. Otherwise it fails the run (RunFailedError)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from hil.runtime.failure import RunFailedError
from hil.runtime.liveness import LivenessWatch
from hil.runtime.procs import Child
from hil.scenario.schema import NetworkCfg

#: A node that ends within this margin of the run's end has finished, not died.
END_MARGIN_S = 0.5
#: A node that dies with less than this left of the run is not restarted (it would not be
#: up before the end): its death fails the run as without a restart policy.
RESTART_MIN_LEFT_S = 1.0


def may_restart(net: NetworkCfg, name: str, restarts: int, now: float, t_end: float) -> bool:
    """Whether node ``name``, restarted ``restarts`` times so far, gets another process."""
    return (name.split("-")[0] in net.restart and restarts < net.max_restarts
            and now < t_end - RESTART_MIN_LEFT_S)


class RestartPolicy:
    """Watches the local children for deaths and freezes, and restarts or fails the run."""

    def __init__(self, net: NetworkCfg, live_timeout_s: float, watch: LivenessWatch,
                 say: Callable[[str], None]) -> None:
        self.net, self.live_timeout_s, self.watch, self.say = net, live_timeout_s, watch, say
        #: restarted node -> monotonic deadline for its new process to be live
        self.rejoining: dict[str, float] = {}

    def check_children(self, children: Sequence[Child], t_end: float | None) -> None:
        """Fail the run when a local node has died (or ended before the run's end)."""
        for c in children:
            code = c.poll()
            if code is None:
                continue
            early = t_end is None or time.time() < t_end - END_MARGIN_S
            if code != 0 or (early and c.name != "recorder"):
                when = "before the start" if t_end is None else "during the run"
                what = f"node {c.name} (pid {c.pid}) exited with status {code} {when}"
                if t_end is not None and self._may(c, t_end):
                    self.restart(c, what)
                    continue
                raise RunFailedError(what + (f":\n{c.tail()}" if c.tail() else ""))

    def check_frozen(self, children: Sequence[Child], t0_s: float, end: float) -> None:
        """A local node whose liveliness lapsed while its process runs is frozen (or cut
        off from the router); a restarted one must be live again in time."""
        for c in children:
            name = c.name
            if name in self.rejoining:
                self._check_rejoin(c)
                continue
            lost = self.watch.lost.get(name)
            if lost is None or name in self.watch.live or lost >= end - END_MARGIN_S \
                    or not c.running():
                continue
            what = (f"node {name} (pid {c.pid}) is frozen or cut off: its liveliness lapsed "
                    f"at t = {lost - t0_s:.2f} s while its process runs "
                    f"(lease {self.net.lease_s:g} s)")
            if not self._may(c, end):
                raise RunFailedError(what)
            self.restart(c, what)

    def _check_rejoin(self, c: Child) -> None:
        if c.name in self.watch.live:
            del self.rejoining[c.name]
            self.say(f"node {c.name} (pid {c.pid}) is live again, "
                     f"{time.time() - c.started_at:.1f} s after its restart")
        elif time.monotonic() > self.rejoining[c.name]:
            raise RunFailedError(f"node {c.name} (pid {c.pid}) was restarted but is not live "
                                 f"after {self.live_timeout_s:g} s")

    def _may(self, c: Child, t_end: float) -> bool:
        return may_restart(self.net, c.name, c.restarts, time.time(), t_end)

    def restart(self, c: Child, what: str) -> None:
        """Replace a dead or frozen node by a fresh process."""
        self.watch.forget(c.name, c.pid)
        c.restart()
        self.rejoining[c.name] = time.monotonic() + self.live_timeout_s
        self.say(f"{what}: restarted it as pid {c.pid} (restart {c.restarts} of "
                 f"{self.net.max_restarts})")
