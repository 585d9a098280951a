"""The receiving end of an impaired link: the scenario's ``[network.links.<name>]`` applied
in user space, by the node that receives (netem is absent on the development kernel).

The Zenoh callback only stamps the arrival and enqueues it (``arrive``: one heap push, its
time measured, health ``callback``); the link's delay-line thread then decides the
message's fate with the pure model (hil.net.impair.LinkModel, and for the sensor link the
jammer's windows, hil.net.jam.JamGate), on that thread only, so the model's generator is
stepped in arrival order and a run repeats; and it hands each surviving copy to
``deliver(item, release_ns)`` when due. What the receiver then measures (its NodeStats rx
histogram, from the sender's t_send to the release) is the delay after impairment.

Health, per link (``links.<name>``): the configured spec, the model's counters (arrived,
released, dropped by cause, duplicated, reordered), what the jam did, and four
histograms: ``delay`` (release minus arrival: the impairment as realised, the measured
counterpart of the configured latency), ``lateness`` (release minus due: the delay
line's own error), ``handover`` (arrival to decision: the thread's wake-up) and
``callback`` (time spent in ``arrive``: what the link costs the Zenoh thread).

A link whose spec changes nothing and whose jam has no window left is bypassed:
``deliver`` is called in the callback itself, as before this layer existed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from hil.net.impair import LinkModel, LinkSpec, link_rng
from hil.net.jam import JamGate, JamWindow
from hil.nodes.delayline import DelayLine
from hil.nodes.stats import Histogram
from hil.scenario.load import Scenario

#: The link classes of the scenario's ``[network.links]``.
KINDS = ("sensor", "neighbour", "actuator")


@dataclass(frozen=True, slots=True)
class _Arrival:
    item: object
    rx_ns: int
    size: int


@dataclass(frozen=True, slots=True)
class _Release:
    item: object
    rx_ns: int


def spec_for(sc: Scenario, kind: str, agent: int) -> LinkSpec:
    """The impairments of link class ``kind`` at receiving agent ``agent`` (1-based)."""
    net = sc.cfg.network
    cfg = net.actuator_link() if kind == "actuator" else getattr(net.links, kind)
    if cfg is None or (cfg.agents is not None and agent not in cfg.agents):
        return LinkSpec()
    return LinkSpec.of(cfg)


class ImpairedLink:
    """One link's receiving end; ``name`` (``sensor/3``, ``neighbour/2->3``,
    ``actuator/1``) seeds its generator with the scenario's seed."""

    def __init__(self, name: str, spec: LinkSpec, seed: int,
                 deliver: Callable[[object, int], None],
                 sent_ns: Callable[[object], int] | None = None,
                 rt_priority: int | None = None) -> None:
        self.name = name
        self.spec = spec
        self.model = LinkModel(spec, link_rng(seed, name))
        self.gate = JamGate()
        self.t0_ns = 0
        self._deliver = deliver
        self._sent_ns = sent_ns
        self.delay = Histogram()
        self.lateness = Histogram()
        self.handover = Histogram()
        self.callback = Histogram()
        self.bypassed = 0
        self.line = DelayLine(self._on_due, name=f"link-{name}", rt_priority=rt_priority)

    def jam(self, windows: tuple[JamWindow, ...]) -> None:
        """The jammer's current windows for this link (one assignment: thread-safe)."""
        self.gate.windows = windows

    def _bypass(self, rx_ns: int) -> bool:
        if not self.spec.identity:
            return False
        t = (rx_ns - self.t0_ns) / 1e9
        return not any(w.stop_s > t for w in self.gate.windows)

    def arrive(self, item: object, rx_ns: int, size: int) -> None:
        """The receive callback's work: enqueue the arrival stamped ``rx_ns``."""
        c0 = time.perf_counter_ns()
        if self._bypass(rx_ns):
            self.bypassed += 1
            self._deliver(item, rx_ns)
        else:
            self.line.push(rx_ns, _Arrival(item, rx_ns, size))
        self.callback.add(time.perf_counter_ns() - c0)

    def _jam_ns(self, a: _Arrival) -> int | None:
        if not self.gate.windows or self._sent_ns is None:
            return 0
        t0 = self.t0_ns
        return self.gate.extra_ns((a.rx_ns - t0) / 1e9, (self._sent_ns(a.item) - t0) / 1e9)

    def _on_due(self, item: object, lateness_ns: int) -> None:
        if isinstance(item, _Arrival):  # decide now, on this thread: the model's only user
            self.handover.add(lateness_ns)
            extra = self._jam_ns(item)
            if extra is None:
                return
            for due in self.model.fate(item.rx_ns, item.size):
                self.line.push(due + extra, _Release(item.item, item.rx_ns))
            return
        assert isinstance(item, _Release)
        now = time.time_ns()
        self.lateness.add(lateness_ns)
        self.delay.add(now - item.rx_ns)
        self._deliver(item.item, now)

    def close(self) -> None:
        self.line.close()

    def health(self) -> dict[str, object]:
        return {"spec": self.spec.describe(), **self.model.counters(),
                "bypassed": self.bypassed,
                "jammed": {"dropped": self.gate.dropped, "delayed": self.gate.delayed},
                "max_queued": self.line.max_queued, "realtime": self.line.realtime,
                "delay": self.delay.summary(),
                "lateness": self.lateness.summary(), "handover": self.handover.summary(),
                "callback": self.callback.summary()}
