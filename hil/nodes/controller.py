"""Controller i: verification, observer, detector, estimator and switching law, at its tick.

Inputs (callbacks only enqueue): signed measurements on ``agent/i/meas`` and the estimated
outputs yhat_j of the neighbours j that row i of the Laplacian names (``agent/j/yhat``).

Tick k runs half a period after the plant's tick k (``phase = 0.5``): by then the
measurement fired by y_k has normally crossed plant -> gateway -> controller, and the u
computed now crosses controller -> attacker -> plant before the plant's tick k + 1. Per
tick, in the simulator's order (hil.sim.engine):

1. verify every queued measurement (hil.net.auth.Verifier: tag, agent, replay, freshness);
   an accepted one becomes ybar, a rejected one is counted by reason and never touches the
   observer;
2. take the newest yhat of each neighbour;
3. u^n_i = consensus_input(K, L[i], yhat_all) with this agent's own current observer
   output in row i;
4. ControllerBank.step(ybar, u^n): observer, detector, estimator, switching law;
5. publish u and yhat every tick and status every ``record.status_every`` ticks (a pack
   every ``record.pack_s``, hil.nodes.packer; the
   STATUS_FIELDS layout of hil.net.codec, values as hil.sim.record writes them, with the
   verifier's counters). Their sequence number is the tick index k, so that a controller
   restarted mid-run (a fresh process: fresh observer, and a detector that must re-arm
   before it can flag) continues above its predecessor's and its neighbours, which keep
   only the newest yhat, accept its yhat at once.

Until the first measurement has been accepted there is no ybar, and the controller only
counts the tick (health ``waiting_ticks``): stepping the observer on a made-up ybar would
start it on a false transient.
"""

from __future__ import annotations

import copy
import time
from collections import deque

import numpy as np

from hil.core.controller import ControlStep, consensus_input
from hil.net.auth import Verifier
from hil.net.codec import (
    LAG_OLDER,
    STATUS_STATE,
    CodecError,
    Kind,
    decode_expected,
    encode,
    slip_lag,
    status_rows,
)
from hil.nodes.base import Node, NodeArgs
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray
#: After the last tick, how long to wait for measurements still in flight (counted only).
DRAIN_S = 0.2

#: Status field -> verifier reason whose count it carries.
COUNTERS = {"accepted": "ok", "rejected_tag": "tag", "rejected_agent": "agent",
            "rejected_replay": "replay", "rejected_stale": "stale",
            "rejected_malformed": "malformed"}


def status_vector(step: ControlStep, counts: dict[str, int]) -> Array:
    """STATUS values of one controller tick (N = 1): STATUS_FIELDS then uahat."""
    state = {f: getattr(step if f in ("mode", "alarm") else step.terms, f)[0]
             for f in STATUS_STATE}
    return status_rows({**state, **{f: counts.get(r, 0) for f, r in COUNTERS.items()}},
                       step.uahat[0])


