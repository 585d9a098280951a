"""Controller i's per-tick step, fed decoded inputs: what a controller node runs at each
tick (hil.nodes.controller) and what ``hil rerun`` drives from a recording
(hil.sim.rerun), so that both run one piece of code.

No I/O and no clock: the caller verifies a measurement (or trusts a recorded one) and hands
it over with ``measurement``, hands a neighbour's yhat over with ``neighbour``, and calls
``step(k)`` at tick k. The step uses, for every tick, the newest measurement of a plant
tick up to it; takes the newest yhat of each neighbour; computes u^n with this agent's own
current observer output in row i and runs ControllerBank.step (observer, detector,
estimator, switching law).

Everything that crosses a link is adversarial input (docs/design.md, note 16), so timing
faults are corrected, never absorbed into the bound:

* a measurement of a tick already run (late, or reordered) re-runs the bank from its tick
  (hil.core.history), exactly; so does a slip (the plant's y names the command it applied,
  the controller's own, or the fail-safe zero), from the tick whose observer step assumed
  another input. A measurement older than the history (``network.freshness_s``) is
  refused and counted;
* the detector decides a tick's test once every measurement up to that tick is in (the
  gateway's sequence has no hole up to one of that tick or later; heartbeats bound the
  silence), at the latest at the history's horizon, and then *void* (no evidence);
* a hole in the gateway's sequence is asked for again (``wanted``: the gateway puts the
  same signed measurement again, hil.nodes.gateway), once per round trip of the sensor
  link as the scenario states it; one that came is put back at its tick like a late one.
  A hole that stays open for ``settle_s`` past a later measurement is a lost measurement:
  the tests of the ticks it covers are void, and the observer carries an error of unknown
  size until it has decayed (the design's arming time), a span in which the bound is not
  guaranteed (if it comes later after all, within the history, it is put back too);
* the controller is *degraded* at every tick where its detector could not flag an attack
  in time: tests waiting longer than ``settle_s`` for their data, a measurement refused
  as too old, a loss's unknown error still decaying, a test decided void. Reported by
  reason, never silent;
* the rate of faulty ticks (slips, late and lost measurements) is watched against the
  platform's attack-free rate: the timing alarm (hil.core.timing_alarm).
"""

from __future__ import annotations

import bisect
import math
from collections import Counter

import numpy as np

from hil.core.controller import Consensus, ControllerBank, ControlStep
from hil.core.history import BankHistory
from hil.core.timing_alarm import CAP, TimingMonitor, timing_bound
from hil.net.codec import Message, slip_lag
from hil.nodes.link import spec_for
from hil.nodes.protocol import NACK_MAX, command_hold_ticks, heartbeat_ticks
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray

#: Why a detector is degraded at a tick (the bits of STATUS ``degraded``, in this order).
DEGRADED = ("waiting", "refused", "lost", "void")


def horizon_ticks(sc: Scenario) -> int:
    """Ticks of history a controller keeps: ``network.freshness_s`` (the verifier refuses
    an older measurement anyway), and at least the plant's command hold plus the three
    ticks between a command and the y that names it (so a slip's command is always kept)."""
    net, hz = sc.cfg.network, sc.cfg.tick_hz
    return max(round(net.freshness_s * hz), command_hold_ticks(net.watchdog_s, hz) + 3)


def stated_lag_ticks(sc: Scenario, i0: int) -> int:
    """How many ticks after its own a measurement of agent i0 may be used when its sensor
    link is as the scenario states (LinkSpec.stated_delay_ns), rounded up to whole ticks:
    the controller's tick runs half a period after the plant's, and that half period is
    left to the platform's own path (plant -> gateway -> controller; a stated 5 ms at
    100 Hz plus the path's fraction of a millisecond lands just after the tick)."""
    stated = spec_for(sc, "sensor", i0 + 1).stated_delay_ns() / 1e9
    return math.ceil(stated * sc.cfg.tick_hz) if stated > 0 else 0


