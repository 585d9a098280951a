"""Clock offset between the plant side and the control side of a run, from two opposite links.

Latency across hosts is ``receive time (receiver's clock) - send time (sender's clock)``, so
an offset ``theta = clock(control host) - clock(plant host)`` adds to every plant -> control
delay and subtracts from every control -> plant delay. Each agent's loop has one link each
way between the two sides of the usual placement (plants and gateways on one host,
controllers and the attacker on another, README "Runs across machines"):

* forward: gateway -> controller (``meas``), as the controller measured it: ``df = f + theta``;
* backward: attacker -> plant (``uc``), as the plant measured it: ``db = b - theta``.

With the NTP assumption that the two paths are symmetric (``f = b``), the offset is
``theta = (df - db) / 2`` and the round-trip floor ``df + db = f + b`` is free of the offset.
The minimum of each link is used (NTP's clock filter: the sample least delayed by queueing),
from the receivers' own health (``rx_latency.<key>.min_us``, exact and signed), the last
health message of each node. The estimate is per agent; the run's figure is their median,
and the spread over agents says how far to trust it. On one host the true offset is 0 and
the estimate measures the asymmetry of the two paths, i.e. the resolution of the method.

Readings that the data leave open: a node on the "wrong" host (a gateway next to its
controller) makes that agent's estimate meaningless; the method cannot tell, so the
placement is an assumption of the figure and the report says so.
"""

from __future__ import annotations

import json
import re

import numpy as np

from hil.recording.reader import Recording

HEALTH = re.compile(r"^node/(?P<name>[^/]+)/health$")
#: (node of the receiver, its input key) of the forward and the backward link.
FORWARD = ("controller", "meas")
BACKWARD = ("plant", "uc")


def last_health(rec: Recording) -> dict[str, dict]:
    """The last parsable health document of every node, by node name."""
    out: dict[str, dict] = {}
    for topic, msgs in rec.json.items():
        m = HEALTH.match(topic)
        if m is None:
            continue
        for j in sorted(msgs, key=lambda j: j.log_time, reverse=True):
            try:
                doc = json.loads(j.data)
            except (ValueError, UnicodeDecodeError):
                continue
            if isinstance(doc, dict):
                out[m["name"]] = doc
                break
    return out


def _min_us(doc: dict | None, key: str) -> float | None:
    link = ((doc or {}).get("rx_latency") or {}).get(key)
    v = link.get("min_us") if isinstance(link, dict) else None
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def estimate(health: dict[str, dict], agents: list[int]) -> dict:
    """Per-agent and median offset (control side minus plant side), in microseconds."""
    rows = []
    for i in agents:
        df = _min_us(health.get(f"{FORWARD[0]}-{i}"), FORWARD[1])
        db = _min_us(health.get(f"{BACKWARD[0]}-{i}"), BACKWARD[1])
        if df is None or db is None:
            continue
        rows.append({"agent": i, "forward_min_us": df, "backward_min_us": db,
                     "offset_us": (df - db) / 2.0, "round_trip_floor_us": df + db})
    offsets = np.array([r["offset_us"] for r in rows])
    return {
        "available": bool(rows),
        "agents": rows,
        "offset_us": float(np.median(offsets)) if rows else None,
        "offset_spread_us": float(np.ptp(offsets)) if rows else None,
        "method": "NTP-style: (min gateway->controller delay - min attacker->plant delay) / 2, "
                  "from the receivers' health; assumes plants and gateways on one host, "
                  "controllers and the attacker on the other, and symmetric paths",
    }
