"""The plant side of (model_complete): exact zero-order-hold stepping of x' = A x + B u^c."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.batch import pad_stack, pad_vectors
from hil.core.jit import jit, mv
from hil.core.model import AgentModel, zoh

Array = np.ndarray


@jit
def plant_step(Ad, Bd, x, uc):
    """x <- Ad x + Bd u^c for every agent, in place (u^c held over the tick: exact ZOH)."""
    n, M = x.shape
    P = uc.shape[1]
    tmp = np.empty(M)
    for k in range(n):
        for i in range(M):
            s = 0.0
            for j in range(M):
                s += Ad[k, i, j] * x[k, j]
            for j in range(P):
                s += Bd[k, i, j] * uc[k, j]
            tmp[i] = s
        for i in range(M):
            x[k, i] = tmp[i]


def propagate(model: AgentModel, x: Array, u: Array, duration: float) -> Array:
    """x(t + duration) of one agent from x(t) with u held over the whole interval: the
    exact solution of (model_complete) for a piecewise-constant input (ZOH over one long
    step). Used to carry a plant's state across a gap in its emulation."""
    if duration <= 0.0:
        return np.asarray(x, dtype=float).copy()
    Ad, Bd = zoh(model.A, model.B, duration)
    return Ad @ np.asarray(x, dtype=float) + Bd @ np.asarray(u, dtype=float)


class PlantBank:
    """N plants stepped together; u^c is held constant over each tick (ZOH, exact)."""

    def __init__(self, models: Sequence[AgentModel], dt: float, x0: Sequence[Array]) -> None:
        self.M = max(m.m for m in models)
        self.P = models[0].p
        pairs = [zoh(m.A, m.B, dt) for m in models]
        self.Ad = pad_stack([a for a, _ in pairs], self.M, self.M)
        self.Bd = pad_stack([b for _, b in pairs], self.M, self.P)
        self.C = pad_stack([m.C for m in models], self.P, self.M)
        self.x = pad_vectors(x0, self.M)

    def output(self) -> Array:
        """y = C x, shape (N, p)."""
        y = np.empty((self.x.shape[0], self.P))
        mv(self.C, self.x, y)
        return y

    def step(self, uc: Array) -> None:
        """Advance one tick with the compromised input u^c = u + u^a of (attack_ip)."""
        plant_step(self.Ad, self.Bd, self.x, np.ascontiguousarray(uc, dtype=float))
