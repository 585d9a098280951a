"""The plant side of (model_complete): exact zero-order-hold stepping of x' = A x + B u^c."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.batch import matvec, pad_stack, pad_vectors
from hil.core.model import AgentModel, zoh

Array = np.ndarray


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
        return matvec(self.C, self.x)

    def step(self, uc: Array) -> None:
        """Advance one tick with the compromised input u^c = u + u^a of (attack_ip)."""
        self.x = matvec(self.Ad, self.x) + matvec(self.Bd, uc)
