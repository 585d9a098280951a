"""The attack estimators of defense mode: the paper's (attack_estimate) and the ESO.

The paper's estimator, in a causal, discrete reading, one step per tick. As printed,
(attack_estimate) is implicit: substituting (observer) for d/dt xhat at the same instant
cancels uahat. The reading implemented here is the one that matches the proof of the
Proposition (which writes B u^n): the defense control of tick k uses the previous estimate,
u_k = u^n_k - uahat_{k-1} (control_defense_mode), and then

    uahat_k = uahat_{k-1} + B^+ H (ybar_k - yhat_k),

one step every t_d. The estimator steps at the tick, so t_d is the tick period: a scenario
whose t_d differs is redesigned at the tick (``hil check`` says so), never run with a hidden
dt / t_d scaling of the gain. Reading u in (attack_estimate) as the applied control instead
doubles the previous estimate at each step and diverges. It runs only in defense mode;
elsewhere uahat = 0 (Section Problem).

The extension (hil.core.eso), per agent where the design chose it: an extended-state
observer of u^a with its own state z and gain, beside the detector's observer; it runs in
both modes, and its estimate d is the compensation (u_k = u^n_k - d_{k+1}). ``separate``
says which agents use it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.eso import padded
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
    """N estimators; ``G[i]`` is agent i's paper gain of one step (p x p), ``eso[i]`` its
    ESO as (Ad, Bd, C, L) or None (hil.core.eso), M the padded state size."""

    def __init__(self, G: Sequence[Array],
                 eso: Sequence[tuple[Array, Array, Array, Array] | None] | None = None,
                 M: int | None = None) -> None:
        self.G = np.ascontiguousarray(np.stack([np.atleast_2d(g) for g in G]), dtype=float)
        n, p = self.G.shape[0], self.G.shape[1]
        parts = list(eso) if eso is not None else [None] * n
        M = M if M is not None else max([e[0].shape[0] for e in parts if e is not None] or [0])
        self.M = M
        self.Aa, self.Ba, self.La, self.Ca = padded(parts, M, p)
        self.separate = np.array([e is not None for e in parts], dtype=np.bool_)
        self.uahat = np.zeros((n, p))
        #: the ESO's state [x~; d] (padded: d at M..M+p) and the command the plant applies
        #: over this tick (the one sent at the previous)
        self.z = np.zeros((n, M + p))
        self.c_prev = np.zeros((n, p))

    def reset(self, mask: Array) -> None:
        """Switch the estimator off (uahat = 0) for the agents in ``mask``."""
        estimator_reset(self.uahat, np.asarray(mask, dtype=np.bool_))

    def step(self, innovation: Array, active: Array) -> None:
        """One tick: agents in ``active`` take an estimator step."""
        estimator_step(self.G, self.uahat, np.ascontiguousarray(innovation, dtype=float),
                       np.asarray(active, dtype=np.bool_))