class ControllerNode(Node):
    kind = "controller"
    paced = True
    rt_priority = 20
    phase = 0.5

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        #: the detector decides a tick's test this many ticks after it (network.settle_s)
        self.settle_ticks = round(sc.cfg.network.settle_s * sc.cfg.tick_hz)
        self.bank = assemble.controllers(sc, [self.i0], args.defense, self.settle_ticks)
        self.unsettled = 0
        self.newest_meas = -1  # the newest plant tick a measurement has come for
        self.verifier = Verifier(self.load_key(), self.run_id, self.agent,
                                 sc.cfg.network.freshness_s, n_values=sc.p)
        self.K = sc.cfg.control.K
        self.L = sc.graph.laplacian[self.i0: self.i0 + 1]
        self.neighbours = sc.graph.neighbours(self.i0)
        self.yhat_all = np.zeros((sc.n, sc.p))
        self.yhat_seq = [-1] * sc.n
        self.ybar: Array | None = None
        #: verified measurements not yet used: (plant tick, values, slip lag), in order
        self.meas_ahead: deque[tuple[int, Array, int | None]] = deque()
        loop = sc.designs[self.i0].loop
        self.Bd, self.Hd = loop.Bd, loop.Hd
        #: the commands sent, by seq (the last LAG_OLDER ticks): what a slip applied
        self.u_sent: dict[int, Array] = {}
        self.model_errors = 0
        self.tick_hz = sc.cfg.tick_hz
        self.late_meas = 0
        self.meas_in: deque[tuple[bytes, int]] = deque()
        self.yhat_in: deque[tuple[int, bytes, int]] = deque()
        self.status_every = sc.cfg.record.status_every
        self.steps = 0  # control steps taken (health "steps")
        self.waiting_ticks = 0
        self.rearms = 0
        self.alarms = 0
        self.last: ControlStep | None = None

    def declare(self) -> None:
        self.pub_u = self.publisher(self.key("u"))
        self.pub_yhat = self.publisher(self.key("yhat"))
        self.pub_status = self.packed(self.key("status"), self.sc.cfg.tick_hz / self.status_every)
        meas_in, yhat_in = self.meas_in, self.yhat_in
        self.subscribe(self.key("meas"),
                       lambda s: meas_in.append((s.payload.to_bytes(), time.time_ns())))
        for j in self.neighbours:
            self.subscribe(self.key("yhat", j + 1),
                           lambda s, j=j: yhat_in.append((j, s.payload.to_bytes(),
                                                          time.time_ns())))

    def warm_up(self) -> None:
        bank = copy.deepcopy(self.bank)
        un = consensus_input(self.K, self.L, self.yhat_all)
        step = bank.step(np.zeros((1, self.sc.p)), un)
        encode(Kind.STATUS, self.agent, 0, 0, 0.0, status_vector(step, self.verifier.counts))

    def _take_meas(self, k: int) -> None:
        """Verify what arrived; use, in order, the measurements of plant ticks up to k.

        A measurement is for the plant tick whose sample fired it (its t_sim): one of a
        later tick (this controller woke late) waits for that tick, as in the simulator.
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
        while self.meas_in:
            payload, rx = self.meas_in.popleft()
            self.stats.msgs_in += 1
            msg, _ = self.verifier.check(payload)
            if msg is None:
                continue  # counted by the verifier (a wrong size too); never reaches the observer
            self.stats.received("meas", msg.t_send_ns, rx)
            k_y = round(msg.t_sim * self.tick_hz)
            self.meas_ahead.append((k_y, msg.values.copy(), slip_lag(msg.flags)))
            self.newest_meas = max(self.newest_meas, k_y)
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

    def _take_yhat(self) -> None:
        while self.yhat_in:
            j, payload, rx = self.yhat_in.popleft()
            self.stats.msgs_in += 1
            try:
                msg = decode_expected(payload, Kind.YHAT, j + 1, self.sc.p)
            except CodecError:
                self.stats.reject("malformed_yhat")  # "malformed" counts measurements
                continue
            self.stats.received("yhat", msg.t_send_ns, rx)
            if msg.seq > self.yhat_seq[j]:
                self.yhat_seq[j] = msg.seq
                self.yhat_all[j] = msg.values

    def tick(self, k: int, t: float) -> None:
        self._take_meas(k)
        self._take_yhat()
        if self.ybar is None:
            self.waiting_ticks += 1
            return
        bank = self.bank
        # measurements arrive in order: every test up to the newest one's tick is final
        bank.detector.settle(k - self.newest_meas)
        self.yhat_all[self.i0] = bank.observer.output()[0]
        un = consensus_input(self.K, self.L, self.yhat_all)
        step = bank.step(self.ybar[None, :], un)
        self.alarms += int(step.raised[0])
        self.last = step
        now = time.time_ns()
        a, seq = self.agent, k  # the tick index: a restarted controller continues it
        self.pub_u.put(encode(Kind.U, a, seq, now, t, step.u[0]))
        self.u_sent[seq] = step.u[0].copy()
        self.u_sent.pop(seq - LAG_OLDER - 2, None)
        self.pub_yhat.put(encode(Kind.YHAT, a, seq, now, t, step.yhat[0]))
        if seq % self.status_every == 0:
            self.pub_status.add(encode(Kind.STATUS, a, seq // self.status_every, now, t,
                                       status_vector(step, self.verifier.counts)))
        self.steps += 1

    def finish(self) -> None:
        """Verify (and count) what arrived after the last tick, so that the final health
        accounts for every measurement the gateway sent (none reaches the observer)."""
        time.sleep(DRAIN_S)
        self._take_meas(-1)
        self._take_yhat()

    def health(self) -> dict[str, object]:
        last = self.last
        counts = self.verifier.counts
        rejected = dict(self.stats.rejected)
        rejected.update({r: c for r, c in counts.items() if r != "ok" and c})
        doc: dict[str, object] = {"accepted": counts["ok"], "rejected": rejected,
                                  "steps": self.steps, "waiting_ticks": self.waiting_ticks,
                                  "alarms": self.alarms, "rearms": self.rearms,
                                  "model_errors": self.model_errors,
                                  "unsettled": self.unsettled,
                                  "late_meas": self.late_meas}
        if last is not None:
            doc.update(mode=int(last.mode[0]), alarm=bool(last.alarm[0]),
                       armed=bool(last.terms.armed[0]))
        return doc
