"""A controller bank's recent past, to decide its ticks again on data that came late.

What crosses a network is late, lost and reordered, and on the attacker's links his to make
so (docs/design.md, note 16). A networked controller learns two things about a tick only
after it has run it:

* a measurement of plant tick k_y that reached it after its tick k_y: the ticks since ran
  on the ybar before it;
* a slip (hil.nodes.plant): the plant applied another command over the tick ending at
  k_y than the observer assumed (an older one, known by its sequence number, or the
  fail-safe zero).

Both are known exactly once learned: the measurement is signed and carries its tick; the
slip names the command the plant applied, which the controller sent itself. So instead of
widening the detector's bound by the jump the late data brings (the attack's own evidence,
which cancelled itself: an earlier version), the controller re-runs its bank from the
first tick the new data changes, with the data it now has: an out-of-sequence measurement
update, exact to round-off, and the detector's tests of those ticks decided again against
the normal threshold.

``BankHistory`` keeps the bank's whole state (observer, estimator, detector, switching law)
before each of the last ``depth`` ticks, and the inputs of each: the ybar it used, the
command it sent and the observer input it assumed. A re-run restores tick j's state and
steps the same kernel (ControllerBank.step) over j..k with the corrected ybar and
observer inputs; the commands it sends are fixed (they crossed the network already), so the
u^n it hands the kernel is the one that reproduces the sent command: u^n = u + delta uahat.
No I/O and no clock; the caller says which data is new.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hil.core.controller import ControllerBank, ControlStep

Array = np.ndarray


@dataclass
class TickRecord:
    """One tick's state (before its step) and inputs."""

    state: list[Array]
    ybar: Array
    #: the command sent at this tick (the kernel's u)
    u: Array
    #: the observer input after the step: what the observer assumes the plant applies over
    #: the next tick (u^n = u + delta uahat), unless a slip said otherwise
    obs_in: Array


def state_arrays(bank: ControllerBank) -> list[Array]:
    """Every array of the bank's state, as views (the kernels update them in place)."""
    a = bank.kernel_args()
    return [a.xhat, a.u_prev, a.uahat, *a.det_state, a.law_state.alarm, a.law_state.quiet]


class BankHistory:
    """The state and inputs of a one-agent bank's last ``depth`` ticks, by tick index."""

    def __init__(self, bank: ControllerBank, depth: int) -> None:
        if bank.n != 1:
            raise ValueError("a history is kept for one agent's bank")
        self.bank = bank
        self.depth = max(1, int(depth))
        self._arrays = state_arrays(bank)
        self.ticks: dict[int, TickRecord] = {}

    def oldest(self) -> int | None:
        return min(self.ticks) if self.ticks else None

    def newest(self) -> int | None:
        return max(self.ticks) if self.ticks else None

    def step(self, k: int, ybar: Array, un: Array, u_obs: Array | None = None) -> ControlStep:
        """Tick k forward: keep its state and inputs, then one bank step. ``u_obs``, when
        given, replaces the observer input the bank holds for this tick (a slip's)."""
        self.ticks[k] = TickRecord([a.copy() for a in self._arrays], ybar.copy(),
                                   np.empty(0), np.empty(0))
        self.ticks.pop(k - self.depth, None)
        return self._step(k, ybar, un, u_obs)

    def _step(self, k: int, ybar: Array, un: Array, u_obs: Array | None) -> ControlStep:
        bank = self.bank
        if u_obs is not None:
            bank.observer.u_prev[0] = u_obs
        step = bank.step(ybar.reshape(1, -1), np.reshape(un, (1, -1)))
        rec = self.ticks[k]
        rec.u, rec.obs_in = step.u[0].copy(), bank.observer.u_prev[0].copy()
        return step

    def rerun(self, first: int, ybar_of: Callable[[int], Array],
              u_obs_of: Callable[[int], Array | None],
              before_step: Callable[[int], None]) -> ControlStep | None:
        """Restore tick ``first``'s state and step every kept tick from it to the newest
        again, with the ybar and observer inputs the caller now knows (``ybar_of(j)``,
        ``u_obs_of(j)``: None keeps the bank's own), the commands as sent. Returns the
        newest tick's step (None if ``first`` is not kept). ``before_step(j)`` runs before
        each step (the caller sets what the detector may decide)."""
        newest = self.newest()
        if newest is None or first not in self.ticks:
            return None
        for a, s in zip(self._arrays, self.ticks[first].state, strict=True):
            a[...] = s
        bank, step = self.bank, None
        for j in range(first, newest + 1):
            rec = self.ticks[j]
            if j > first:
                rec.state = [a.copy() for a in self._arrays]
            rec.ybar = ybar_of(j).copy()
            before_step(j)
            defense = bool(bank.law.alarm[0] and bank.law.defense_enabled[0])
            # the command of tick j was sent: hand the kernel the u^n that reproduces it
            un = rec.u + (bank.estimator.uahat[0] if defense else 0.0)
            step = self._step(j, rec.ybar, un, u_obs_of(j))
        return step

    def obs_in(self, k: int) -> Array | None:
        """The observer input assumed after tick k's step (None: not kept)."""
        rec = self.ticks.get(k)
        return None if rec is None else rec.obs_in
