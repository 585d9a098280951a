"""A controller bank's recent past, to decide its ticks again on data that came late.

What crosses a network is late, lost and reordered, and on the attacker's links his to make
so (docs/design.md, note 16). A networked controller learns two things about a tick only
after it has run it:

* a measurement of plant tick k_y that reached it after its tick k_y: the ticks since ran
  on the ybar before it;
* a slip (hil.core.actuator): the plant applied another input over the tick ending at k_y
  than the observer assumed (an older command, known by its sequence number, or zero).

Both are known exactly once learned: the measurement is signed and carries its tick; the
slip names the command the plant applied, which the controller sent itself. So instead of
widening the detector's bound by the jump the late data brings (the attack's own evidence,
which cancelled itself: an earlier version), the controller re-runs its bank from the
first tick the new data changes, with the data it now has: an out-of-sequence measurement
update, exact to round-off, and the detector's tests of those ticks decided again against
the normal threshold.

``BankHistory`` keeps, in rings of ``depth`` ticks, the bank's whole state (observer,
estimator, detector, switching law) before each tick, the ybar each tick uses, the command
it sent and the observer input it assumed. A re-run restores tick j's state and steps the
bank's own kernel (hil.core.controller.controller_step) over j..k in one compiled loop, with
the corrected ybar and observer inputs; the commands are fixed (they crossed the network
already): the kernel's fixed mode reproduces each sent command, with u^n = u + delta uahat.
Before each step the detector is told which of its tests are final
(every measurement up to ``settled_tick`` is in). No I/O and no clock.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hil.core.controller import ControllerBank, ControllerOut, ControlStep, controller_step, step_of
from hil.core.jit import jit

Array = np.ndarray


class Rings(NamedTuple):
    """Per tick (slot k % depth): the state before its step, its inputs and outputs."""

    xhat: Array
    u_prev: Array
    uahat: Array
    ticks: Array
    streak: Array
    stat_ring: Array
    thr_ring: Array
    filled: Array
    kk: Array
    pending: Array
    decide: Array
    settled: Array
    voided: Array
    zf: Array
    since: Array
    z: Array
    c_prev: Array
    alarm: Array
    quiet: Array
    ybar: Array
    u: Array  # the command sent
    obs_in: Array  # the observer input after the step (what the next tick assumes)
    #: a slip's observer input for the step: the tick whose obs_in the plant applied,
    #: ZERO (it applied zero) or NONE (no slip: the bank's own)
    u_obs_src: Array


#: ``Rings.u_obs_src`` codes besides a tick index.
NONE, ZERO = -2, -1


def _rings(bank: ControllerBank, depth: int) -> Rings:
    a = bank.kernel_args()
    d = a.det_state
    z = lambda x: np.zeros((depth, *x.shape), dtype=x.dtype)  # noqa: E731
    p = bank.p
    return Rings(z(a.xhat), z(a.u_prev), z(a.uahat), z(d.ticks), z(d.streak), z(d.stat_ring),
                 z(d.thr_ring), z(d.filled), z(d.kk), z(d.pending), z(d.decide), z(d.settled),
                 z(d.voided), z(d.zf), z(d.since), z(a.z), z(a.c_prev),
                 z(a.law_state.alarm), z(a.law_state.quiet),
                 np.zeros((depth, 1, p)), np.zeros((depth, 1, p)), np.zeros((depth, 1, p)),
                 np.full(depth, NONE, dtype=np.int64))


@jit
def _save(r, s, args):
    d, law = args.det_state, args.law_state
    r.xhat[s] = args.xhat
    r.u_prev[s] = args.u_prev
    r.uahat[s] = args.uahat
    r.ticks[s] = d.ticks
    r.streak[s] = d.streak
    r.stat_ring[s] = d.stat_ring
    r.thr_ring[s] = d.thr_ring
    r.filled[s] = d.filled
    r.kk[s] = d.kk
    r.pending[s] = d.pending
    r.decide[s] = d.decide
    r.settled[s] = d.settled
    r.voided[s] = d.voided
    r.zf[s] = d.zf
    r.since[s] = d.since
    r.z[s] = args.z
    r.c_prev[s] = args.c_prev
    r.alarm[s] = law.alarm
    r.quiet[s] = law.quiet


@jit
def _load(r, s, args):
    d, law = args.det_state, args.law_state
    args.xhat[:] = r.xhat[s]
    args.u_prev[:] = r.u_prev[s]
    args.uahat[:] = r.uahat[s]
    d.ticks[:] = r.ticks[s]
    d.streak[:] = r.streak[s]
    d.stat_ring[:] = r.stat_ring[s]
    d.thr_ring[:] = r.thr_ring[s]
    d.filled[:] = r.filled[s]
    d.kk[:] = r.kk[s]
    d.pending[:] = r.pending[s]
    d.decide[:] = r.decide[s]
    d.settled[:] = r.settled[s]
    d.voided[:] = r.voided[s]
    d.zf[:] = r.zf[s]
    d.since[:] = r.since[s]
    args.z[:] = r.z[s]
    args.c_prev[:] = r.c_prev[s]
    law.alarm[:] = r.alarm[s]
    law.quiet[:] = r.quiet[s]


@jit
def _step(r, s, j, depth, settled_tick, un, args, out, fixed):
    """Tick j in slot s: the detector told what is final, a slip's input, the bank's step;
    its command and the observer input it leaves. A slip's input reaches both observers:
    the detector's (the u^n of the command applied) and the ESO's (the command itself, or,
    for zero, what cancels its estimate: no command, no injection)."""
    d = args.det_state
    d.settled[0] = d.kk[0] - max(0, j - settled_tick)
    src = r.u_obs_src[s]
    off = args.z.shape[1] - args.c_prev.shape[1]
    if src == ZERO:
        args.u_prev[:] = 0.0
        args.c_prev[:] = -args.z[:, off:]
    elif src >= 0:
        args.u_prev[:] = r.obs_in[src % depth]
        args.c_prev[:] = r.u[src % depth]
    controller_step(r.ybar[s], un, args, out, fixed)
    r.u[s] = out.u
    r.obs_in[s] = args.u_prev


@jit
def forward_step(r, k, depth, settled_tick, un, args, out):
    """Tick k forward: keep its state, then step (its ybar and any slip input set)."""
    s = k % depth
    _save(r, s, args)
    _step(r, s, k, depth, settled_tick, un, args, out, False)


@jit
def rerun_steps(r, first, newest, depth, settled_tick, args, out):
    """Restore tick ``first``'s state and step every tick to ``newest`` again, each with
    the command it sent (the kernel's fixed mode: u^n = that command + this run's
    compensation)."""
    _load(r, first % depth, args)
    for j in range(first, newest + 1):
        s = j % depth
        if j > first:
            _save(r, s, args)
        _step(r, s, j, depth, settled_tick, r.u[s].copy(), args, out, True)


class BankHistory:
    """The state and inputs of a one-agent bank's last ``depth`` ticks (module docstring)."""

    def __init__(self, bank: ControllerBank, depth: int) -> None:
        if bank.n != 1:
            raise ValueError("a history is kept for one agent's bank")
        self.bank = bank
        self.depth = max(2, int(depth))
        self.rings = _rings(bank, self.depth)
        self._out: ControllerOut = bank.new_out()
        self.first: int | None = None  # the first tick stepped
        self.newest: int | None = None

    def oldest(self) -> int | None:
        """The oldest tick still kept (None before the first step)."""
        if self.newest is None or self.first is None:
            return None
        return max(self.first, self.newest - self.depth + 1)

    def full(self) -> bool:
        return self.first is not None and self.newest is not None and \
            self.newest - self.first + 1 >= self.depth

    def kept(self, k: int) -> bool:
        o = self.oldest()
        return o is not None and self.newest is not None and o <= k <= self.newest

    def set_ybar(self, first: int, last: int, ybar: Array) -> None:
        """The ybar ticks first..last use (kept or to come, within one ring's length)."""
        for j in range(first, last + 1):
            self.rings.ybar[j % self.depth, 0] = ybar

    def set_applied(self, k: int, src: int | bool | None) -> None:
        """What the plant applied over the tick after k, when a slip said so: the command
        of tick ``src`` (its observer input), zero (None), or the assumed one (False)."""
        if src is False:
            code = NONE
        elif src is None or not self.kept(int(src)):
            # zero, or a command this history lacks: one computed before its first tick,
            # by a predecessor (a restart) whose commands it cannot know; zero is then the
            # best it has (the plant's hold bounds it to the history, hil.core.actuator)
            code = ZERO
        else:
            code = int(src)
        self.rings.u_obs_src[k % self.depth] = code

    def step(self, k: int, un: Array, settled_tick: int) -> ControlStep:
        """Tick k forward (its ybar set with ``set_ybar``): keep its state, then step."""
        if self.first is None:
            self.first = k
        self.newest = k
        forward_step(self.rings, k, self.depth, settled_tick,
                     np.ascontiguousarray(np.reshape(un, (1, -1)), dtype=float),
                     self.bank.kernel_args(), self._out)
        return step_of(self._copy_out(), self.bank.law.alarm)

    def rerun(self, first: int, settled_tick: int) -> ControlStep | None:
        """Step every kept tick from ``first`` to the newest again (module docstring);
        None if ``first`` is not kept."""
        if self.newest is None or not self.kept(first):
            return None
        rerun_steps(self.rings, first, self.newest, self.depth, settled_tick,
                    self.bank.kernel_args(), self._out)
        return step_of(self._copy_out(), self.bank.law.alarm)

    def _copy_out(self) -> ControllerOut:
        o = self._out
        return ControllerOut(o.u.copy(), o.yhat.copy(), o.uahat_used.copy(), o.mode.copy(),
                             type(o.terms)(*(x.copy() for x in o.terms)), o.raised.copy(),
                             o.released.copy())

    def obs_in(self, k: int) -> Array | None:
        """The observer input assumed after tick k's step (None: not kept)."""
        return self.rings.obs_in[k % self.depth, 0].copy() if self.kept(k) else None

    def xhat_before(self, k: int) -> Array | None:
        """The observer state before tick k's step (None: not kept)."""
        return self.rings.xhat[k % self.depth, 0].copy() if self.kept(k) else None

    def ybar_of(self, k: int) -> Array | None:
        return self.rings.ybar[k % self.depth, 0].copy() if self.kept(k) else None

    def u_of(self, k: int) -> Array | None:
        """The command tick k sent (None: not kept)."""
        return self.rings.u[k % self.depth, 0].copy() if self.kept(k) else None
