"""Loops that several suites time: the per-agent Python loop and a paced loop.

``PerAgentLoop`` is the naive implementation and also the networked node's code path: the
same core objects as the simulator, built with ``hil.scenario.assemble`` for one agent at a
time (N = 1 each), stepped in a Python loop over agents. Each agent's consensus input uses
only its neighbours' yhat, as a controller node receives them. The data flow of one tick is
the simulator's (hil.sim.engine), so the trajectories agree to rounding: the only
difference is the order in which the consensus sum adds its terms.

``paced`` runs a step function at absolute deadlines t0 + k dt and measures how late each
tick starts and how many overrun their period, the way a plant node is paced.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from hil.bench.common import no_gc, percentile
from hil.core.attacks import AttackSchedule
from hil.core.controller import consensus_input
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
        # Agent i's inputs: itself and the agents it listens to (non-zero entries of row i).
        self.cols = [np.flatnonzero(L[i]) for i in range(sc.n)]
        self.rows = [L[i:i + 1, c] for i, c in enumerate(self.cols)]

    def step(self, k: int) -> None:
        """One tick of every agent, in the simulator's order (see hil.sim.engine)."""
        t = k * self.sc.dt
        yhat = np.concatenate([b.observer.output() for b in self.banks])
        for i in range(self.sc.n):
            plant, trig, bank = self.plants[i], self.triggers[i], self.banks[i]
            y = plant.output()
            trig.step(y)
            un = consensus_input(self.K, self.rows[i], yhat[self.cols[i]])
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
    """Timing of a paced run, in seconds; a miss is a tick whose work ended after the next
    tick's deadline (it ate into the following period)."""

    ticks: int
    period: float
    lateness_p50: float
    lateness_p99: float
    lateness_max: float
    work_p50: float
    misses: int

    @property
    def miss_fraction(self) -> float:
        return self.misses / max(1, self.ticks)


def paced(step: Callable[[int], None], tick_hz: float, ticks: int,
          clock: Callable[[], float] = time.perf_counter) -> PaceStats:
    """Run ``step(k)`` at t0 + k / tick_hz for k < ticks; sleep, never spin, between ticks.

    Sleeping (not busy-waiting) is what a node on a shared two-core machine must do, so the
    sleep's own overshoot is part of the lateness measured here, as it is in a plant node.
    A late tick runs at once (absolute deadlines: the loop catches up, it does not drift).
    """
    dt = 1.0 / tick_hz
    late = np.empty(ticks)
    work = np.empty(ticks)
    misses = 0
    with no_gc():
        t0 = clock() + 2 * dt
        for k in range(ticks):
            deadline = t0 + k * dt
            wait = deadline - clock()
            if wait > 0:
                time.sleep(wait)
            start = clock()
            step(k)
            end = clock()
            late[k] = start - deadline
            work[k] = end - start
            if end > deadline + dt:
                misses += 1
    s = sorted(late.tolist())
    return PaceStats(ticks, dt, percentile(s, 0.5), percentile(s, 0.99), s[-1],
                     float(np.median(work)), misses)
