"""The plant's actuator policy: which command it applies at each tick, and what it says.

Pure (no I/O, no clock): the plant node (hil.nodes.plant) and the networked simulator
(hil.sim.network) run this one rule. The command applied over plant tick k -> k + 1 is
chosen by its sequence number, the controller's tick index: the newest one of a tick up to
k - 1 that has arrived (one tick of command delay, hil.core.loop; a command of a later tick
waits in ``pending``), and only if it is at most ``hold_ticks`` older than k - 1; a held
command older than that gives way to zero. So every input a plant applies is one its
controller knows: a command of its own at most ``hold_ticks`` old, or zero, whatever the
actuator hop did to sequence numbers, order and timing (they are the attacker's,
docs/design.md, note 16).

When the input applied over the tick that a sample ends was not the command of the tick
before the previous one (the one the controller's observer assumes), that is a slip, and
the sample says so (its flags, hil.net.codec.slip_flags): how many ticks older it was, or
that none applied (zero: the hold ran out, the fail-safe, or no command yet).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray
#: Commands held for a later tick, at most this many seconds' worth: a plant that lags its
#: controller by a tick or two holds one or two; one that lags by a second is broken anyway.
PENDING_S = 1.0


def pending_ticks(tick_hz: float) -> int:
    """How many commands of later ticks a plant holds (PENDING_S, at least 8)."""
    return max(8, round(PENDING_S * tick_hz))


class ActuatorPolicy:
    """One plant's command rule (module docstring)."""

    def __init__(self, p: int, hold_ticks: int, max_pending: int) -> None:
        self.uc = np.zeros(p)
        self.uc_seq = -1  # the newest command taken (applied, or still held)
        self.pending: dict[int, Array] = {}
        self.hold_ticks = hold_ticks
        self.max_pending = max_pending
        self.applied_seq: int | None = None  # over the current tick (None: none yet)
        self.applied_zero = False  # ... or zero over it
        self.slips = 0
        self.expired = 0  # ticks on zero because the newest command was older than the hold

    def offer(self, seq: int, values: Array) -> str | None:
        """A command that arrived: None (kept), "stale" (not newer than one taken, or a
        copy: dropped) or "ahead" (kept, and the farthest-ahead one dropped for it)."""
        if seq <= self.uc_seq or seq in self.pending:
            return "stale"
        why = None
        if len(self.pending) >= self.max_pending:  # a hop sending far ahead: keep the nearest
            del self.pending[max(self.pending)]
            why = "ahead"
        self.pending[seq] = np.array(values, dtype=float)
        return why

    def take(self, due: int) -> bool:
        """Take the newest pending command of a tick up to ``due``; False when it was
        older than the hold when it came (dropped, like every older one)."""
        ready = [q for q in self.pending if q <= due]
        if not ready:
            return True
        newest = max(ready)
        fresh = newest >= due - self.hold_ticks
        if fresh:
            self.uc_seq = newest
            self.uc[:] = self.pending[newest]
        for q in ready:
            del self.pending[q]
        return fresh

    def tick(self, k: int, failsafe_zero: bool = False) -> tuple[bool, int | None]:
        """Plant tick k, after ``take(k - 1)``: whether y_k reports a slip on the input
        applied over the tick that ends now, and its lag (ticks older than assumed; None:
        zero); then the input applied from now on (``uc``): the command taken, or zero
        when it is older than the hold or ``failsafe_zero``."""
        applied = self.applied_seq
        zero = self.applied_zero or applied is None
        slip = k >= 2 and (zero or applied != k - 2)
        self.slips += int(slip)
        lag = None if zero or applied is None else k - 2 - applied
        expired = self.uc_seq >= 0 and k - 1 - self.uc_seq > self.hold_ticks
        if expired or failsafe_zero:
            self.uc[:] = 0.0
        self.expired += int(expired)
        self.applied_seq = self.uc_seq if self.uc_seq >= 0 else None
        self.applied_zero = expired or failsafe_zero
        return slip, lag