class ControlLoop:
    """Observer, detector, estimator and switching law of one agent, one tick at a time.

    Counters (the node's health): ``steps`` control steps taken, ``waiting_ticks`` ticks
    before the first measurement, ``alarms`` alarms raised, ``late_meas`` measurements of a
    tick already run, ``slips`` slips corrected, ``reruns`` re-runs and ``rerun_ticks`` the
    ticks they stepped again, ``refused`` measurements older than the history, ``lost``
    measurements lost for good, ``degraded`` ticks by reason (DEGRADED), ``timing`` the
    timing monitor.
    """

    def __init__(self, sc: Scenario, i0: int, defense: bool = True) -> None:
        self.i0 = i0
        net, hz = sc.cfg.network, sc.cfg.tick_hz
        self.tick_hz = hz
        self.horizon = horizon_ticks(sc)
        #: a test may wait this many ticks for its data before the detector is degraded
        self.deadline = max(1, round(net.settle_s * hz))
        self.bank: ControllerBank = assemble.controllers(sc, [i0], defense, self.horizon)
        self.history = BankHistory(self.bank, self.horizon)
        self.K = sc.cfg.control.K
        self.L = sc.graph.laplacian[i0: i0 + 1]
        self._consensus = Consensus(self.K, self.L)
        self.neighbours = sc.graph.neighbours(i0)
        self.yhat_all = np.zeros((sc.n, sc.p))
        self.yhat_seq = [-1] * sc.n
        self.arm_ticks = sc.designs[i0].arm_ticks
        #: a measurement this many ticks after its own is as late as the scenario's sensor
        #: link says it may be; only a later one is a timing fault
        self.stated_lag = stated_lag_ticks(sc, i0)
        #: accepted measurements by plant tick, and their ticks in order
        self.meas: dict[int, Array] = {}
        self._ticks: list[int] = []
        #: controller tick j -> the tick whose observer input the plant applied over the
        #: tick after j (None: the fail-safe zero), from slips
        self.applied: dict[int, int | None] = {}
        #: the gateway's sequence: the highest seq with none missing below it, its tick,
        #: and the measurements beyond a hole (seq -> tick)
        self.contig: int | None = None
        self.settled_tick = -1
        self._beyond: dict[int, int] = {}
        self.dirty: int | None = None  # the first tick whose data changed since its step
        self.k_last: int | None = None
        self.ybar: Array | None = None
        self.timing = TimingMonitor(round(net.timing_window_s * hz), net.timing_fault_rate,
                                    net.timing_alarm_p, sc.ticks(None),
                                    round(net.timing_calibrate_s * hz))
        self._faulty = False  # a timing fault learned since the last step
        self._refused_now = False
        self._lost_until = -1  # ticks up to this one carry a loss's unknown error
        self.steps = 0
        self.waiting_ticks = 0
        self.alarms = 0
        self.late_meas = 0
        self.slips = 0
        self.reruns = 0
        self.rerun_ticks = 0
        self.refused = 0
        self.lost = 0
        self.recovered = 0  # lost ones that came after all
        self.copies = 0  # measurements that came twice (asked again, or duplicated)
        self._lost_seqs: set[int] = set()
        self._asked: dict[int, int] = {}  # seq -> the tick it was last asked for
        self.retry_ticks = self.stated_lag + 1
        self.degraded: Counter[str] = Counter()
        self.degraded_now: tuple[str, ...] = ()
        self.last: ControlStep | None = None

    # --- inputs ---------------------------------------------------------------------
    def measurement(self, msg: Message) -> None:
        """An authenticated measurement: it is for the plant tick whose sample fired it (its
        t_sim); one of a tick already run re-runs the bank from that tick at the next step."""
        k_y = round(msg.t_sim * self.tick_hz)
        if self._seen(msg.seq):
            self.copies += 1  # asked for again and the first came too, or duplicated
            return
        if msg.seq in self._lost_seqs:
            self._lost_seqs.discard(msg.seq)
            self.recovered += 1
        oldest = self.history.oldest()
        before = oldest is not None and k_y < oldest
        if before and self.history.full():
            self.refused += 1  # beyond the history: it cannot be put where it belongs
            self._refused_now = self._faulty = True
            self._sequence(msg.seq, k_y)  # it came: not a hole
            return
        if k_y not in self.meas:
            bisect.insort(self._ticks, k_y)
        self.meas[k_y] = msg.values.copy()
        self._sequence(msg.seq, k_y)
        if self.k_last is not None and k_y <= self.k_last:
            self.late_meas += 1
            self._faulty = self._faulty or self.k_last + 1 - k_y > self.stated_lag
            # one of a tick before this controller's first: it changes that first tick's ybar
            self._changed(max(k_y, oldest if before and oldest is not None else k_y))
        lag = slip_lag(msg.flags)
        if lag != 0:
            # the plant applied, over the tick sample k_y ends, the command of k_y - 2 - lag
            # (or none), where the observer assumed k_y - 2's: its step of tick k_y - 1
            self.slips += 1
            self._faulty = True
            self.applied[k_y - 1] = None if lag is None else k_y - 2 - lag
            if self.k_last is not None and k_y - 1 <= self.k_last:
                self._changed(k_y - 1)

    def _seen(self, seq: int) -> bool:
        c = self.contig
        return c is not None and (seq in self._beyond or (seq <= c and seq not in self._lost_seqs))

    def wanted(self, k: int) -> list[int]:
        """The sequence numbers to ask the gateway for again at tick k: the holes before
        the newest measurement, each once per stated round trip (``retry_ticks``)."""
        if not self._beyond or self.contig is None:
            return []
        out: list[int] = []
        for s in range(self.contig + 1, max(self._beyond)):
            if s in self._beyond or k - self._asked.get(s, k - self.retry_ticks) < \
                    self.retry_ticks:
                continue
            self._asked[s] = k
            out.append(s)
            if len(out) >= NACK_MAX:
                break
        return out

    def _changed(self, j: int) -> None:
        self.dirty = j if self.dirty is None else min(self.dirty, j)

    def _sequence(self, seq: int, k_y: int) -> None:
        """Track the gateway's sequence: ticks up to the newest measurement with none
        missing before it are settled (their tests are final)."""
        if self.contig is None:
            self.contig, self.settled_tick = seq, k_y
            return
        if seq <= self.contig:
            return
        self._beyond[seq] = k_y
        while self.contig + 1 in self._beyond:
            self.contig += 1
            self.settled_tick = max(self.settled_tick, self._beyond.pop(self.contig))

    def _expire_holes(self, k: int) -> None:
        """A hole that stayed open ``deadline`` ticks past a later measurement's tick is a
        loss: the ticks it covers lose their tests (void), and the observer carries an
        error of unknown size for the design's arming time."""
        while self._beyond:
            first = min(self._beyond)
            if k - self._beyond[first] <= self.deadline:
                return
            assert self.contig is not None
            self.lost += first - self.contig - 1
            self._faulty = True
            self._lost_until = k + self.arm_ticks
            # ticks after the last settled one ran on a ybar the lost one had replaced;
            # the step of tick k - 1 was the last (this one is not run yet)
            last_run = -1 if self.k_last is None else self.k_last
            self.bank.detector.withdraw(last_run - self._beyond[first] + 2,
                                        last_run - self.settled_tick)
            self._lost_seqs.update(range(self.contig + 1, first))
            if len(self._lost_seqs) > 4 * NACK_MAX:  # asking stops at the freshness window
                self._lost_seqs = set(sorted(self._lost_seqs)[-2 * NACK_MAX:])
            self._asked = {s: t for s, t in self._asked.items() if s >= first}
            self.contig = first - 1
            self._sequence(first, self._beyond.pop(first))

    def neighbour(self, j: int, msg: Message) -> None:
        """A yhat of neighbour j (0-based); only a newer one than held replaces it."""
        if msg.seq > self.yhat_seq[j]:
            self.yhat_seq[j] = msg.seq
            self.yhat_all[j] = msg.values

    # --- the data of a tick ---------------------------------------------------------
    def ybar_at(self, j: int) -> Array | None:
        """The newest measurement of a plant tick up to j (None: none yet)."""
        i = bisect.bisect_right(self._ticks, j)
        return None if i == 0 else self.meas[self._ticks[i - 1]]

    def _applied(self, j: int) -> int | bool | None:
        """What the plant applied over the tick after j when a slip said so (the tick whose
        command, None: zero), False when no slip did (BankHistory.set_applied)."""
        return self.applied.get(j, False)

    def _forget(self, k: int) -> None:
        """Drop what the history no longer reaches (keeping the measurement in force)."""
        oldest = self.history.oldest()
        if oldest is None:
            return
        while len(self._ticks) > 1 and self._ticks[1] <= oldest:
            del self.meas[self._ticks.pop(0)]
        for j in [j for j in self.applied if j < oldest]:
            del self.applied[j]

    # --- the step -------------------------------------------------------------------
    def consensus(self, yhat_all: Array) -> Array:
        """u^n of this agent for the yhat of all N agents, its own row first set (in
        ``yhat_all``) to its observer's current output."""
        yhat_all[self.i0] = self.bank.observer.output()[0]
        return self._consensus.apply(yhat_all)

    def _rerun(self) -> None:
        """Put the data that came since into the kept ticks it changes, and step them again."""
        first, self.dirty = self.dirty, None
        hist = self.history
        if first is None or self.k_last is None or hist.newest is None:
            return
        oldest = hist.oldest()
        first = max(first, oldest if oldest is not None else first)
        # the ybar of every tick from the first changed one on (a walk over the
        # measurements in force there, not one look-up a tick)
        i = max(0, bisect.bisect_right(self._ticks, first) - 1)
        ticks, j = self._ticks, first
        while j <= hist.newest:
            nxt = ticks[i + 1] if i + 1 < len(ticks) else hist.newest + 1
            hist.set_ybar(j, min(nxt, hist.newest + 1) - 1, self.meas[ticks[i]])
            j, i = nxt, i + 1
        for a in self.applied:
            if first <= a <= hist.newest:
                hist.set_applied(a, self.applied[a])
        if hist.rerun(first, self.settled_tick) is None:
            return
        self.reruns += 1
        self.rerun_ticks += self.k_last - first + 1

    def step(self, k: int) -> ControlStep | None:
        """Tick k: re-run the ticks whose data changed, then one control step; None while
        no measurement has come yet (stepping the observer on a made-up ybar would start it
        on a false transient: the tick is only counted)."""
        self._expire_holes(k)
        ybar = self.ybar_at(k)
        if ybar is None:
            self.waiting_ticks += 1
            return None
        self._rerun()
        self.ybar = ybar
        voided = int(self.bank.detector.state.voided[0])
        hist = self.history
        hist.set_ybar(k, k, ybar)
        hist.set_applied(k, self._applied(k))
        step = hist.step(k, self.consensus(self.yhat_all), self.settled_tick)
        self.k_last = k
        self._forget(k)
        self.alarms += int(step.raised[0])
        self._account(k, int(self.bank.detector.state.voided[0]) > voided)
        self.last = step
        self.steps += 1
        return step

    def _account(self, k: int, voided: bool) -> None:
        reasons = [r for r, on in zip(DEGRADED, (
            k - self.settled_tick > self.deadline, self._refused_now,
            k <= self._lost_until, voided), strict=True) if on]
        self.degraded.update(reasons)
        if reasons:
            self.degraded["any"] += 1
        self.degraded_now = tuple(reasons)
        self.timing.tick(k, self._faulty)
        self._faulty = self._refused_now = False

    @property
    def degraded_bits(self) -> int:
        """The reasons of this tick as STATUS ``degraded`` bits (DEGRADED's order)."""
        return sum(1 << DEGRADED.index(r) for r in self.degraded_now)


