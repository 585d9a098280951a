"""The per-agent dynamic event trigger: auxiliary variable (aux) and condition (event_cond).

Reading of the paper: (event_cond) is an equality in continuous time, i.e. an event fires
when (gamma + d c2) ||e||^2 reaches d c1 eta + Omega. Sampled at the tick, it fires at the
first tick where the left side is >= the right side; then ybar <- y and e = 0. Between
ticks ||e||^2 is held, so (aux) is integrated exactly:
eta <- exp(-c1 dt) eta + c2 ||e||^2 (1 - exp(-c1 dt)) / c1. The condition uses only e and
eta, never the observer state (DESIGN note 4).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


class EventTrigger:
    """N independent triggers; all constants are arrays of shape (N,)."""

    def __init__(self, gamma: Array, beta_phi2: Array, epsilon: Array, c1: Array, c2: Array,
                 d: Array, dt: float, eta0: Array, p: int) -> None:
        self.lhs_gain = np.asarray(gamma) + np.asarray(d) * np.asarray(c2)
        self.omega = np.asarray(epsilon) - np.asarray(beta_phi2)
        self.dc1 = np.asarray(d) * np.asarray(c1)
        c1 = np.asarray(c1, dtype=float)
        self.decay = np.exp(-c1 * dt)
        self.inflow = np.asarray(c2) * (1.0 - self.decay) / c1
        self.eta = np.array(eta0, dtype=float)
        self.ybar = np.zeros((len(self.omega), p))
        self.primed = np.zeros(len(self.omega), dtype=bool)

    def step(self, y: Array) -> Array:
        """Feed the outputs of one tick; returns the boolean mask of agents that fire.

        The first sample of every agent always fires (there is no ybar yet).
        """
        e2 = np.sum((self.ybar - y) ** 2, axis=1)
        fire = (self.lhs_gain * e2 >= self.dc1 * self.eta + self.omega) | ~self.primed
        self.ybar[fire] = y[fire]
        self.primed |= fire
        e2 = np.where(fire, 0.0, e2)
        self.eta = self.decay * self.eta + self.inflow * e2
        return fire
