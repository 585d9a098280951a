"""Per-link latency and loss, and the end-to-end event-to-actuation delay, from a recording.

What is measured (the recording layout of hil.recording):

* **link latency** of a message = ``log_time - publish_time``: the recorder's receive clock
  minus the sender's send clock (ns). The recorder subscribes next to the real receiver, so
  this is the sender -> subscriber delivery time of that key; on one host both clocks are
  the same CLOCK_REALTIME. In ``hil sim`` both are the virtual tick time, so every latency is
  zero by construction.
* **loss** = sequence gaps: per sender and key, ``max(seq) - min(seq) + 1`` minus the number
  of distinct sequence numbers received. Messages sent before the recorder's first one or
  after its last one are not counted. Duplicates and reordered arrivals are counted apart.
* **percentiles** are nearest-rank (numpy ``inverted_cdf``): every figure is a latency that
  some message really had.
* **end to end** (one event of agent i): from the plant tick whose output fired the event
  (the ``agent/i/y`` sample with the event's ``t_sim``) to the plant tick that applied the
  resulting actuator value. The chain is followed on the recorder's clock, which stands in
  for each receiver's: the controller's response is its first ``u`` sent at or after the
  event's receive time (and with ``t_sim`` at or after the event's); the attacker's forward
  is its first ``uc`` sent at or after that ``u``'s receive time; the applying tick is the
  first plant tick published at or after that ``uc``'s receive time. The figure is
  ``t_sim(applying tick) - t_sim(event tick)``, a whole number of plant ticks: its
  resolution is one tick (1 / tick_hz); the wall-clock time between the two plant ticks'
  publications and its per-stage breakdown are given too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.net import keyexpr as kx
from hil.recording.reader import Series

Array = np.ndarray

#: Percentiles of every latency summary, in this order.
QUANTILES = (50, 90, 99)
HIST_BINS = 40


@dataclass(frozen=True)
class Link:
    """One hop of the data flow, recorded on the key ``agent/<i>/<key>``."""

    key: str
    sender: str
    receiver: str

    @property
    def name(self) -> str:
        return f"{self.sender} -> {self.receiver}"


#: The hops of one agent's loop, in the order of the data flow.
LINKS = (
    Link("y", "plant", "gateway"),
    Link("meas", "gateway", "controller"),
    Link("u", "controller", "attacker"),
    Link("uc", "attacker", "plant"),
    Link("yhat", "controller", "neighbour controllers"),
)

#: Stages of the end-to-end chain: (name, start, end) as (series, time column) pairs.
STAGES = (
    ("y delivered, gateway decides", ("y_event", "publish"), ("meas", "publish")),
    ("gateway -> controller", ("meas", "publish"), ("meas", "log")),
    ("controller computes", ("meas", "log"), ("u", "publish")),
    ("controller -> attacker", ("u", "publish"), ("u", "log")),
    ("attacker forwards", ("u", "log"), ("uc", "publish")),
    ("attacker -> plant", ("uc", "publish"), ("uc", "log")),
    ("plant waits for its tick", ("uc", "log"), ("y_apply", "publish")),
)


def distribution(values: Array, unit: str = "ms", bins: int = HIST_BINS) -> dict:
    """count, min, mean, p50/p90/p99 (nearest rank), max and a histogram; keys end in unit."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"count": 0}
    q = np.percentile(v, QUANTILES, method="inverted_cdf")
    lo, hi = float(v.min()), float(v.max())
    counts, edges = np.histogram(v, bins=_bins(v, lo, hi, bins))
    return {"count": int(v.size), f"min_{unit}": lo, f"mean_{unit}": float(v.mean()),
            **{f"p{p}_{unit}": float(x) for p, x in zip(QUANTILES, q, strict=True)},
            f"max_{unit}": hi,
            "histogram": {f"edges_{unit}": edges.tolist(), "counts": counts.tolist()}}


def _bins(v: Array, lo: float, hi: float, bins: int) -> Array:
    """Unit-wide bins centred on the values when they are few integers (tick counts)."""
    if hi - lo <= 2 * bins and np.all(v == np.round(v)):
        return np.arange(lo - 0.5, hi + 1.5)
    return np.linspace(lo, hi if hi > lo else lo + 1e-6, bins + 1)


