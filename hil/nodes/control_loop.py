"""Controller i's per-tick step, fed decoded inputs: what a controller node runs at each
tick (hil.nodes.controller) and what ``hil rerun`` drives from a recording
(hil.sim.rerun), so that both run one piece of code.

No I/O and no clock: the caller verifies a measurement (or trusts a recorded one) and hands
it over with ``measurement``, hands a neighbour's yhat over with ``neighbour``, and calls
``step(k)`` at tick k. The step uses, in order, the measurements of plant ticks up to k
that it has been given, takes the newest yhat of each neighbour, computes u^n with this
agent's own current observer output in row i and runs ControllerBank.step (observer,
detector, estimator, switching law). docs/design.md, note 15, says why late measurements
and slips are model errors of known size.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from hil.core.controller import ControllerBank, ControlStep, consensus_input
from hil.net.codec import LAG_OLDER, Message, slip_lag
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray


class ControlLoop:
    """Observer, detector, estimator and switching law of one agent, one tick at a time.

    Counters (the node's health): ``steps`` control steps taken, ``waiting_ticks`` ticks
    before the first measurement, ``alarms`` alarms raised, ``late_meas`` measurements used
    after their tick, ``model_errors`` and ``rearms`` timing faults of known and unknown
    size, ``unsettled`` decided tests that a late measurement showed wrong.
    """

    def __init__(self, sc: Scenario, i0: int, defense: bool = True) -> None:
        self.i0 = i0
        #: the detector decides a tick's test this many ticks after it (network.settle_s)
        self.settle_ticks = round(sc.cfg.network.settle_s * sc.cfg.tick_hz)
        self.bank: ControllerBank = assemble.controllers(sc, [i0], defense, self.settle_ticks)
        self.tick_hz = sc.cfg.tick_hz
        self.K = sc.cfg.control.K
        self.L = sc.graph.laplacian[i0: i0 + 1]
        self.neighbours = sc.graph.neighbours(i0)
        self.yhat_all = np.zeros((sc.n, sc.p))
        self.yhat_seq = [-1] * sc.n
        self.ybar: Array | None = None
        self.newest_meas = -1  # the newest plant tick a measurement has come for
        #: measurements given and not yet used: (plant tick, values, slip lag), in order
        self.meas_ahead: deque[tuple[int, Array, int | None]] = deque()
        loop = sc.designs[i0].loop
        self.Bd, self.Hd = loop.Bd, loop.Hd
        #: the commands computed, by tick (the last LAG_OLDER ticks): what a slip applied
        self.u_sent: dict[int, Array] = {}
        self.steps = 0
        self.waiting_ticks = 0
        self.alarms = 0
        self.late_meas = 0
        self.model_errors = 0
        self.rearms = 0
        self.unsettled = 0
        self.last: ControlStep | None = None

    def measurement(self, msg: Message) -> None:
        """An authenticated measurement: it is for the plant tick whose sample fired it (its
        t_sim), and waits for that tick if it came early."""
        k_y = round(msg.t_sim * self.tick_hz)
        self.meas_ahead.append((k_y, msg.values.copy(), slip_lag(msg.flags)))
        self.newest_meas = max(self.newest_meas, k_y)

    def neighbour(self, j: int, msg: Message) -> None:
        """A yhat of neighbour j (0-based); only a newer one than held replaces it."""
        if msg.seq > self.yhat_seq[j]:
            self.yhat_seq[j] = msg.seq
            self.yhat_all[j] = msg.values

    def take(self, k: int) -> None:
        """Use, in order, the measurements of plant ticks up to k.

        Two timing faults are model errors of the observer, learned after the fact, whose
        size the controller knows; it adds their share to its detector's bound
        (PassivityDetector.model_error; docs/design.md, note 15):

        * a late measurement (of a tick before k, ``late_meas``): the ticks since its own
          ran on the previous ybar, each an extra Hd (ybar_new - ybar_held) of estimation
          error; and their own tests stood on an event error beyond e_max, so they are
          withdrawn where not yet decided (a test is decided once a measurement of its tick
          or a later one has come, which shows none is still on its way, and at the latest
          ``settle_ticks`` after it; those decided already are counted, ``unsettled``);
        * a slip (FLAG_SLIP, hil.nodes.plant): its plant applied the command of ``lag``
          ticks earlier (or none) over the tick the sample ends, an extra Bd (u_applied -
          u_assumed), both commands this controller's own (the attacker's share is the
          attack's).

        An error of unknown size (a command older than this controller remembers) starts
        the arming over (``rearms``).
        """
        ahead, used = self.meas_ahead, []
        while ahead and ahead[0][0] <= k:
            used.append(ahead.popleft())
        if not used:
            return
        size, held = 0.0, self.ybar
        for i, (k_y, y, lag) in enumerate(used):
            if lag != 0:
                size += self._slip_size(k_y, lag)
            stale = (used[i + 1][0] if i + 1 < len(used) else k) - k_y
            if held is not None and stale > 0:
                self.late_meas += 1
                size += stale * float(np.linalg.norm(self.Hd @ (y - held)))
                self.unsettled += self.bank.detector.void(k - k_y - stale + 1, k - k_y)
        self.ybar = used[-1][1]
        if size > 0.0:
            self.bank.detector.model_error(np.array([size]))
            if np.isfinite(size):
                self.model_errors += 1
            else:
                self.rearms += 1

    def _slip_size(self, k_y: int, lag: int | None) -> float:
        """||Bd (u_applied - u_assumed)|| of a slip over the tick plant sample k_y ends."""
        assumed = self.u_sent.get(k_y - 2)
        if lag is None:  # fail-safe zero
            applied = None if assumed is None else np.zeros_like(assumed)
        else:
            applied = self.u_sent.get(k_y - 2 - lag) if lag < LAG_OLDER else None
        if assumed is None or applied is None:
            return float("inf")
        return float(np.linalg.norm(self.Bd @ (applied - assumed)))

    def consensus(self, yhat_all: Array) -> Array:
        """u^n of this agent for the yhat of all N agents, its own row first set (in
        ``yhat_all``) to its observer's current output."""
        yhat_all[self.i0] = self.bank.observer.output()[0]
        return consensus_input(self.K, self.L, yhat_all)

    def step(self, k: int) -> ControlStep | None:
        """Tick k: take the measurements due (``take``), then one control step; None while
        no measurement has come yet (stepping the observer on a made-up ybar would start it
        on a false transient: the tick is only counted)."""
        self.take(k)
        if self.ybar is None:
            self.waiting_ticks += 1
            return None
        bank = self.bank
        # measurements arrive in order: every test up to the newest one's tick is final
        bank.detector.settle(k - self.newest_meas)
        step = bank.step(self.ybar[None, :], self.consensus(self.yhat_all))
        self.alarms += int(step.raised[0])
        self.last = step
        self.u_sent[k] = step.u[0].copy()
        self.u_sent.pop(k - LAG_OLDER - 2, None)
        self.steps += 1
        return step
