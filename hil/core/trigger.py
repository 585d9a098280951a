"""The per-agent dynamic event trigger: auxiliary variable (aux) and condition (event_cond).

Reading of the paper: (event_cond) is an equality in continuous time, i.e. an event fires
when (gamma + d c2) ||e||^2 reaches d c1 eta + Omega. Sampled at the tick, it fires at the
first tick where the left side is >= the right side; then ybar <- y and e = 0. Between
ticks ||e||^2 is held, so (aux) is integrated exactly:
eta <- exp(-c1 dt) eta + c2 ||e||^2 (1 - exp(-c1 dt)) / c1. The condition uses only e and
eta, never the observer state (docs/design.md, note 4).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hil.core.jit import jit

Array = np.ndarray


class TriggerParams(NamedTuple):
    """The per-agent constants of (event_cond) and (aux), in trigger_step's order."""

    lhs_gain: Array
    omega: Array
    dc1: Array
    decay: Array
    inflow: Array


@jit
def trigger_step(y, ybar, eta, primed, lhs_gain, omega, dc1, decay, inflow, fired):
    """One tick of (event_cond) and (aux) for every agent, in place; ``fired`` is set."""
    n, p = y.shape
    for k in range(n):
        e2 = 0.0
        for j in range(p):
            d = ybar[k, j] - y[k, j]
            e2 += d * d
        f = (lhs_gain[k] * e2 >= dc1[k] * eta[k] + omega[k]) or not primed[k]
        fired[k] = f
        if f:
            for j in range(p):
                ybar[k, j] = y[k, j]
            primed[k] = True
            e2 = 0.0
        eta[k] = decay[k] * eta[k] + inflow[k] * e2


class EventTrigger:
    """N independent triggers; all constants are arrays of shape (N,)."""

    def __init__(self, gamma: Array, beta_phi2: Array, epsilon: Array, c1: Array, c2: Array,
                 d: Array, dt: float, eta0: Array, p: int) -> None:
        f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
        self.lhs_gain = f(np.asarray(gamma) + np.asarray(d) * np.asarray(c2))
        self.omega = f(np.asarray(epsilon) - np.asarray(beta_phi2))
        self.dc1 = f(np.asarray(d) * np.asarray(c1))
        c1 = np.asarray(c1, dtype=float)
        self.decay = f(np.exp(-c1 * dt))
        self.inflow = f(np.asarray(c2) * (1.0 - self.decay) / c1)
        self.eta = np.array(eta0, dtype=float)
        self.ybar = np.zeros((len(self.omega), p))
        self.primed = np.zeros(len(self.omega), dtype=np.bool_)

    def force(self, mask: Array) -> None:
        """Make the next sample of the agents in ``mask`` fire regardless of (event_cond),
        as a first sample does. An extra event only refreshes ybar: it never weakens the
        condition's guarantee."""
        self.primed[np.asarray(mask, dtype=np.bool_)] = False

    def params(self) -> TriggerParams:
        return TriggerParams(self.lhs_gain, self.omega, self.dc1, self.decay, self.inflow)

    def step(self, y: Array) -> Array:
        """Feed the outputs of one tick; returns the boolean mask of agents that fire.

        The first sample of every agent always fires (there is no ybar yet).
        """
        fired = np.empty(len(self.omega), dtype=np.bool_)
        trigger_step(np.ascontiguousarray(y, dtype=float), self.ybar, self.eta, self.primed,
                     *self.params(), fired)
        return fired


class Heartbeat:
    """When a gateway sends ybar again unchanged although no event fired (hil.nodes.gateway):
    once ``ticks`` samples have passed since the last measurement it sent. Not an event:
    ybar and (event_cond) are untouched; it tells the controller that none is missing."""

    def __init__(self, ticks: int) -> None:
        self.ticks = max(1, int(ticks))
        self.sent: int | None = None  # the sample (seq) of the last measurement sent

    def due(self, seq: int) -> bool:
        return self.sent is not None and seq - self.sent >= self.ticks
