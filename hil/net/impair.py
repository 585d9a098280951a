"""The link impairment model: what the medium does to one message. Pure: no I/O, no clock.

Given a message's arrival time at the receiving end of a link and its size, ``LinkModel``
decides its fate: dropped, or released once or more (a duplicate), each copy at its own
release time. The receiving node runs it in a delay line (hil.nodes.link); netem is absent
on the development kernel, so every impairment is emulated in user space. The stages, in
the order a message meets them:

1. **random loss**: dropped with probability ``loss``, independently of the others;
2. **burst loss** (Gilbert-Elliott): a two-state Markov chain stepped once per message,
   good -> bad with probability ``p``, bad -> good with ``r``; in the bad state a message
   is dropped with probability ``loss_bad``. Its stationary share of bad messages is
   p / (p + r), so its stationary loss is p / (p + r) * loss_bad, and the loss of both
   stages together is ``loss + (1 - loss) p / (p + r) loss_bad`` (``expected_loss``);
3. **bandwidth** (bytes/s): a single-server FIFO bottleneck: a message starts its
   transmission when the link is free (``busy_until``), takes size / bandwidth, and is
   dropped (tail drop) when the bytes still queued ahead of it exceed ``queue_bytes``;
4. **delay**: ``latency + J``, J drawn from the jitter distribution, clipped at 0 (a
   message never leaves before it came); independent draws, so jitter may reorder;
5. **reordering**: with probability ``reorder`` a message is held ``reorder_ms`` more, so
   the ones that come within that time overtake it;
6. **duplication**: with probability ``duplicate`` a second copy is released, with its
   own delay draw (stage 4).

Jitter distributions (all in ms, added to ``latency_ms``; medians are what a receiver's
p50 reads, ``median_delay_ns``):

    uniform      U(low, high)                     median (low + high) / 2
    normal       N(0, std), the sum clipped at 0  median 0 (for latency > 0)
    exponential  Exp(mean)                        median mean ln 2
    pareto       Lomax: scale (U^(-1/shape) - 1)  median scale (2^(1/shape) - 1)
                 (numpy's ``pareto``; mean scale / (shape - 1), shape > 1)

Each link has its own generator, seeded from the scenario's seed and the link's name
(``link_rng``): the fate of the k-th message of a link is the same in every run of the
same scenario and seed, whatever the other links do.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

#: Causes of a drop, in the order of the stages (the keys of ``LinkModel.dropped``).
DROP_CAUSES = ("loss", "burst", "queue")


class _JitterCfg(Protocol):
    dist: str


class _BurstCfg(Protocol):
    p: float
    r: float
    loss_bad: float


class _LinkCfg(Protocol):
    """What hil.scenario.schema.LinkCfg provides (a Protocol: no import of the schema)."""

    latency_ms: float
    jitter: _JitterCfg | None
    loss: float
    burst: _BurstCfg | None
    duplicate: float
    reorder: float
    reorder_ms: float
    bandwidth: float | None
    queue_bytes: int | None


@dataclass(frozen=True)
class Jitter:
    """A named jitter distribution with its parameters (ms)."""

    dist: str = "none"
    a: float = 0.0  # uniform: low; normal: std; exponential: mean; pareto: scale
    b: float = 0.0  # uniform: high; pareto: shape

    @classmethod
    def of(cls, cfg: _JitterCfg | None) -> Jitter:
        if cfg is None:
            return cls()
        d = cfg.dist
        if d == "uniform":
            return cls(d, cfg.low_ms, cfg.high_ms)  # type: ignore[attr-defined]
        if d == "normal":
            return cls(d, cfg.std_ms)  # type: ignore[attr-defined]
        if d == "exponential":
            return cls(d, cfg.mean_ms)  # type: ignore[attr-defined]
        if d == "pareto":
            return cls(d, cfg.scale_ms, cfg.shape)  # type: ignore[attr-defined]
        raise ValueError(f"unknown jitter distribution {d!r}")

    def draw_ms(self, rng: np.random.Generator) -> float:
        d = self.dist
        if d == "none":
            return 0.0
        if d == "uniform":
            return float(rng.uniform(self.a, self.b))
        if d == "normal":
            return float(rng.normal(0.0, self.a))
        if d == "exponential":
            return float(rng.exponential(self.a))
        return float(self.a * rng.pareto(self.b))

    def median_ms(self) -> float:
        return {"none": 0.0, "uniform": (self.a + self.b) / 2, "normal": 0.0,
                "exponential": self.a * math.log(2),
                "pareto": self.a * (2 ** (1 / self.b) - 1) if self.b else 0.0}[self.dist]

    def mean_ms(self) -> float:
        return {"none": 0.0, "uniform": (self.a + self.b) / 2, "normal": 0.0,
                "exponential": self.a,
                "pareto": self.a / (self.b - 1) if self.b > 1 else math.inf}[self.dist]

    def var_ms2(self) -> float:
        a, b = self.a, self.b
        if self.dist == "uniform":
            return (b - a) ** 2 / 12
        if self.dist == "normal":
            return a * a
        if self.dist == "exponential":
            return a * a
        if self.dist == "pareto":
            return a * a * b / ((b - 1) ** 2 * (b - 2)) if b > 2 else math.inf
        return 0.0


@dataclass(frozen=True)
class LinkSpec:
    """One link's impairments, in the model's units (ns, probabilities, bytes/s)."""

    latency_ns: int = 0
    jitter: Jitter = Jitter()
    loss: float = 0.0
    burst_p: float = 0.0
    burst_r: float = 1.0
    burst_loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_ns: int = 0
    bandwidth: float | None = None
    queue_bytes: int | None = None

    @classmethod
    def of(cls, cfg: _LinkCfg) -> LinkSpec:
        b = cfg.burst
        return cls(latency_ns=round(cfg.latency_ms * 1e6), jitter=Jitter.of(cfg.jitter),
                   loss=cfg.loss, burst_p=b.p if b else 0.0, burst_r=b.r if b else 1.0,
                   burst_loss=b.loss_bad if b else 0.0, duplicate=cfg.duplicate,
                   reorder=cfg.reorder, reorder_ns=round(cfg.reorder_ms * 1e6),
                   bandwidth=cfg.bandwidth, queue_bytes=cfg.queue_bytes)

    @property
    def identity(self) -> bool:
        """Whether the link leaves every message as it is (no delay line needed)."""
        return self == LinkSpec()

    def expected_loss(self) -> float:
        """Stationary loss ratio of stages 1 and 2 (queue drops depend on the traffic)."""
        bad = self.burst_p / (self.burst_p + self.burst_r) if self.burst_p else 0.0
        return self.loss + (1 - self.loss) * bad * self.burst_loss

    def median_delay_ns(self) -> float:
        """The median added delay without queueing or reordering: latency + jitter's
        median (exact for every distribution above while latency > 0 or J >= 0)."""
        return self.latency_ns + self.jitter.median_ms() * 1e6

    def stated_delay_ns(self) -> float:
        """The delay the link's own statement allows a message: latency + jitter's mean
        + 3 standard deviations, + the reordering hold when it reorders. Later than this
        is not the link as the scenario describes it (hil.core.timing_alarm counts it)."""
        j = self.jitter
        return (self.latency_ns + (j.mean_ms() + 3.0 * math.sqrt(j.var_ms2())) * 1e6
                + (self.reorder_ns if self.reorder > 0 else 0))

    def describe(self) -> dict[str, object]:
        return {"latency_ms": self.latency_ns / 1e6, "jitter": self.jitter.dist,
                "median_ms": self.median_delay_ns() / 1e6, "loss": self.expected_loss(),
                "duplicate": self.duplicate, "reorder": self.reorder,
                "bandwidth": self.bandwidth}


def link_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of link ``name`` (e.g. ``sensor/3``) in a run of scenario seed
    ``seed``: a stable hash of the name (crc32, not Python's salted hash)."""
    return np.random.default_rng([seed % 2**64, zlib.crc32(name.encode())])


