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
5. publish u and yhat every tick and status every ``record.status_every`` ticks (the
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
from hil.net.codec import FLAG_SLIP, STATUS_FIELDS, CodecError, Kind, decode, encode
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
    tm = step.terms
    vals = {"mode": step.mode[0], "alarm": step.alarm[0], "flag": tm.flag[0],
            "armed": tm.armed[0], "violation": tm.violation[0], "S": tm.S[0], "dS": tm.dS[0],
            "supply": tm.supply[0], "statistic": tm.statistic[0],
            "threshold": tm.threshold[0]}
    vals.update({f: counts.get(r, 0) for f, r in COUNTERS.items()})
    lead = np.array([float(vals.get(f, 0.0)) for f in STATUS_FIELDS])
    return np.concatenate([lead, step.uahat[0]])


class ControllerNode(Node):
    kind = "controller"
    paced = True
    rt_priority = 20
    phase = 0.5

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        self.bank = assemble.controllers(sc, [self.i0], args.defense)
        self.verifier = Verifier(self.load_key(), self.run_id, self.agent,
                                 sc.cfg.network.freshness_s, n_values=sc.p)
        self.K = sc.cfg.control.K
        self.L = sc.graph.laplacian[self.i0: self.i0 + 1]
        self.neighbours = sc.graph.neighbours(self.i0)
        self.yhat_all = np.zeros((sc.n, sc.p))
        self.yhat_seq = [-1] * sc.n
        self.ybar: Array | None = None
        self.ybar_tick: int | None = None  # the plant tick of the sample ybar holds
        #: verified measurements not yet used: (plant tick, values, slip flag), in order
        self.meas_ahead: deque[tuple[int, Array, bool]] = deque()
        self.tick_hz = sc.cfg.tick_hz
        self.late_meas = 0
        self.meas_in: deque[tuple[bytes, int]] = deque()
        self.yhat_in: deque[tuple[int, bytes, int]] = deque()
        self.status_every = sc.cfg.record.status_every
        self.seq = 0
        self.waiting_ticks = 0
        self.rearms = 0
        self.alarms = 0
        self.last: ControlStep | None = None

    def declare(self) -> None:
        self.pub_u = self.publisher(self.key("u"))
        self.pub_yhat = self.publisher(self.key("yhat"))
        self.pub_status = self.publisher(self.key("status"))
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
        One of an earlier tick arrived after the tick that should have used it, which then
        ran on the previous ybar: a model error of the observer (``late_meas``), after
        which, as after a command slip (FLAG_SLIP, see hil.nodes.plant), the detector's
        bound does not hold and it arms again (``rearms``).
        """
        while self.meas_in:
            payload, rx = self.meas_in.popleft()
            self.stats.msgs_in += 1
            msg, _ = self.verifier.check(payload)
            if msg is None:
                continue  # counted by the verifier (a wrong size too); never reaches the observer
            self.stats.received("meas", msg.t_send_ns, rx)
            self.meas_ahead.append((round(msg.t_sim * self.tick_hz), msg.values.copy(),
                                    bool(msg.flags & FLAG_SLIP)))
        ahead, fault = self.meas_ahead, False
        while ahead and ahead[0][0] <= k:
            k_y, self.ybar, slip = ahead.popleft()
            late = k_y < k and self.ybar_tick is not None
            self.late_meas += int(late)
            fault = fault or slip or late
            self.ybar_tick = k_y
        if fault:
            self.bank.detector.rearm(np.ones(1, dtype=np.bool_))
            self.rearms += 1

    def _take_yhat(self) -> None:
        while self.yhat_in:
            j, payload, rx = self.yhat_in.popleft()
            self.stats.msgs_in += 1
            try:
                msg = decode(payload)
            except CodecError:
                self.stats.reject("malformed_yhat")
                continue
            if msg.kind is not Kind.YHAT or msg.agent != j + 1 or msg.values.size != self.sc.p:
                self.stats.reject("malformed_yhat")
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
        self.yhat_all[self.i0] = bank.observer.output()[0]
        un = consensus_input(self.K, self.L, self.yhat_all)
        step = bank.step(self.ybar[None, :], un)
        self.alarms += int(step.raised[0])
        self.last = step
        now = time.time_ns()
        a, seq = self.agent, k  # the tick index: a restarted controller continues it
        self.pub_u.put(encode(Kind.U, a, seq, now, t, step.u[0]))
        self.pub_yhat.put(encode(Kind.YHAT, a, seq, now, t, step.yhat[0]))
        if seq % self.status_every == 0:
            self.pub_status.put(encode(Kind.STATUS, a, seq // self.status_every, now, t,
                                       status_vector(step, self.verifier.counts)))
        self.seq += 1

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
                                  "steps": self.seq, "waiting_ticks": self.waiting_ticks,
                                  "alarms": self.alarms, "rearms": self.rearms,
                                  "late_meas": self.late_meas}
        if last is not None:
            doc.update(mode=int(last.mode[0]), alarm=bool(last.alarm[0]),
                       armed=bool(last.terms.armed[0]))
        return doc