def sequence_loss(seq: Array) -> dict[str, int]:
    """Lost (gaps between the first and last received), duplicate and reordered messages."""
    s = np.asarray(seq, dtype=np.int64)
    if s.size == 0:
        return {"lost": 0, "duplicates": 0, "reordered": 0}
    distinct = np.unique(s).size
    running_max = np.maximum.accumulate(s)
    return {"lost": int(s.max() - s.min() + 1 - distinct),
            "duplicates": int(s.size - distinct),
            "reordered": int(np.sum(s[1:] < running_max[:-1]))}


def latency_ms(s: Series) -> Array:
    """Receive minus send time of every message of a topic, in ms."""
    return (s.log_time - s.publish_time).astype(float) / 1e6


def _loss_row(loss: dict[str, int], received: int) -> dict:
    sent = received - loss["duplicates"] + loss["lost"]
    return {**loss, "loss_ratio": loss["lost"] / sent if sent else 0.0}


def link_series(ch: dict[str, Series], link: Link, agents: list[int]) -> list[tuple[int, Series]]:
    """(agent, series) of a link for every agent whose series holds a message."""
    out = []
    for i in agents:
        s = ch.get(kx.agent_channel(i, link.key))
        if s is not None and len(s):
            out.append((i, s))
    return out


def link_stats(ch: dict[str, Series], link: Link, agents: list[int]) -> dict:
    """A link's latency distribution and loss, pooled over agents and per agent."""
    per_agent: dict[str, dict] = {}
    pooled: list[Array] = []
    total = {"lost": 0, "duplicates": 0, "reordered": 0}
    received = 0
    for i, s in link_series(ch, link, agents):
        lat = latency_ms(s)
        loss = sequence_loss(s.seq)
        per_agent[str(i)] = {**distribution(lat), **_loss_row(loss, len(s))}
        per_agent[str(i)].pop("histogram", None)
        pooled.append(lat)
        received += len(s)
        for k in total:
            total[k] += loss[k]
    lat_all = np.concatenate(pooled) if pooled else np.zeros(0)
    return {"link": link.name, "key": f"agent/<i>/{link.key}", "sender": link.sender,
            "receiver": link.receiver, **distribution(lat_all), **_loss_row(total, received),
            "per_agent": per_agent}


class _Sender:
    """One sender's messages in its own (sequence) order, searchable by send time."""

    def __init__(self, s: Series) -> None:
        order = np.argsort(s.seq, kind="stable")
        self.publish = s.publish_time[order]
        self.log = s.log_time[order]
        self.t_sim = s.t_sim[order]
        # Clocks that step back (a restart) must not break the binary searches below.
        self._pub_key = np.maximum.accumulate(self.publish)
        self._tsim_key = np.maximum.accumulate(self.t_sim)

    def __len__(self) -> int:
        return len(self.publish)

    def first_sent_after(self, time_ns: Array, t_sim: Array) -> Array:
        """Index of the first message sent at or after time_ns with t_sim at or after t_sim
        (len(self) where there is none)."""
        return np.maximum(np.searchsorted(self._pub_key, time_ns, "left"),
                          np.searchsorted(self._tsim_key, t_sim - 1e-9, "left"))

    def column(self, name: str, idx: Array) -> Array:
        return (self.publish if name == "publish" else self.log)[idx]


@dataclass
class _Chain:
    """The causal chain of every matched event of one agent, as indices into each sender."""

    senders: dict[str, _Sender]
    idx: dict[str, Array]
    events: int
    unmatched: int

    def time(self, stage_end: tuple[str, str]) -> Array:
        name, col = stage_end
        return self.senders[name].column(col, self.idx[name])


