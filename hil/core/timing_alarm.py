"""The timing alarm: timing faults at a rate above the platform's own (docs/design.md, note 16).

A networked controller corrects every timing fault it learns of exactly (hil.core.history),
so an attacker who delays, drops, reorders or relabels what crosses his link cannot blind
the passivity test with them. He can still play with timing for its own sake (to starve
the loop, to hide in the faults a loaded platform shows); the rate of the faults says so.

A tick is *faulty* for agent i when its controller learned, at that tick, of a slip (its
plant applied another command than the observer assumed), a measurement later than its
sensor link states, or a measurement lost for good. Without an attacker the faults come
from the platform, at a rate that is a property of the platform and of its load, not of
the scenario (on the 2-core development machine at 100 Hz: 0.5-25% of ticks, the same code
on different hours). So each controller measures it: over its first ``calibrate`` ticks
(``network.timing_calibrate_s``) it counts c faulty ticks of n and takes the one-sided
Clopper-Pearson upper bound of the rate at confidence 1 - alpha,

    p0 = max(network.timing_fault_rate, B^-1(1 - alpha; c + 1, n - c)),

a rate the platform exceeds with probability at most alpha. A rate of a half or more
(``CAP``) is no platform one can run on: the alarm rises at the end of the calibration (an
attacker who plays with timing from the start is flagged so). Then, treating ticks as
independent at that rate, the count in a window of W ticks is at most Binomial(W, p0); a run
of T ticks has T windows, so the union bound gives

    P(any window of the run holds >= b faults) <= T * P(Binomial(W, p0) >= b),

and the alarm's bound b is the least count that makes this at most ``alpha``
(``network.timing_alarm_p``). The window is long (``network.timing_window_s``, 5 s) so that a
stall of the platform, a burst of faulty ticks in a row that the binomial model does not
describe, is diluted in it; an attacker who relabels, delays, drops or replays every
command still makes most ticks faulty and reaches b within a fraction of the window.
Derived, printed by ``hil check`` and in each controller's health; never tuned to a run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import beta, binom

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


#: A measured fault rate this high (the upper bound) is no platform: the alarm rises.
CAP = 0.5


def rate_upper_bound(faults: int, ticks: int, alpha: float) -> float:
    """The one-sided Clopper-Pearson upper bound of a rate seen as ``faults`` of ``ticks``
    at confidence 1 - alpha (1 when nothing was seen)."""
    if ticks <= 0:
        return 1.0
    if faults >= ticks:
        return 1.0
    return float(beta.ppf(1 - alpha, faults + 1, ticks - faults))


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
    """The sliding count of one agent's faulty ticks against its bound, calibrated on the
    platform's own rate over its first ``calibrate`` ticks (module docstring)."""

    def __init__(self, window: int, floor: float, alpha: float, run_ticks: int,
                 calibrate: int) -> None:
        self.window = max(1, int(window))
        self.floor, self.alpha, self.run_ticks = float(floor), float(alpha), int(run_ticks)
        self.calibrate = max(1, int(calibrate))
        #: the bound in force: the stated floor's until the calibration ends
        self.bound = timing_bound(self.window, self.floor, self.alpha, self.run_ticks)
        self.calibrated = False
        self.measured: tuple[int, int] | None = None  # (faulty, ticks) of the calibration
        self._ring = np.zeros(self.window, dtype=np.int8)
        self._first: int | None = None
        self._cal_faults = 0
        self.count = 0
        self.peak = 0  # the largest count seen after the calibration
        self.alarm = False  # raised once, kept (an attacker's timing is evidence for good)
        self.raised_at: int | None = None

    def tick(self, k: int, faulty: bool) -> bool:
        """Account tick k (faulty or not); returns whether the alarm was raised now."""
        if self._first is None:
            self._first = k
        slot = k % self.window
        self.count += int(faulty) - int(self._ring[slot])
        self._ring[slot] = faulty
        if not self.calibrated:
            self._cal_faults += int(faulty)
            if k - self._first + 1 < self.calibrate:
                return False
            return self._calibrated(k)
        self.peak = max(self.peak, self.count)
        return self._raise(k, self.count >= self.bound.bound)

    def _calibrated(self, k: int) -> bool:
        n = k - self._first + 1  # type: ignore[operator]
        self.calibrated, self.measured = True, (self._cal_faults, n)
        p0 = max(self.floor, rate_upper_bound(self._cal_faults, n, self.alpha))
        self.bound = timing_bound(self.window, min(p0, 1.0), self.alpha,
                                  max(1, self.run_ticks - n))
        return self._raise(k, p0 >= CAP)

    def _raise(self, k: int, now: bool) -> bool:
        if now and not self.alarm:
            self.alarm, self.raised_at = True, k
            return True
        return False
