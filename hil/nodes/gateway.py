"""Gateway i: the sensor side of the event-triggered observer feedback.

For every plant output y_k on ``agent/i/y`` it steps the agent's EventTrigger ((aux) and
(event_cond)); on an event it publishes ybar = y_k on ``agent/i/meas``, signed with the
agent's HMAC key (hil.net.auth.Signer), with its own sequence number, its send time and
the t_sim of the sample that fired.

Sequence numbers count events from the sequence number of the first y this process saw
(the plant's tick index: 0 in a normal run), one per event. Since at most one event fires
per y, every meas seq is at most the seq of the y that fired it; a gateway restarted
mid-run starts above every y its predecessor saw, hence above every meas seq it sent: the
controller's replay guard (strictly increasing seq) accepts it at once, without the
restarted process having to learn its predecessor's last number. The jump shows as a gap
(loss) in the recording's meas sequence at the restart.

A controller restarted mid-run has no ybar until the next event, and in steady state the
trigger may stay silent for seconds: the gateway watches its controller's liveliness token
and, when it appears (again), fires on the next y regardless of the condition (as the
trigger does on its very first sample). An extra event only refreshes ybar; it never
weakens (event_cond). A y flagged FLAG_SLIP (its plant applied an older command than the
observer assumes, hil.nodes.plant) fires too, and its measurement carries the flag and its
lag: the controller must account for the model error at the tick it reaches the innovation.

Heartbeat: when no measurement has gone out for ``network.heartbeat_s`` (half of
``settle_s``), the next y sends ybar again, unchanged, signed with the next sequence
number and that y's tick. It changes nothing in the observer (the same ybar), but it tells
the controller that no event is missing up to that tick (FLAG_HEARTBEAT marks it, so that
the report does not count it as an event), so that its detector decides the
tests of a quiet stretch within settle_s, and knows within that bound when data is missing
(lost, jammed, delayed): a silent gateway and a cut link would otherwise look the same.

Requests again: a controller that finds a hole in this gateway's sequence (a measurement
lost on the sensor link) asks for it on ``agent/i/nack`` (hil.nodes.protocol.encode_nack,
repeated until it comes); the gateway keeps the measurements it sent within
``network.freshness_s`` and puts the asked ones again, the same signed bytes, with the
attachment AGAIN. They cross the same link as the first (its losses, its delay, the
attacker's jam), and the controller puts a recovered one back at its tick
(hil.core.history). A request is no authority: at most NACK_MAX numbers each, and a copy
is never accepted twice (the replay guard), so a forged one costs bandwidth only.

The work is a few microseconds, so it runs in the Zenoh callback: a thread hand-over would
add latency to the sensor path for nothing. A y older than the last one seen (duplicate,
reordered) is dropped: the trigger must see the plant's samples in order.
"""

from __future__ import annotations

import copy
import threading
import time
from collections import OrderedDict

import numpy as np
import zenoh
from zenoh.handlers import Callback

from hil.core.trigger import Heartbeat
from hil.net import keyexpr as kx
from hil.net.auth import Signer
from hil.net.codec import FLAG_HEARTBEAT, FLAG_SLIP, SLIP_BITS, CodecError, Kind, decode_expected
from hil.nodes.base import Node, NodeArgs
from hil.nodes.protocol import AGAIN, decode_nack, heartbeat_ticks, sent_log_len
from hil.scenario import assemble
from hil.scenario.load import Scenario

#: The mask of this gateway's one trigger.
FIRE = np.ones(1, dtype=np.bool_)


class GatewayNode(Node):
    kind = "gateway"
    zenoh_rt_priority = 25

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        self.trigger = assemble.triggers(sc, [self.i0])
        self.signer = Signer(self.load_key(), self.run_id, self.agent)
        self.seq: int | None = None  # set by the first y (see the module docstring)
        self.y_seq = -1
        self.events = 0
        self.heartbeats = 0
        self.resyncs = 0
        self.beat = Heartbeat(heartbeat_ticks(sc.cfg.network.heartbeat_s, sc.cfg.tick_hz))
        #: the measurements sent within the freshness window, by seq (asked for again)
        self.sent_log: OrderedDict[int, bytes] = OrderedDict()
        self.log_len = sent_log_len(sc.cfg.network.freshness_s, sc.cfg.tick_hz)
        self.resent = 0
        self.lock = threading.Lock()

    def declare(self) -> None:
        self.pub_meas = self.publisher(self.key("meas"))
        self.subscribe(self.key("y"), self._on_y)
        self.subscribe(self.key("nack"), self._on_nack)
        assert self.session is not None
        self._decls.append(self.session.liveliness().declare_subscriber(
            kx.node_key(self.run_id, f"controller-{self.agent}", "alive"),
            Callback(self._on_controller, indirect=False)))

    def _on_controller(self, sample: zenoh.Sample) -> None:
        """The controller's token appeared: make the next y an event (a fresh ybar)."""
        if sample.kind == zenoh.SampleKind.PUT:
            with self.lock:
                self.trigger.force(FIRE)
                self.resyncs += 1

    def warm_up(self) -> None:
        trigger = copy.deepcopy(self.trigger)
        trigger.step(np.zeros((1, self.sc.p)))
        self.signer.sign(0, 0, 0.0, trigger.ybar[0])

    def _on_y(self, sample: zenoh.Sample) -> None:
        rx = time.time_ns()
        st = self.stats
        st.msgs_in += 1
        try:
            msg = decode_expected(sample.payload.to_bytes(), Kind.Y, self.agent, self.sc.p)
        except CodecError:
            st.reject("malformed")
            return
        st.received("y", msg.t_send_ns, rx)
        with self.lock:
            if msg.seq <= self.y_seq:
                st.reject("replay")
                return
            self.y_seq = msg.seq
            if self.seq is None:
                self.seq = msg.seq
            if msg.flags & FLAG_SLIP:
                self.trigger.force(FIRE)  # the controller must know at this very tick
            flags = msg.flags & SLIP_BITS
            if self.trigger.step(msg.values[None, :])[0]:
                self.events += 1
            elif self.beat.due(msg.seq):
                self.heartbeats += 1  # ybar unchanged, sent again (module docstring)
                flags |= FLAG_HEARTBEAT
            else:
                return
            payload = self.signer.sign(self.seq, time.time_ns(), msg.t_sim, self.trigger.ybar[0],
                                       flags)
            self.sent_log[self.seq] = payload
            if len(self.sent_log) > self.log_len:
                self.sent_log.popitem(last=False)
            self.seq += 1
            self.beat.sent = msg.seq
            self.pub_meas.put(payload)  # under the lock: sent in sequence order

    def _on_nack(self, sample: zenoh.Sample) -> None:
        """A controller asks for measurements again (module docstring)."""
        try:
            seqs = decode_nack(sample.payload.to_bytes())
        except ValueError:
            self.stats.reject("malformed_nack")
            return
        with self.lock:
            again = [self.sent_log[s] for s in seqs if s in self.sent_log]
            for payload in again:
                self.pub_meas.put(payload, attachment=AGAIN)
            self.resent += len(again)

    def health(self) -> dict[str, object]:
        return {"events": self.events, "heartbeats": self.heartbeats, "resent": self.resent,
                "eta": float(self.trigger.eta[0]),
                "resyncs": self.resyncs}
