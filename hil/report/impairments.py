"""Link impairments, configured against measured, and the sensor-link jam windows.

What *measured* means here. The recorder subscribes next to each receiver and so sees a
message as it was sent, before the receiving end's link layer impairs it (hil.nodes.link);
the recording's latencies are the bus's. The impairment is measured where it is applied,
by each link's receiving end, from its final health (``links.<name>``):

* **delay** = release minus arrival at the link layer, per message, on the receiver's
  clock (a log-linear histogram, 0.2% resolution): the configured latency and jitter as
  realised, with the delay line's own lateness in it. A link class's figure is the median
  over its links (one per receiving agent, or per neighbour pair) of each link's p50;
* **loss** = messages the link dropped (random, burst, queue) over those that arrived;
  the jam's drops are counted apart;
* **after impairment, receiver p50**: the receiver's NodeStats rx histogram (sender's
  t_send to the release), the bus and the impairment together, against the recorder's p50
  of the same key (the bus alone). The actuator link's receiver is the attacker hop
  itself (its u^c is stamped when released), so it has no such pair.

The configured median is latency + the jitter distribution's median (hil.net.impair);
queueing (bandwidth) and reordering holds come on top of it.
"""

from __future__ import annotations

import numpy as np

from hil.report.analysis import Analysis
from hil.report.clock import last_health

#: link class -> (receiving node kind, the receiver's rx key, the recorded key)
CLASSES = {"sensor": ("controller", "meas"), "neighbour": ("controller", "yhat"),
           "actuator": ("attacker", None)}


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _idle(link: dict) -> bool:
    """A link that changed nothing: no impairment configured and never jammed (every
    controller has a sensor link's receiving end, for the jammer)."""
    s, j = link["spec"], link["jammed"]
    return (s["latency_ms"] == 0 and s["jitter"] == "none" and not s["loss"]
            and not s["duplicate"] and not s["reorder"] and s["bandwidth"] is None
            and not j["dropped"] + j["delayed"])


def _class_row(kind: str, links: list[dict], rx_p50: list[float],
               recorded_p50: float | None) -> dict:
    spec = links[0]["spec"]
    arrived = sum(k["arrived"] for k in links)
    dropped = sum(sum(k["dropped"].values()) for k in links)
    p50s = [k["delay"]["p50_us"] / 1e3 for k in links if k["delay"]["n"]]
    late = [k["lateness"]["p99_us"] / 1e3 for k in links if k["lateness"]["n"]]
    cb = [k["callback"] for k in links if k["callback"]["n"]]
    return {
        "link": kind, "links": len(links), "configured_latency_ms": spec["latency_ms"],
        "jitter": spec["jitter"], "configured_median_ms": spec["median_ms"],
        "configured_loss": spec["loss"], "measured_median_ms": _median(p50s),
        "measured_median_range_ms": [min(p50s), max(p50s)] if p50s else None,
        "arrived": arrived, "dropped": dropped,
        "measured_loss": dropped / arrived if arrived else None,
        "duplicated": sum(k["duplicated"] for k in links),
        "reordered": sum(k["reordered"] for k in links),
        "jam_dropped": sum(k["jammed"]["dropped"] for k in links),
        "jam_delayed": sum(k["jammed"]["delayed"] for k in links),
        "lateness_p99_ms": max(late) if late else None,
        "callback_p50_us": _median([c["p50_us"] for c in cb]),
        "callback_max_us": max((c["max_us"] for c in cb), default=None),
        "receiver_p50_ms": _median(rx_p50), "recorder_p50_ms": recorded_p50,
    }


def report(a: Analysis) -> dict:
    """Per link class: configured against measured (see the module docstring), and the
    jam windows of the attacker's final health."""
    health = last_health(a.rec)
    recorded = {r["key"].rsplit("/", 1)[-1]: r.get("p50_ms") for r in a.latency["links"]}
    rows = []
    for kind, (node_kind, key) in CLASSES.items():
        links, rx = [], []
        for doc in health.values():
            if doc.get("kind") != node_kind:
                continue
            mine = [v for n, v in (doc.get("links") or {}).items() if n.startswith(kind)]
            links += mine
            h = (doc.get("rx_latency") or {}).get(key or "")
            if mine and h and h.get("p50_us") is not None:
                rx.append(h["p50_us"] / 1e3)
        if links and not all(map(_idle, links)):
            rows.append(_class_row(kind, links, rx, recorded.get(key) if key else None))
    jams = (health.get("attacker") or {}).get("jams") or []
    return {"links": rows, "jams": jams}


def jam_windows(a: Analysis) -> list[dict]:
    """The jam windows of the run (for the mode timeline)."""
    return report(a)["jams"]