def network_constants(sc: Scenario) -> dict[str, object]:
    """The networked controller's derived constants, each with its derivation (``hil
    check`` prints them): history horizon, command hold, heartbeat, the tests' deadline,
    the timing alarm's bound and each agent's stated sensor lag."""
    net, hz = sc.cfg.network, sc.cfg.tick_hz
    hold = command_hold_ticks(net.watchdog_s, hz)
    bound = timing_bound(round(net.timing_window_s * hz), net.timing_fault_rate,
                         net.timing_alarm_p, sc.ticks(None))
    lags = {str(i + 1): stated_lag_ticks(sc, i) for i in range(sc.n)}
    return {
        "horizon_ticks": horizon_ticks(sc),
        "horizon": f"max(freshness_s {net.freshness_s:g} s x {hz:g} Hz, command hold + 3)",
        "command_hold_ticks": hold,
        "command_hold": f"min(253, watchdog_s {net.watchdog_s:g} s x {hz:g} Hz)",
        "heartbeat_ticks": heartbeat_ticks(net.heartbeat_s, hz),
        "heartbeat": f"settle_s {net.settle_s:g} s / 2",
        "deadline_ticks": max(1, round(net.settle_s * hz)),
        "timing_alarm_bound": bound.bound,
        "timing_alarm": bound.describe() + f" before the platform's own rate is measured over "
        f"its first {net.timing_calibrate_s:g} s (then p0 = max({net.timing_fault_rate:g}, "
        f"its Clopper-Pearson upper bound), and at once if that is {CAP:g} or more",
        "stated_sensor_lag_ticks": lags,
    }
