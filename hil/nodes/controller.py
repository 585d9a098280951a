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
4. ControllerBank.step(ybar, u^n): observer, detector, estimator, switching law (steps
   3 and 4 and the use of measurements by their tick are hil.nodes.control_loop's
   ControlLoop.step, which ``hil rerun`` drives from a recording too);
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
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from hil.core.controller import ControlStep
from hil.net.auth import Verifier
from hil.net.codec import (
    STATUS_STATE,
    CodecError,
    Kind,
    Message,
    decode_expected,
    encode,
    peek,
    slip_flags,
    status_rows,
)
from hil.net.jam import JamError, parse_state
from hil.nodes.base import Node, NodeArgs
from hil.nodes.control_loop import ControlLoop
from hil.nodes.link import ImpairedLink, spec_for
from hil.nodes.protocol import AGAIN, StartInfo, encode_nack
from hil.scenario.load import Scenario

Array = np.ndarray
#: After the last tick, how long to wait for measurements still in flight (counted only).
DRAIN_S = 0.2

#: Status field -> verifier reason whose count it carries.
COUNTERS = {"accepted": "ok", "rejected_tag": "tag", "rejected_agent": "agent",
            "rejected_replay": "replay", "rejected_stale": "stale",
            "rejected_malformed": "malformed"}


def _again(sample: zenoh.Sample) -> bool:
    """Whether a measurement is one the gateway put again on request (hil.nodes.gateway)."""
    a = sample.attachment
    return a is not None and a.to_bytes() == AGAIN


def status_vector(step: ControlStep, counts: dict[str, int],
                  network: dict[str, float] | None = None) -> Array:
    """STATUS values of one controller tick (N = 1): STATUS_FIELDS then uahat;
    ``network`` the STATUS_NETWORK fields (degraded bits, timing alarm)."""
    state = {f: getattr(step if f in ("mode", "alarm") else step.terms, f)[0]
             for f in STATUS_STATE}
    return status_rows({**state, **{f: counts.get(r, 0) for f, r in COUNTERS.items()},
                        **(network or {})}, step.uahat[0])