def _chain(ch: dict[str, Series], i: int) -> _Chain | None:
    """Follow each event of agent i to the plant tick that applied the response."""
    series = [ch.get(kx.agent_channel(i, k)) for k in ("y", "meas", "u", "uc")]
    if any(s is None or len(s) == 0 for s in series):
        return None
    y, meas, u, uc = (_Sender(s) for s in series)  # type: ignore[arg-type]
    n = len(meas)
    k_u = u.first_sent_after(meas.log, meas.t_sim)
    ok = k_u < len(u)
    k_uc = np.full(n, len(uc))
    k_uc[ok] = uc.first_sent_after(u.log[k_u[ok]], u.t_sim[k_u[ok]])
    ok &= k_uc < len(uc)
    k_apply = np.full(n, len(y))
    k_apply[ok] = y.first_sent_after(uc.log[k_uc[ok]], uc.t_sim[k_uc[ok]])
    ok &= k_apply < len(y)
    k_event = np.minimum(np.searchsorted(y._tsim_key, meas.t_sim - 1e-9, "left"), len(y) - 1)
    senders = {"y_event": y, "meas": meas, "u": u, "uc": uc, "y_apply": y}
    idx = {"y_event": k_event[ok], "meas": np.flatnonzero(ok), "u": k_u[ok],
           "uc": k_uc[ok], "y_apply": k_apply[ok]}
    return _Chain(senders, idx, n, int(n - ok.sum()))


def _cat(parts: list[Array]) -> Array:
    return np.concatenate(parts) if parts else np.zeros(0)


@dataclass
class EndToEnd:
    """Every matched event's delay, pooled over agents (the data behind the summary)."""

    ticks: Array
    wall_ms: Array
    stages_ms: dict[str, Array]
    per_agent: dict[str, dict]


def end_to_end_samples(ch: dict[str, Series], agents: list[int], tick_s: float) -> EndToEnd:
    """Per event: delay in plant ticks, wall-clock ms between the two ticks, and per stage."""
    ticks: list[Array] = []
    wall: list[Array] = []
    stage_ms: dict[str, list[Array]] = {name: [] for name, _a, _b in STAGES}
    per_agent: dict[str, dict] = {}
    for i in agents:
        c = _chain(ch, i)
        if c is None:
            continue
        y_ev, y_ap = c.idx["y_event"], c.idx["y_apply"]
        y = c.senders["y_event"]
        n_ticks = np.round((y.t_sim[y_ap] - y.t_sim[y_ev]) / tick_s)
        ticks.append(n_ticks)
        wall.append((y.publish[y_ap] - y.publish[y_ev]) / 1e6)
        for name, a, b in STAGES:
            stage_ms[name].append((c.time(b) - c.time(a)) / 1e6)
        per_agent[str(i)] = {"events": c.events, "unmatched": c.unmatched,
                             "p50_ticks": _p50(n_ticks), "max_ticks": _max(n_ticks)}
    return EndToEnd(_cat(ticks), _cat(wall), {k: _cat(v) for k, v in stage_ms.items()},
                    per_agent)


def end_to_end(ch: dict[str, Series], agents: list[int], tick_s: float) -> dict:
    """Event-to-actuation delay in plant ticks and wall-clock ms (see the module docstring)."""
    e = end_to_end_samples(ch, agents, tick_s)
    return {
        "tick_s": tick_s,
        "resolution_ms": tick_s * 1e3,
        "events": sum(a["events"] for a in e.per_agent.values()),
        "unmatched_events": sum(a["unmatched"] for a in e.per_agent.values()),
        "ticks": distribution(e.ticks, "ticks"),
        "wall": distribution(e.wall_ms),
        "stages_p50_ms": {name: _p50(v) for name, v in e.stages_ms.items()},
        "per_agent": e.per_agent,
    }


def _max(v: Array) -> float | None:
    return float(np.max(v)) if len(v) else None


def _p50(v: Array) -> float | None:
    return float(np.percentile(v, 50, method="inverted_cdf")) if len(v) else None


def latency_report(ch: dict[str, Series], agents: list[int], tick_s: float) -> dict:
    """Every link, the end-to-end chain, and whether the run's clock made them all zero."""
    links = [link_stats(ch, link, agents) for link in LINKS]
    e2e = end_to_end(ch, agents, tick_s)
    measured = [r for r in links if r["count"]]
    zero = bool(measured) and all(r["min_ms"] == 0 == r["max_ms"] for r in measured)
    return {"zero_by_construction": zero, "links": links, "end_to_end": e2e}