@dataclass
class LinkModel:
    """The state of one link (Gilbert-Elliott state, the bottleneck's queue) and its
    counters; ``fate`` is called once per arriving message, in arrival order."""

    spec: LinkSpec
    rng: np.random.Generator
    bad: bool = False
    busy_until_ns: int = 0
    arrived: int = 0
    released: int = 0
    duplicated: int = 0
    reordered: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_CAUSES, 0))

    def _lost(self) -> str | None:
        s, rng = self.spec, self.rng
        if s.burst_p:  # step the chain first: the state is that of this message
            self.bad = rng.random() >= s.burst_r if self.bad else rng.random() < s.burst_p
        if s.loss and rng.random() < s.loss:
            return "loss"
        if self.bad and rng.random() < s.burst_loss:
            return "burst"
        return None

    def _queued(self, arrival_ns: int, size: int) -> int | None:
        """When the message leaves the bottleneck; None if the queue is full."""
        s = self.spec
        if not s.bandwidth:
            return arrival_ns
        start = max(arrival_ns, self.busy_until_ns)
        if s.queue_bytes is not None and (start - arrival_ns) * s.bandwidth / 1e9 > s.queue_bytes:
            return None
        self.busy_until_ns = start + round(size * 1e9 / s.bandwidth)
        return self.busy_until_ns

    def _delay_ns(self) -> int:
        s = self.spec
        d = s.latency_ns + round(s.jitter.draw_ms(self.rng) * 1e6)
        if s.reorder and self.rng.random() < s.reorder:
            self.reordered += 1
            d += s.reorder_ns
        return max(d, 0)

    def fate(self, arrival_ns: int, size: int) -> tuple[int, ...]:
        """Release times (ns) of a message that arrived at ``arrival_ns``: () when it is
        dropped, two when it is duplicated; never earlier than its arrival."""
        self.arrived += 1
        cause = self._lost()
        out = None if cause else self._queued(arrival_ns, size)
        if out is None:
            self.dropped[cause or "queue"] += 1
            return ()
        times = [out + self._delay_ns()]
        if self.spec.duplicate and self.rng.random() < self.spec.duplicate:
            self.duplicated += 1
            times.append(out + self._delay_ns())
        self.released += len(times)
        return tuple(times)

    def counters(self) -> dict[str, object]:
        return {"arrived": self.arrived, "released": self.released,
                "dropped": dict(self.dropped), "duplicated": self.duplicated,
                "reordered": self.reordered}
