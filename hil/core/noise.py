"""Sensor noise and quantisation: what the gateway reads instead of y (an extension: the
paper assumes exact measurements).

The reading of agent i at tick k is ``Q(y_k + w_k)``: ``w_k`` a bounded noise, each
component ``|w_kj| <= bound`` (``uniform`` on [-bound, bound], or ``gaussian``: a Gaussian
of deviation ``sigma`` truncated at +/- bound), and ``Q`` rounding each component to a
multiple of ``quantum`` (error at most quantum / 2). So the reading's error is bounded in
norm by ``measurement_bound = sqrt(p) (bound + quantum / 2)``: it enters the observer
exactly where the trigger's event error does, and every attack-free bound of the design
carries it (hil.core.design).

The noise is a function of (seed, agent, tick) alone, drawn in blocks of ``BLOCK`` ticks
from a generator seeded with (seed, agent, block): the simulator and the plant node read
the same values, also after a restart or a skipped tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, ndtri

Array = np.ndarray
BLOCK = 1024
#: a constant of the noise's seed, so no other stream of the run shares it
STREAM = 0x5E_25_02


@dataclass(frozen=True)
class SensorNoise:
    """One agent's sensor: ``kind`` "none", "uniform" or "gaussian"; ``bound`` per
    component; ``sigma`` of the gaussian (None: bound / 3); ``quantum`` (0: none)."""

    kind: str = "none"
    bound: float = 0.0
    sigma: float | None = None
    quantum: float = 0.0

    @property
    def noisy(self) -> bool:
        """Whether the sensor adds noise (quantisation aside)."""
        return self.kind != "none" and self.bound > 0.0

    @property
    def exact(self) -> bool:
        return not self.noisy and self.quantum == 0.0

    def measurement_bound(self, p: int) -> float:
        """The largest ||Q(y + w) - y|| over every y: sqrt(p) (bound + quantum / 2)."""
        return float(np.sqrt(p) * ((self.bound if self.noisy else 0.0) + self.quantum / 2.0))

    def values(self, u: Array) -> Array:
        """Noise samples from uniforms ``u`` in [0, 1) (inverse CDF: no rejection, so a
        block of draws is the same whichever way it is cut)."""
        b = self.bound
        if not self.noisy:
            return np.zeros_like(u)
        if self.kind == "uniform":
            return b * (2.0 * u - 1.0)
        s = self.sigma if self.sigma is not None else b / 3.0
        lo = ndtr(-b / s)
        return np.clip(s * ndtri(lo + u * (1.0 - 2.0 * lo)), -b, b)


def quantise(y: Array, quantum: float) -> Array:
    """Each component rounded to the nearest multiple of ``quantum``, halves up (unchanged
    for 0); the simulator's compiled loop rounds the same way."""
    return y if quantum == 0.0 else quantum * np.floor(y / quantum + 0.5)


def noise_block(noise: SensorNoise, seed: int, agent: int, block: int, p: int) -> Array:
    """The noise of ticks block*BLOCK .. (block+1)*BLOCK - 1 of one agent (0-based), (BLOCK, p)."""
    rng = np.random.default_rng([STREAM, seed & 0xFFFFFFFF, agent, block])
    return noise.values(rng.random((BLOCK, p)))


class SensorReader:
    """One agent's readings by tick (the plant node's sensor; the simulator draws the same
    values through ``noise_rows``)."""

    def __init__(self, noise: SensorNoise, seed: int, agent: int, p: int) -> None:
        self.noise, self.seed, self.agent, self.p = noise, seed, agent, p
        self._block = -1
        self._rows = np.zeros((BLOCK, p))

    def read(self, k: int, y: Array) -> Array:
        """The reading of tick k of output y."""
        if self.noise.exact:
            return y
        b = k // BLOCK
        if b != self._block:
            self._rows, self._block = noise_block(self.noise, self.seed, self.agent, b,
                                                  self.p), b
        return quantise(y + self._rows[k % BLOCK], self.noise.quantum)


def noise_rows(noises: list[SensorNoise], seed: int, k0: int, k1: int, p: int) -> Array:
    """The noise of ticks k0 .. k1 - 1 of every agent, (k1 - k0, n, p)."""
    out = np.zeros((k1 - k0, len(noises), p))
    for i, nz in enumerate(noises):
        if not nz.noisy:
            continue
        for b in range(k0 // BLOCK, (k1 - 1) // BLOCK + 1):
            rows = noise_block(nz, seed, i, b, p)
            lo, hi = max(k0, b * BLOCK), min(k1, (b + 1) * BLOCK)
            out[lo - k0: hi - k0, i] = rows[lo - b * BLOCK: hi - b * BLOCK]
    return out
