"""The event-triggered observer (observer), sampled exactly at the tick.

d/dt xhat = A xhat + B (u + uahat) + H (y - yhat + e), yhat = C xhat, with y - yhat + e =
ybar - yhat (docs/design.md, note 1): only the last authenticated measurement ybar is
needed. Reading for the sampled loop: the controller computes the innovation
r_k = ybar_k - C xhat_k once per tick and holds it, with u + uahat, over the tick; the
observer is then stepped exactly (ZOH of (A, [B, H])):

    xhat_{k+1} = Ad xhat_k + Bd (u_k + uahat_{k-1}) + Hd r_k,   Hd = Gd H,

the plant's own discretisation, which makes the estimation error dynamics exact and free of
the plant's state (hil.core.loop). The earlier reading, r evolving inside the tick (ZOH of
(A - HC, [B, H])), leaves a term (Ad - e^{(A-HC)dt} - Hd' C) x_k that grows with ||H|| dt.

The input the plant applies over tick k is the command computed at tick k - 1: in the
networked loop the controller runs half a period after the plant's tick and its command
reaches the plant for the next one (one tick of computation delay, as in any sampled
controller; the simulator applies the same). So u + uahat in the step above is the previous
tick's observer input, kept in ``u_prev``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from hil.core.batch import pad_stack
from hil.core.jit import jit, mv, mv_add
from hil.core.model import AgentModel, zoh_gramian

Array = np.ndarray


@jit
def observer_step(Ad, Bd, Hd, xhat, u_obs, innovation):
    """xhat <- Ad xhat + Bd u_obs + Hd innovation, in place (the module docstring)."""
    tmp = np.empty_like(xhat)
    mv(Ad, xhat, tmp)
    mv_add(Bd, u_obs, tmp)
    mv_add(Hd, innovation, tmp)
    xhat[:, :] = tmp


class ObserverParams(NamedTuple):
    """The discretised observer of every agent (observer), padded to a common size."""

    Ad: Array
    Bd: Array
    Hd: Array
    C: Array


class Observer:
    """N observers; state xhat has shape (N, M) (zero-padded)."""

    def __init__(self, models: Sequence[AgentModel], H: Sequence[Array], dt: float) -> None:
        self.M = max(m.m for m in models)
        self.P = models[0].p
        disc = [zoh_gramian(m.A, dt) for m in models]
        P = self.P
        self.Ad = pad_stack([a for a, _ in disc], self.M, self.M)
        self.Bd = pad_stack([g @ m.B for (_, g), m in zip(disc, models, strict=True)], self.M, P)
        self.Hd = pad_stack([g @ h for (_, g), h in zip(disc, H, strict=True)], self.M, P)
        self.C = pad_stack([m.C for m in models], P, self.M)
        self.xhat = np.zeros((len(models), self.M))
        #: the observer input of the previous tick: what the plant applies over this one
        self.u_prev = np.zeros((len(models), P))

    def params(self) -> ObserverParams:
        return ObserverParams(self.Ad, self.Bd, self.Hd, self.C)

    def output(self) -> Array:
        """yhat = C xhat."""
        y = np.empty((self.xhat.shape[0], self.P))
        mv(self.C, self.xhat, y)
        return y

    def step(self, u_obs: Array, ybar: Array) -> None:
        """Advance one tick with the innovation ybar - yhat held and the input applied over
        this tick (the previous tick's u + uahat); ``u_obs`` is this tick's, for the next."""
        innovation = np.ascontiguousarray(ybar, dtype=float) - self.output()
        observer_step(self.Ad, self.Bd, self.Hd, self.xhat, self.u_prev, innovation)
        self.u_prev[:] = np.ascontiguousarray(u_obs, dtype=float)
