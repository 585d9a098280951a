"""The timing alarm: timing faults at a rate above the platform's own (docs/design.md, note 16).

A networked controller corrects every timing fault it learns of exactly (hil.core.history),
so an attacker who delays, drops, reorders or relabels what crosses his link cannot blind
the passivity test with them. He can still play with timing for its own sake (to starve
the loop, to hide in the faults a loaded platform shows); the rate of the faults says so.

A tick is *faulty* for agent i when its controller learned, at that tick, of a slip (its
plant applied another command than the observer assumed), a measurement that came after
its tick, or a measurement lost for good. Without an attacker the faults come from the
platform: each tick faulty with probability at most ``p0`` (``network.timing_fault_rate``,
the platform's attack-free rate, a property measured on it). Treating ticks as independent
at that worst rate, the count in a window of W ticks is at most Binomial(W, p0); a run of T
ticks has T windows, so the union bound gives

    P(any window of the run holds >= b faults) <= T * P(Binomial(W, p0) >= b),

and the alarm's bound b is the least count that makes this at most ``alpha``
(``network.timing_alarm_p``). Derived, printed by ``hil check``; never tuned to a run. A
platform whose faults come in bursts beyond that model raises the alarm, and rightly: its
timing is not what the scenario says it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import binom

Array = np.ndarray


@dataclass(frozen=True)
class TimingBound:
    """The derived alarm bound of one agent's timing monitor."""

    window: int  # ticks
    p0: float  # the platform's attack-free rate of faulty ticks
    alpha: float  # the false-alarm probability allowed over a run
    run_ticks: int
    bound: int  # faulty ticks in a window that raise the alarm

    def describe(self) -> str:
        return (f"timing alarm at >= {self.bound} faulty ticks of {self.window} "
                f"(T P(Bin({self.window}, {self.p0:g}) >= {self.bound}) <= {self.alpha:g}, "
                f"T = {self.run_ticks} ticks)")


def timing_bound(window: int, p0: float, alpha: float, run_ticks: int) -> TimingBound:
    """The least b with run_ticks * P(Binomial(window, p0) >= b) <= alpha (module docstring).
    A b above the window (p0 too high to be told from an attack) is window + 1: never."""
    window = max(1, int(window))
    run_ticks = max(1, int(run_ticks))
    per_window = alpha / run_ticks
    # sf(b - 1) = P(X >= b); isf gives the least x with sf(x) <= q
    b = int(binom.isf(per_window, window, p0)) + 1 if p0 > 0 else 1
    while b > 1 and binom.sf(b - 2, window, p0) <= per_window:
        b -= 1
    while b <= window and binom.sf(b - 1, window, p0) > per_window:
        b += 1
    return TimingBound(window, float(p0), float(alpha), run_ticks, min(b, window + 1))


class TimingMonitor:
    """The sliding count of one agent's faulty ticks against its bound."""

    def __init__(self, bound: TimingBound) -> None:
        self.bound = bound
        self._ring = np.zeros(bound.window, dtype=np.int8)
        self.count = 0
        self.peak = 0  # the largest count seen
        self.alarm = False  # raised once, kept (an attacker's timing is evidence for good)
        self.raised_at: int | None = None

    def tick(self, k: int, faulty: bool) -> bool:
        """Account tick k (faulty or not); returns whether the alarm was raised now."""
        slot = k % self.bound.window
        self.count += int(faulty) - int(self._ring[slot])
        self._ring[slot] = faulty
        self.peak = max(self.peak, self.count)
        if not self.alarm and self.count >= self.bound.bound:
            self.alarm, self.raised_at = True, k
            return True
        return False
