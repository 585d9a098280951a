"""Actuator attack signals u^a of (attack_ip) with their schedules.

Every signal is a pure function of scenario time (and of its onset for condition-triggered
attacks), so the simulator and the networked attacker inject the same values at the same
times. Kinds:

* ``sine``: a sin(w t + phase) + offset, the paper's family (Section Sim: a in [10, 20],
  w in [0, 10 pi] drawn at random for agents 1, 2, 4, 5 over t in [2, 5] s);
* ``step``: a; ``ramp``: slope (t - onset), clipped at |a| when a > 0;
* ``random``: bounded random, uniform in [-|a|, |a|], held for ``hold`` seconds (counter-based
  draws from ``seed``, so any process computes the same value);
* ``decaying``: a exp(-rate (t - onset)) sin(w t + phase), the decaying attack of the
  conclusion that keeps passivity and stays undetected.

Schedules: active on [start, stop) (``stop`` may be infinite), or from the first tick at
which the attacked agent's output crosses ``level`` (``when = "output_above"`` or
``"output_below"``) for ``duration`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Array = np.ndarray

KINDS = ("sine", "step", "ramp", "random", "decaying")
WHENS = ("time", "output_above", "output_below")


@dataclass(frozen=True)
class AttackSpec:
    """One attack on one agent (0-based ``agent``)."""

    agent: int
    kind: str = "sine"
    amplitude: float = 10.0
    omega: float = 2 * np.pi
    phase: float = 0.0
    offset: float = 0.0
    slope: float = 1.0
    rate: float = 1.0
    hold: float = 0.1
    seed: int = 0
    start: float = 0.0
    stop: float = float("inf")
    when: str = "time"
    level: float = 0.0
    duration: float = float("inf")
    channels: tuple[int, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown attack kind {self.kind!r}; use one of {KINDS}")
        if self.when not in WHENS:
            raise ValueError(f"unknown attack trigger {self.when!r}; use one of {WHENS}")
        if self.stop < self.start:
            raise ValueError(f"attack stop {self.stop} is before its start {self.start}")

    def signal(self, t: float, onset: float) -> float:
        """Scalar injection at time ``t`` for an attack that became active at ``onset``."""
        a = self.amplitude
        if self.kind == "sine":
            return a * np.sin(self.omega * t + self.phase) + self.offset
        if self.kind == "step":
            return a
        if self.kind == "ramp":
            v = self.slope * (t - onset)
            return float(np.clip(v, -abs(a), abs(a))) if a > 0 else v
        if self.kind == "random":
            return self._random_level(max(int(np.floor((t - onset) / self.hold)), 0))
        return a * np.exp(-self.rate * (t - onset)) * np.sin(self.omega * t + self.phase)

    def signals(self, t: Array, onset: float) -> Array:
        """signal() at every time of ``t`` at once (the same values, vectorised)."""
        t = np.asarray(t, dtype=float)
        a = self.amplitude
        if self.kind == "sine":
            return a * np.sin(self.omega * t + self.phase) + self.offset
        if self.kind == "step":
            return np.full(t.shape, a)
        if self.kind == "ramp":
            v = self.slope * (t - onset)
            return np.clip(v, -abs(a), abs(a)) if a > 0 else v
        if self.kind == "random":
            slots = np.maximum(np.floor((t - onset) / self.hold).astype(np.int64), 0)
            vals = {int(s): self._random_level(int(s)) for s in np.unique(slots)}
            return np.array([vals[int(s)] for s in slots])
        return a * np.exp(-self.rate * (t - onset)) * np.sin(self.omega * t + self.phase)

    def _random_level(self, slot: int) -> float:
        """The level of a random attack in hold slot ``slot``: uniform in [-|a|, |a|] from a
        counter-based draw (seed, agent, slot), the same in every process; the sign of the
        amplitude does not matter for a symmetric interval."""
        a = abs(self.amplitude)
        return float(np.random.default_rng([self.seed, self.agent, slot]).uniform(-a, a))

    def vector(self, t: float, onset: float, p: int) -> Array:
        """The injection on the agent's p actuator channels (all, unless ``channels``)."""
        out = np.zeros(p)
        idx = list(self.channels) if self.channels else list(range(p))
        out[idx] = self.signal(t, onset)
        return out


class AttackSchedule:
    """Decides, tick by tick, which attacks are active and sums their injections.

    Stateful only for condition-triggered attacks, which remember their onset.
    """

    def __init__(self, attacks: list[AttackSpec], n: int, p: int) -> None:
        self.attacks = list(attacks)
        self.n, self.p = n, p
        self.onset: list[float | None] = [
            a.start if a.when == "time" else None for a in self.attacks]

    def window(self, k: int) -> tuple[float, float] | None:
        """(onset, end) of attack k, or None while a condition-triggered one has not fired."""
        a, on = self.attacks[k], self.onset[k]
        if on is None:
            return None
        end = a.stop if a.when == "time" else on + a.duration
        return on, end

    @property
    def time_only(self) -> bool:
        """Whether every attack is scheduled on time alone (no measured condition)."""
        return all(a.when == "time" for a in self.attacks)

    def inject_many(self, t: Array) -> Array:
        """u^a at every time of ``t``, shape (len(t), n, p); only for time-only schedules."""
        if not self.time_only:
            raise ValueError("condition-triggered attacks need the outputs tick by tick")
        t = np.asarray(t, dtype=float)
        ua = np.zeros((len(t), self.n, self.p))
        for a in self.attacks:
            on, end = a.start, a.stop
            mask = (t >= on) & (t < end)
            if not mask.any():
                continue
            vals = np.zeros(len(t))
            vals[mask] = a.signals(t[mask], on)
            idx = list(a.channels) if a.channels else list(range(self.p))
            ua[:, a.agent, idx] += vals[:, None]
        return ua

    def inject(self, t: float, y: Array | None = None) -> Array:
        """u^a of every agent at time t, shape (n, p). ``y`` (n, p) feeds condition triggers."""
        ua = np.zeros((self.n, self.p))
        for k, a in enumerate(self.attacks):
            if self.onset[k] is None and y is not None and t >= a.start:
                yi = float(np.max(y[a.agent])) if a.when == "output_above" else float(
                    np.min(y[a.agent]))
                fired = yi > a.level if a.when == "output_above" else yi < a.level
                if fired:
                    self.onset[k] = t
            w = self.window(k)
            if w is not None and w[0] <= t < w[1]:
                ua[a.agent] += a.vector(t, w[0], self.p)
        return ua
