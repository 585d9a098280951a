"""The simulator with the scenario's links: sensor and actuator links in virtual time, run
through the networked controller's own code.

hil.sim.engine is the reference of the ideal loop (every measurement at its tick). When a
scenario gives ``[network.links.sensor]`` or an actuator link (``[network.links.actuator]``,
or ``[network]`` latency_ms / jitter_ms / loss), ``hil sim`` runs this instead, so that a
delayed, jittered or lossy link has a deterministic reference. Each tick k (t = k dt):

1. plant tick k (time k dt): the commands the actuator links released by then go to each
   plant's ActuatorPolicy (hil.core.actuator, the plant node's rule), which takes the
   newest of a tick up to k - 1 within the command hold; y_k = C x_k, with the slip its
   policy reports on the input applied over the tick that ended;
2. gateway: (aux) and (event_cond) on y_k (a slip's sample forces an event, as the gateway
   node does); on an event or a heartbeat (hil.core.trigger.Heartbeat) a measurement of
   tick k enters the sensor link at k dt: dropped, or released after its delay;
3. controller tick k (time (k + 1/2) dt: the networked controller's phase): each agent's
   ControlLoop (hil.nodes.control_loop, the controller node's own per-tick step, with its
   exact re-run of late data) is handed the measurements released by then in release order
   and its neighbours' current yhat (no neighbour link: the reference's same-tick reading),
   and steps; before its first measurement it sends nothing;
4. attacker: u^c = u + u^a(t_k) enters the actuator link at (k + 1/2) dt;
5. the holes a controller asks for again (ControlLoop.wanted) are sent again by their
   gateway at once, into the same sensor link (the request itself crosses no modelled link).

Each link's generator is seeded as in the networked run (hil.net.impair.link_rng with the
link's name, ``sensor/i`` and ``actuator/i``), so the n-th message of a link meets the same
fate in both. Not modelled: jams, the neighbour links, the plants' watchdog beyond the
command hold (which bounds what a plant applies either way).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

from hil.core.actuator import ActuatorPolicy, pending_ticks
from hil.core.trigger import Heartbeat
from hil.net.codec import FLAG_HEARTBEAT, STATUS_STATE, Kind, Message, slip_flags
from hil.net.impair import LinkModel, LinkSpec, link_rng
from hil.nodes.control_loop import ControlLoop
from hil.nodes.link import spec_for
from hil.nodes.protocol import command_hold_ticks, heartbeat_ticks, sent_log_len
from hil.scenario import assemble
from hil.scenario.load import Scenario
from hil.sim.engine import Trace, _alloc

Array = np.ndarray


def has_links(sc: Scenario) -> bool:
    """Whether the scenario's sensor or actuator link changes anything (then ``hil sim``
    runs NetworkedSimulation)."""
    return any(not spec_for(sc, kind, a).identity
               for kind in ("sensor", "actuator") for a in range(1, sc.n + 1))


@dataclass
class _Link:
    """One link in virtual time: its model (None: identity) and what is on its way."""

    model: LinkModel | None
    queue: list[tuple[int, int, object]] = field(default_factory=list)
    sent: int = 0

    def send(self, t_ns: int, item: object, size: int = 64) -> None:
        times = (t_ns,) if self.model is None else self.model.fate(t_ns, size)
        for r in times:
            heapq.heappush(self.queue, (r, self.sent, item))
            self.sent += 1

    def due(self, t_ns: int) -> list[object]:
        out = []
        while self.queue and self.queue[0][0] <= t_ns:
            out.append(heapq.heappop(self.queue)[2])
        return out


def _link(sc: Scenario, kind: str, agent: int) -> _Link:
    spec: LinkSpec = spec_for(sc, kind, agent)
    return _Link(None if spec.identity else LinkModel(spec, link_rng(sc.seed, f"{kind}/{agent}")))


class NetworkedSimulation:
    """A run of the scenario with its links (module docstring); the Trace of Simulation."""

    def __init__(self, sc: Scenario, attacks: bool = True, defense: bool = True) -> None:
        self.sc = sc
        n, p, net, hz = sc.n, sc.p, sc.cfg.network, sc.cfg.tick_hz
        everyone = list(range(n))
        self.plants = assemble.plants(sc, everyone)
        self.triggers = assemble.triggers(sc, everyone)
        self.sensors = assemble.sensors(sc, everyone)
        self.loops = [ControlLoop(sc, i, defense) for i in everyone]
        self.schedule = assemble.schedule(sc, None if attacks else [])
        hold = command_hold_ticks(net.watchdog_s, hz)
        self.policies = [ActuatorPolicy(p, hold, pending_ticks(hz)) for _ in everyone]
        self.beats = [Heartbeat(heartbeat_ticks(net.heartbeat_s, hz)) for _ in everyone]
        self.sensor = [_link(sc, "sensor", i + 1) for i in everyone]
        self.actuator = [_link(sc, "actuator", i + 1) for i in everyone]
        self.meas_seq = [0] * n
        #: each gateway's measurements within the freshness window, by seq (asked again)
        self.sent_log: list[dict[int, Message]] = [{} for _ in everyone]
        self.log_len = sent_log_len(net.freshness_s, hz)

    def run(self, duration: float | None = None) -> Trace:
        sc = self.sc
        T, n, p, dt = sc.ticks(duration), sc.n, sc.p, sc.dt
        b = _alloc(T, n, p, self.plants.M)
        uc = np.zeros((n, p))
        for k in range(T):
            t, t_ns = k * dt, round(k * dt * 1e9)
            slips = self._plant_tick(k, t_ns, uc)
            b["x"][k] = self.plants.x
            y = assemble.read_all(self.sensors, k, self.plants.output())
            b["y"][k] = y
            self._gateways(k, t, t_ns, y, slips, b["event"][k])
            self.plants.step(uc)  # the input taken at this tick, over tick k -> k + 1
            ua = self.schedule.inject(t, y)
            self._controllers(k, t, round((k + 0.5) * dt * 1e9), ua, b)
        return Trace(t=np.arange(T) * dt, **b, meta={"dt": dt, "ticks": T, "links": True})

    def _plant_tick(self, k: int, t_ns: int, uc: Array) -> list[tuple[bool, int | None]]:
        out = []
        for i, pol in enumerate(self.policies):
            for seq, values in self.actuator[i].due(t_ns):  # type: ignore[misc]
                pol.offer(seq, values)
            pol.take(k - 1)
            out.append(pol.tick(k))
            uc[i] = pol.uc
        return out

    def _gateways(self, k: int, t: float, t_ns: int, y: Array,
                  slips: list[tuple[bool, int | None]], event: Array) -> None:
        trig = self.triggers
        trig.force(np.array([s for s, _ in slips]))  # the controller must know at once
        event[:] = trig.step(y)
        for i, beat in enumerate(self.beats):
            flags = slip_flags(slips[i][1]) if slips[i][0] else 0
            if not event[i]:
                if not beat.due(k):
                    continue
                flags |= FLAG_HEARTBEAT
            beat.sent = k
            msg = Message(Kind.MEAS, i + 1, self.meas_seq[i], t_ns, t, trig.ybar[i].copy(), flags)
            log = self.sent_log[i]
            log[msg.seq] = msg
            log.pop(msg.seq - self.log_len, None)
            self.meas_seq[i] += 1
            self.sensor[i].send(t_ns, msg)

    def _controllers(self, k: int, t: float, t_ns: int, ua: Array, b: dict[str, Array]) -> None:
        yhat_all = [loop.bank.observer.output()[0] for loop in self.loops]
        for i, loop in enumerate(self.loops):
            for msg in self.sensor[i].due(t_ns):
                loop.measurement(msg)  # type: ignore[arg-type]
            for j in loop.neighbours:
                loop.neighbour(j, Message(Kind.YHAT, j + 1, k, t_ns, t, yhat_all[j], 0))
            step = loop.step(k)
            for seq in loop.wanted(k):
                if seq in self.sent_log[i]:
                    self.sensor[i].send(t_ns, self.sent_log[i][seq])
            b["ua"][k, i] = ua[i]
            if step is None:
                continue  # nothing is sent before the first measurement
            u = step.u[0]
            b["u"][k, i], b["uc"][k, i], b["yhat"][k, i] = u, u + ua[i], step.yhat[0]
            b["uahat"][k, i], b["mode"][k, i], b["alarm"][k, i] = \
                step.uahat[0], step.mode[0], step.alarm[0]
            for f in STATUS_STATE[2:]:  # the detector's terms
                b[f][k, i] = getattr(step.terms, f)[0]
            self.actuator[i].send(t_ns, (k, u + ua[i]))

    def detector_health(self) -> dict[str, dict]:
        """Each controller's degraded ticks and timing alarm, as its node's health says
        them (hil.report.timing.detector_health reads either)."""
        return {f"controller-{i + 1}": {
            "kind": "controller", "degraded": dict(loop.degraded),
            "timing_alarm": loop.timing.alarm, "timing_alarm_tick": loop.timing.raised_at,
            "timing_peak": loop.timing.peak, "timing_bound": loop.timing.bound.bound,
            "timing_calibration": loop.timing.measured,
            "late_meas": loop.late_meas, "reruns": loop.reruns, "lost_meas": loop.lost,
            "recovered": loop.recovered, "copies": loop.copies,
            "refused": loop.refused, "slips_seen": loop.slips}
            for i, loop in enumerate(self.loops)}
