"""The event-triggered observer (observer).

d/dt xhat = A xhat + B (u + uahat) + H (y - yhat + e), yhat = C xhat, with y - yhat + e =
ybar - yhat (DESIGN note 1): only the last authenticated measurement ybar is needed. The
inputs (u + uahat, ybar) are held over a tick, so the observer is stepped by the exact ZOH
pair of (A - HC, [B, H]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.batch import matvec, pad_stack
from hil.core.model import AgentModel, zoh

Array = np.ndarray


class Observer:
    """N observers; state xhat has shape (N, M) (zero-padded)."""

    def __init__(self, models: Sequence[AgentModel], H: Sequence[Array], dt: float) -> None:
        self.M = max(m.m for m in models)
        self.P = models[0].p
        disc = [zoh(m.A - h @ m.C, np.hstack([m.B, h]), dt) for m, h in zip(models, H, strict=True)]
        P = self.P
        self.Ad = pad_stack([a for a, _ in disc], self.M, self.M)
        self.Bu = pad_stack([b[:, :P] for _, b in disc], self.M, P)
        self.By = pad_stack([b[:, P:] for _, b in disc], self.M, P)
        self.A = pad_stack([m.A for m in models], self.M, self.M)
        self.B = pad_stack([m.B for m in models], self.M, P)
        self.C = pad_stack([m.C for m in models], P, self.M)
        self.H = pad_stack(list(H), self.M, P)
        self.xhat = np.zeros((len(models), self.M))

    def output(self) -> Array:
        """yhat = C xhat."""
        return matvec(self.C, self.xhat)

    def derivative(self, u_obs: Array, innovation: Array) -> Array:
        """Right side of (observer) at the current state, with u_obs = u + uahat."""
        return matvec(self.A, self.xhat) + matvec(self.B, u_obs) + matvec(self.H, innovation)

    def step(self, u_obs: Array, ybar: Array) -> None:
        """Advance one tick holding u_obs = u + uahat and ybar."""
        self.xhat = matvec(self.Ad, self.xhat) + matvec(self.Bu, u_obs) + matvec(self.By, ybar)
