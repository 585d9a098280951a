"""The attack estimator (attack_estimate) in a causal, discrete reading, one step per tick.

As printed, (attack_estimate) is implicit: substituting (observer) for d/dt xhat at the same
instant cancels uahat. The reading implemented here is the one that matches the proof of the
Proposition (which writes B u^n): the defense control of tick k uses the previous estimate,
u_k = u^n_k - uahat_{k-1} (control_defense_mode), and then

    uahat_k = uahat_{k-1} + B^+ H (ybar_k - yhat_k),

one step every t_d. The estimator steps at the tick, so t_d is the tick period: a scenario
whose t_d differs is redesigned at the tick (``hil check`` says so), never run with a hidden
dt / t_d scaling of the gain. Reading u in (attack_estimate) as the applied control instead
doubles the previous estimate at each step and diverges. The ESO extension uses the same
update with its own gain G. The estimator runs only in defense mode; elsewhere uahat = 0
(Section Problem).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.jit import jit

Array = np.ndarray


@jit
def estimator_step(G, uahat, innovation, active):
    """One tick: the agents in ``active`` add G (ybar - yhat) to their estimate, in place."""
    n, p = uahat.shape
    for k in range(n):
        if active[k]:
            for i in range(p):
                s = 0.0
                for j in range(p):
                    s += G[k, i, j] * innovation[k, j]
                uahat[k, i] += s


@jit
def estimator_reset(uahat, mask):
    for k in range(uahat.shape[0]):
        if mask[k]:
            uahat[k, :] = 0.0


class AttackEstimator:
    """N estimators; ``G[i]`` is agent i's gain of one step (p x p)."""

    def __init__(self, G: Sequence[Array]) -> None:
        self.G = np.ascontiguousarray(np.stack([np.atleast_2d(g) for g in G]), dtype=float)
        n, p = self.G.shape[0], self.G.shape[1]
        self.uahat = np.zeros((n, p))

    def reset(self, mask: Array) -> None:
        """Switch the estimator off (uahat = 0) for the agents in ``mask``."""
        estimator_reset(self.uahat, np.asarray(mask, dtype=np.bool_))

    def step(self, innovation: Array, active: Array) -> None:
        """One tick: agents in ``active`` take an estimator step."""
        estimator_step(self.G, self.uahat, np.ascontiguousarray(innovation, dtype=float),
                       np.asarray(active, dtype=np.bool_))
