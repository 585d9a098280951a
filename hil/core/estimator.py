"""The attack estimator (attack_estimate) in a causal, discrete reading.

As printed, (attack_estimate) is implicit: substituting (observer) for d/dt xhat at the same
instant cancels uahat. The reading implemented here is the one that matches the proof of the
Proposition (which writes B u^n): the defense control of step k uses the previous estimate,
u_k = u^n_k - uahat_{k-1} (control_defense_mode), and then

    uahat_k = uahat_{k-1} + pinv(B) H (ybar_k - yhat_k),    one step every t_d,

i.e. d/dt uahat = G_a (ybar - yhat) with G_a = pinv(B) H / t_d. Reading u in
(attack_estimate) as the applied control instead doubles the previous estimate at each step
and diverges. The ESO extension uses the same update with its own gain G_a at every tick.
The estimator runs only in defense mode; elsewhere uahat = 0 (Section Problem).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.batch import matvec

Array = np.ndarray


class AttackEstimator:
    """N estimators. ``G_step[i] = G_a,i * period_i * dt`` is the gain of one step."""

    def __init__(self, G_step: Sequence[Array], period_ticks: Sequence[int]) -> None:
        self.G_step = np.stack([np.atleast_2d(g) for g in G_step])
        self.period = np.asarray(period_ticks, dtype=np.int64)
        n, p = self.G_step.shape[0], self.G_step.shape[1]
        self.uahat = np.zeros((n, p))
        self.ticks = np.zeros(n, dtype=np.int64)

    def reset(self, mask: Array) -> None:
        """Switch the estimator off (uahat = 0) for the agents in ``mask``."""
        self.uahat[mask] = 0.0
        self.ticks[mask] = 0

    def step(self, innovation: Array, active: Array) -> None:
        """One tick: agents in ``active`` whose period has come take an estimator step."""
        due = active & (self.ticks % self.period == 0)
        if due.any():
            self.uahat[due] += matvec(self.G_step[due], innovation[due])
        self.ticks = np.where(active, self.ticks + 1, 0)
