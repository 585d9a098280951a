"""The event-triggered observer (observer).

d/dt xhat = A xhat + B (u + uahat) + H (y - yhat + e), yhat = C xhat, with y - yhat + e =
ybar - yhat (DESIGN note 1): only the last authenticated measurement ybar is needed. The
inputs (u + uahat, ybar) are held over a tick, so the observer is stepped by the exact ZOH
pair of (A - HC, [B, H]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.batch import pad_stack
from hil.core.jit import jit, mv, mv_add
from hil.core.model import AgentModel, zoh

Array = np.ndarray


@jit
def observer_derivative(A, B, H, xhat, u_obs, innovation, out):
    """Right side of (observer): A xhat + B u_obs + H (ybar - yhat), for every agent."""
    mv(A, xhat, out)
    mv_add(B, u_obs, out)
    mv_add(H, innovation, out)


@jit
def observer_step(Ad, Bu, By, xhat, u_obs, ybar):
    """xhat <- Ad xhat + Bu u_obs + By ybar, in place (exact ZOH of (observer))."""
    tmp = np.empty_like(xhat)
    mv(Ad, xhat, tmp)
    mv_add(Bu, u_obs, tmp)
    mv_add(By, ybar, tmp)
    xhat[:, :] = tmp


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

    def params(self) -> tuple:
        return (self.A, self.B, self.H, self.C, self.Ad, self.Bu, self.By)

    def output(self) -> Array:
        """yhat = C xhat."""
        y = np.empty((self.xhat.shape[0], self.P))
        mv(self.C, self.xhat, y)
        return y

    def derivative(self, u_obs: Array, innovation: Array) -> Array:
        """Right side of (observer) at the current state, with u_obs = u + uahat."""
        out = np.empty_like(self.xhat)
        observer_derivative(self.A, self.B, self.H, self.xhat, _c(u_obs), _c(innovation), out)
        return out

    def step(self, u_obs: Array, ybar: Array) -> None:
        """Advance one tick holding u_obs = u + uahat and ybar."""
        observer_step(self.Ad, self.Bu, self.By, self.xhat, _c(u_obs), _c(ybar))


def _c(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=float)
