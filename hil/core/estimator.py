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

from hil.core.jit import jit

Array = np.ndarray


@jit
def estimator_step(G_step, period, uahat, ticks, innovation, active):
    """One tick: active agents whose period has come add G_step (ybar - yhat), in place."""
    n, p = uahat.shape
    for k in range(n):
        if active[k]:
            if ticks[k] % period[k] == 0:
                for i in range(p):
                    s = 0.0
                    for j in range(p):
                        s += G_step[k, i, j] * innovation[k, j]
                    uahat[k, i] += s
            ticks[k] += 1
        else:
            ticks[k] = 0


@jit
def estimator_reset(uahat, ticks, mask):
    for k in range(uahat.shape[0]):
        if mask[k]:
            uahat[k, :] = 0.0
            ticks[k] = 0


class AttackEstimator:
    """N estimators. ``G_step[i] = G_a,i * period_i * dt`` is the gain of one step."""

    def __init__(self, G_step: Sequence[Array], period_ticks: Sequence[int]) -> None:
        self.G_step = np.ascontiguousarray(np.stack([np.atleast_2d(g) for g in G_step]),
                                           dtype=float)
        self.period = np.asarray(period_ticks, dtype=np.int64)
        n, p = self.G_step.shape[0], self.G_step.shape[1]
        self.uahat = np.zeros((n, p))
        self.ticks = np.zeros(n, dtype=np.int64)

    def reset(self, mask: Array) -> None:
        """Switch the estimator off (uahat = 0) for the agents in ``mask``."""
        estimator_reset(self.uahat, self.ticks, np.asarray(mask, dtype=np.bool_))

    def step(self, innovation: Array, active: Array) -> None:
        """One tick: agents in ``active`` whose period has come take an estimator step."""
        estimator_step(self.G_step, self.period, self.uahat, self.ticks,
                       np.ascontiguousarray(innovation, dtype=float),
                       np.asarray(active, dtype=np.bool_))
