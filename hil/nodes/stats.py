"""Bounded-memory statistics a node keeps about itself and reports as health.

Every tick and every received message adds a sample, for runs of any length, so the
statistics are fixed-size log-linear histograms (HDR-style: 1 us bins up to 1 ms, then
512 bins per octave, a relative resolution of 0.2%, up to 2^32 us, about 70 minutes) with
an exact maximum, not lists of samples: a percentile is exact to 1 us below 1 ms and to
0.2% above, never clipped (a p99 of 0.7 s reads 0.7 s). Recording a sample is a few
integer operations and one array increment (about 0.3 us); percentiles come from one
cumulative sum when health is published.
"""

from __future__ import annotations

import numpy as np

LINEAR_BITS = 10
LINEAR_US = 1 << LINEAR_BITS  # 1 us bins below this
SUB_BITS = 9  # 2**9 = 512 bins per octave above it
TOP_OCTAVE = 32  # the last octave ends at 2**32 us; slower samples share its last bin
BINS = LINEAR_US + (TOP_OCTAVE - LINEAR_BITS) * (1 << SUB_BITS)


def bin_of(us: int) -> int:
    """The bin of a sample of ``us`` microseconds (negative: the first)."""
    if us < LINEAR_US:
        return us if us > 0 else 0
    e = us.bit_length() - 1  # 2**e <= us < 2**(e+1), e >= LINEAR_BITS
    b = LINEAR_US + ((e - LINEAR_BITS) << SUB_BITS) + (us >> (e - SUB_BITS)) - (1 << SUB_BITS)
    return b if b < BINS else BINS - 1


def _upper_edges_us() -> np.ndarray:
    """Each bin's upper edge (us): what a percentile in that bin reads."""
    edges = np.empty(BINS)
    edges[:LINEAR_US] = np.arange(1, LINEAR_US + 1)
    k = np.arange(BINS - LINEAR_US)
    e, sub = LINEAR_BITS + (k >> SUB_BITS), (k & ((1 << SUB_BITS) - 1)) + (1 << SUB_BITS)
    edges[LINEAR_US:] = (sub + 1) * np.exp2(e - SUB_BITS)
    return edges


UPPER_US = _upper_edges_us()


class Histogram:
    """Latency-like samples in nanoseconds.

    Negative samples (a receiver whose clock is behind the sender's, on another host) fall
    in the first bin for the percentiles, but the minimum and the mean are exact and signed:
    the minima of two opposite links estimate the clock offset (hil.report.clock).
    """

    __slots__ = ("_bins", "count", "max_ns", "min_ns", "sum_ns")

    def __init__(self) -> None:
        self._bins = np.zeros(BINS, dtype=np.int64)
        self.count = 0
        self.max_ns = 0
        self.min_ns = 0
        self.sum_ns = 0

    def add(self, ns: int) -> None:
        self._bins[bin_of(ns // 1000)] += 1
        if self.count == 0 or ns < self.min_ns:
            self.min_ns = ns
        self.count += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    def percentiles_us(self, qs: tuple[float, ...] = (50.0, 99.0)) -> list[float | None]:
        """Nearest-rank percentiles in microseconds: the upper edge of the bin, or the exact
        maximum where that is lower; None when empty."""
        if self.count == 0:
            return [None for _ in qs]
        cum = np.cumsum(self._bins)
        ranks = np.maximum(1, np.ceil(np.asarray(qs) * self.count / 100.0))
        idx = np.minimum(np.searchsorted(cum, ranks), BINS - 1)
        top = max(self.max_ns / 1e3, 1.0)
        return [float(min(UPPER_US[b], top)) for b in idx]

    def merge(self, other: Histogram) -> None:
        """Add another histogram's samples (totals over the nodes of a run)."""
        if other.count and (self.count == 0 or other.min_ns < self.min_ns):
            self.min_ns = other.min_ns
        self._bins += other._bins
        self.count += other.count
        self.sum_ns += other.sum_ns
        self.max_ns = max(self.max_ns, other.max_ns)

    def summary(self) -> dict[str, float | int | None]:
        """``{"n", "p50_us", "p99_us", "max_us", "min_us", "mean_us"}`` for health messages."""
        p50, p99 = self.percentiles_us()
        some = self.count > 0
        return {"n": self.count, "p50_us": p50, "p99_us": p99,
                "max_us": self.max_ns / 1e3 if some else None,
                "min_us": self.min_ns / 1e3 if some else None,
                "mean_us": self.sum_ns / self.count / 1e3 if some else None}


class NodeStats:
    """What every node reports: ticks, lateness, misses, traffic, per-link receive delay.

    ``rx`` holds, per input key (``"y"``, ``"meas"``, ...), the delay from the sender's
    ``t_send`` to this node's receive time: the one-way latency of that hop as the real
    receiver sees it (the recorder measures the same hop on its own subscription).
    """

    def __init__(self) -> None:
        self.ticks = 0
        self.lateness = Histogram()
        self.work = Histogram()
        self.deadline_misses = 0
        self.msgs_in = 0
        self.msgs_out = 0
        self.sent_by: dict[str, int] = {}
        self.rejected: dict[str, int] = {}
        self.rx: dict[str, Histogram] = {}

    def tick(self, lateness_ns: int, period_ns: int, work_ns: int = 0) -> None:
        """One paced tick: how late it woke, and how long its work took."""
        self.ticks += 1
        self.lateness.add(lateness_ns)
        self.work.add(work_ns)
        if lateness_ns > period_ns:
            self.deadline_misses += 1

    def sent(self, label: str, count: int = 1) -> None:
        """``count`` messages (one put, a pack of them) published on the key labelled
        ``label`` (its last segment)."""
        self.msgs_out += count
        self.sent_by[label] = self.sent_by.get(label, 0) + count

    def received(self, link: str, t_send_ns: int, t_recv_ns: int) -> None:
        h = self.rx.get(link)
        if h is None:
            h = self.rx[link] = Histogram()
        h.add(t_recv_ns - t_send_ns)

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "ticks": self.ticks, "deadline_misses": self.deadline_misses,
            "msgs_in": self.msgs_in, "msgs_out": self.msgs_out, "sent": dict(self.sent_by),
            "rejected": dict(self.rejected),
            # a snapshot: the receive thread adds a link's first arrival while the health
            # thread reads (iterating the live dict raised and killed the health thread)
            "rx_latency": {k: h.summary() for k, h in list(self.rx.items())},
        }
        if self.ticks:
            out["lateness"] = self.lateness.summary()
            out["work"] = self.work.summary()
        return out