class ControllerNode(Node):
    kind = "controller"
    paced = True
    rt_priority = 20
    phase = 0.5

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        #: the per-tick step, fed what this node verified and decoded
        self.loop = ControlLoop(sc, self.i0, args.defense)
        self.verifier = Verifier(self.load_key(), self.run_id, self.agent,
                                 sc.cfg.network.freshness_s, n_values=sc.p)
        #: (payload, receive time, and whether it is a copy asked for again: optional)
        self.meas_in: deque[tuple] = deque()
        self.yhat_in: deque[tuple[int, bytes, int]] = deque()
        self.status_every = sc.cfg.record.status_every
        #: the receiving ends of the impaired links (hil.nodes.link), by link name
        self.links: dict[str, ImpairedLink] = {}

    def declare(self) -> None:
        self.pub_u = self.publisher(self.key("u"))
        self.pub_yhat = self.publisher(self.key("yhat"))
        self.pub_status = self.packed(self.key("status"), self.sc.cfg.tick_hz / self.status_every)
        meas_in, yhat_in = self.meas_in, self.yhat_in
        # the sensor link always has its receiving end: a jam (hil attack jam) may come
        # items: (payload, asked again: the AGAIN attachment), hil.nodes.gateway
        sensor = self._link(f"sensor/{self.agent}", "sensor",
                            lambda item, rx: meas_in.append((item[0], rx, item[1])),
                            always=True,
                            sent_ns=lambda item: (peek(item[0]) or (0, 0))[1])
        assert sensor is not None
        self.subscribe(self.key("meas"), lambda s: sensor.arrive(
            (b := s.payload.to_bytes(), _again(s)), time.time_ns(), len(b)))
        self.pub_nack = self.publisher(self.key("nack"))
        self.subscribe(self.key("jam"), self._on_jam)
        for j in self.loop.neighbours:
            link = self._link(f"neighbour/{j + 1}->{self.agent}", "neighbour",
                              lambda p, rx, j=j: yhat_in.append((j, p, rx)))
            if link is not None:
                self.subscribe(self.key("yhat", j + 1), lambda s, link=link: link.arrive(
                    b := s.payload.to_bytes(), time.time_ns(), len(b)))
                continue
            self.subscribe(self.key("yhat", j + 1),
                           lambda s, j=j: yhat_in.append((j, s.payload.to_bytes(),
                                                          time.time_ns())))

    def _link(self, name: str, kind: str, deliver: Callable[[Any, int], None],
              always: bool = False,
              sent_ns: Callable[[Any], int] | None = None) -> ImpairedLink | None:
        """The receiving end of link ``name`` (None when its spec changes nothing and it
        need not exist: the callback then enqueues as it always did)."""
        spec = spec_for(self.sc, kind, self.agent)
        if spec.identity and not always:
            return None
        link = self.links[name] = ImpairedLink(
            name, spec, self.sc.seed, deliver,
            sent_ns=sent_ns or (lambda p: (peek(p) or (0, 0))[1]),  # type: ignore[misc]
            # above the tick: a release is a deque append, and a late one is a late input
            rt_priority=self.rt_priority + 1 if self.args.realtime else None)
        return link

    def _on_jam(self, sample: zenoh.Sample) -> None:
        """The jammer's windows for this agent's sensor link (hil.net.jam)."""
        try:
            windows = parse_state(sample.payload.to_bytes(), self.agent)
        except JamError:
            self.stats.reject("jam")
            return
        self.links[f"sensor/{self.agent}"].jam(windows)

    def started(self, start: StartInfo) -> None:
        for link in self.links.values():
            link.t0_ns = start.t0_ns

    def warm_up(self) -> None:
        """Every kernel a run calls, on a copy of the loop: a forward step, a late
        measurement's re-run and a slip's (a kernel loaded at a run's first re-run would
        stall that tick by the load, ~0.2 s, in every controller at once)."""
        loop = copy.deepcopy(self.loop)
        p, dt = self.sc.p, self.sc.dt
        meas = lambda seq, k, flags=0: Message(  # noqa: E731
            Kind.MEAS, self.agent, seq, 0, k * dt, np.zeros(p), flags)
        loop.measurement(meas(0, 0))
        for k in range(3):
            loop.step(k)
        loop.measurement(meas(2, 2, slip_flags(1)))  # late, and a slip
        step = loop.step(3)
        loop.wanted(3)
        assert step is not None and loop.reruns == 1
        encode(Kind.STATUS, self.agent, 0, 0, 0.0, status_vector(step, self.verifier.counts))

    def _receive_meas(self) -> None:
        """Verify what arrived; an accepted measurement goes to the loop, which uses it at
        the tick it was taken (ControlLoop.take), a rejected one is counted by reason."""
        while self.meas_in:
            payload, rx, *again = self.meas_in.popleft()
            self.stats.msgs_in += 1
            msg, _ = self.verifier.check(payload, bool(again and again[0]))
            if msg is None:
                continue  # counted by the verifier (a wrong size too); never reaches the observer
            self.stats.received("meas", msg.t_send_ns, rx)
            self.loop.measurement(msg)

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
            self.loop.neighbour(j, msg)

    def tick(self, k: int, t: float) -> None:
        self._receive_meas()
        self._take_yhat()
        step = self.loop.step(k)
        wanted = self.loop.wanted(k)
        if wanted:  # holes in the gateway's sequence: ask for them again
            self.pub_nack.put(encode_nack(wanted))
        if step is None:
            return
        now = time.time_ns()
        a, seq = self.agent, k  # the tick index: a restarted controller continues it
        self.pub_u.put(encode(Kind.U, a, seq, now, t, step.u[0]))
        self.pub_yhat.put(encode(Kind.YHAT, a, seq, now, t, step.yhat[0]))
        if seq % self.status_every == 0:
            loop = self.loop
            self.pub_status.add(encode(Kind.STATUS, a, seq // self.status_every, now, t,
                                       status_vector(step, self.verifier.counts, {
                                           "degraded": loop.degraded_bits,
                                           "timing_alarm": loop.timing.alarm})))

    def finish(self) -> None:
        """Verify (and count) what arrived after the last tick, so that the final health
        accounts for every measurement the gateway sent (none reaches the observer)."""
        time.sleep(DRAIN_S)
        for link in self.links.values():
            link.close()
        self._receive_meas()
        self._take_yhat()

    def health(self) -> dict[str, object]:
        loop = self.loop
        last = loop.last
        counts = self.verifier.counts
        rejected = dict(self.stats.rejected)
        rejected.update({r: c for r, c in counts.items() if r not in ("ok", "again") and c})
        timing = loop.timing
        doc: dict[str, object] = {"accepted": counts["ok"], "rejected": rejected,
                                  "steps": loop.steps, "waiting_ticks": loop.waiting_ticks,
                                  "alarms": loop.alarms, "late_meas": loop.late_meas,
                                  "slips_seen": loop.slips, "reruns": loop.reruns,
                                  "rerun_ticks": loop.rerun_ticks, "refused": loop.refused,
                                  "lost_meas": loop.lost, "recovered": loop.recovered,
                                  "copies": counts["again"] + loop.copies,
                                  "degraded": dict(loop.degraded),
                                  "degraded_now": list(loop.degraded_now),
                                  "timing_alarm": timing.alarm,
                                  "timing_alarm_tick": timing.raised_at,
                                  "timing_peak": timing.peak,
                                  "timing_bound": timing.bound.bound,
                                  "timing_calibration": timing.measured,
                                  "links": {n: k.health() for n, k in self.links.items()}}
        if last is not None:
            doc.update(mode=int(last.mode[0]), alarm=bool(last.alarm[0]),
                       armed=bool(last.terms.armed[0]))
        return doc
