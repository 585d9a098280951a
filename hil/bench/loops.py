"""Loops that several suites time: the per-agent Python loop and a paced loop.

``PerAgentLoop`` is the naive implementation and also the networked node's code path: the
same core objects as the simulator, built with ``hil.scenario.assemble`` for one agent at a
time (N = 1 each), stepped in a Python loop over agents. Each agent's consensus input uses
only its neighbours' yhat, as a controller node receives them. The data flow of one tick is
the simulator's (hil.sim.engine), so the trajectories agree to rounding: the only
difference is the order in which the consensus sum adds its terms.

``paced`` runs a step function at absolute deadlines t0 + k dt, the way a plant node is
paced, and measures how late each tick starts and how many miss their deadline.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from hil.bench.common import no_gc, percentile
from hil.core.attacks import AttackSchedule
from hil.core.controller import Consensus
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray


class PerAgentLoop:
    """N single-agent plants, triggers, controllers and attack schedules in a Python loop."""

    def __init__(self, sc: Scenario, attacks: bool = True, defense: bool = True) -> None:
        self.sc = sc
        self.K = sc.cfg.control.K
        L = sc.graph.laplacian
        self.plants = [assemble.plants(sc, [i]) for i in range(sc.n)]
        self.triggers = [assemble.triggers(sc, [i]) for i in range(sc.n)]
        self.banks = [assemble.controllers(sc, [i], defense) for i in range(sc.n)]
        used = sc.attacks if attacks else []
        self.schedules = [AttackSchedule([replace(a, agent=0) for a in used if a.agent == i],
                                         1, sc.p) for i in range(sc.n)]
        # Agent i's consensus law reads row i of L_s: itself and the agents it listens to.
        self.consensus = [Consensus(self.K, L[i:i + 1]) for i in range(sc.n)]

    def step(self, k: int) -> None:
        """One tick of every agent, in the simulator's order (see hil.sim.engine)."""
        t = k * self.sc.dt
        yhat = np.concatenate([b.observer.output() for b in self.banks])
        for i in range(self.sc.n):
            plant, trig, bank = self.plants[i], self.triggers[i], self.banks[i]
            y = plant.output()
            trig.step(y)
            un = self.consensus[i].apply(yhat)
            u = bank.step(trig.ybar, un).u
            plant.step(u + self.schedules[i].inject(t, y))

    def run(self, ticks: int) -> None:
        for k in range(ticks):
            self.step(k)

    def states(self) -> list[Array]:
        """Each agent's plant state (its own m entries)."""
        return [p.x[0] for p in self.plants]


@dataclass(frozen=True)
class PaceStats:
    """Timing of a paced run, in seconds.

    A miss is a tick that started more than a period late (hil.nodes.stats.NodeStats counts
    deadline misses the same way, so these figures compare with a node's health); an
    overrun is a tick whose work ended after the next tick's deadline.
    """

    ticks: int
    period: float
    lateness_p50: float
    lateness_p99: float
    lateness_max: float
    work_p50: float
    misses: int
    overruns: int
    pacer: str

    @property
    def miss_fraction(self) -> float:
        return self.misses / max(1, self.ticks)


def _waiter(period_ns: int, spin_ns: int) -> tuple[Callable[[int], int], str]:
    """wait(k) -> lateness ns for tick k, and the pacer's name.

    The plant node's own Pacer (hil.nodes.pacing: timer slack 1 ns, sleep, then a short
    spin) when it exists, so the figures are a plant's; else a plain sleep until the
    deadline. Deadlines are absolute: a late tick runs at once, the loop does not drift.
    """
    try:
        from hil.nodes.pacing import Pacer
        from hil.sched import set_timer_slack
    except ImportError:
        t0 = time.time_ns() + 2 * period_ns

        def wait(k: int) -> int:
            due = t0 + k * period_ns
            left = due - time.time_ns()
            if left > 0:
                time.sleep(left / 1e9)
            return max(0, time.time_ns() - due)

        return wait, "time.sleep"
    set_timer_slack(1)
    t0 = time.time_ns() + 2 * period_ns  # after the import: its time must not count as late
    return Pacer(t0, period_ns, spin_ns=spin_ns).wait, f"hil.nodes Pacer, spin {spin_ns // 1000} us"


def paced(step: Callable[[int], None], tick_hz: float, ticks: int,
          spin_us: float = 60.0) -> PaceStats:
    """Run ``step(k)`` at absolute deadlines t0 + k / tick_hz for k < ticks."""
    period_ns = round(1e9 / tick_hz)
    late = np.empty(ticks)
    work = np.empty(ticks)
    overruns = 0
    with no_gc():  # its gc.collect() comes first: it can take longer than many periods
        wait, name = _waiter(period_ns, round(spin_us * 1e3))
        for k in range(ticks):
            late_ns = wait(k)
            start = time.perf_counter_ns()
            step(k)
            took = time.perf_counter_ns() - start
            late[k], work[k] = late_ns / 1e9, took / 1e9
            if late_ns + took > period_ns:
                overruns += 1
    s = sorted(late.tolist())
    period = period_ns / 1e9
    return PaceStats(ticks, period, percentile(s, 0.5), percentile(s, 0.99), s[-1],
                     float(np.median(work)), int(np.sum(late > period)), overruns, name)
