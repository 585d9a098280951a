"""Per-process tick jitter and deadline misses: from ``node/<name>/health`` and plant ticks.

Two sources, each used when present:

* **health messages** (networked runs): JSON objects on ``node/<name>/health``. The fields
  read are listed once, in HEALTH_FIELDS; every one may be missing. Nested objects are
  flattened with ``_`` (``{"tick_lateness": {"p99_us": 40}}`` reads as
  ``tick_lateness_p99_us``). Durations carry their unit as a suffix (``_ns``, ``_us``,
  ``_ms``, ``_s``; no suffix means seconds). Counters are cumulative since the node
  started; a counter that goes down marks a restart, and the totals add up the segments.
  Lateness percentiles are per health window: the report gives the median of the windows'
  p50, the largest window p99 (an upper bound of the run's p99) and the largest max.
* **plant tick lateness** (networked runs whose ``run`` metadata carries ``t0``): every
  ``agent/<i>/y`` sample is published by its plant on its tick, so
  ``publish_time - (t0 + t_sim)`` is the lateness of that tick's publication against the
  absolute deadline, a full distribution rather than window summaries.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from hil.net import health, healthauth
from hil.net import keyexpr as kx
from hil.recording.reader import Recording, Series
from hil.report.latency import distribution

Array = np.ndarray

HEALTH_TOPIC = re.compile(r"^node/(?P<name>[^/]+)/health$")
UNAUTHENTICATED_TOPIC = re.compile(
    rf"^node/(?P<name>[^/]+)/{healthauth.UNAUTHENTICATED_LEAF}$")


@dataclass(frozen=True)
class HealthField:
    """One quantity read from a health message: its report name and the JSON stems tried."""

    name: str
    stems: tuple[str, ...]
    kind: str  # "duration" (converted to ms), "counter" (cumulative) or "text"
    #: A counter that may come as an object of parts (rejections by reason): add them up.
    parts: bool = False


#: Every health field the report reads (the contract with the node authors).
HEALTH_FIELDS = (
    HealthField("kind", ("kind", "role"), "text"),
    HealthField("ticks", ("ticks", "tick_count"), "counter"),
    HealthField("lateness_p50_ms", ("tick_lateness_p50", "lateness_p50"), "duration"),
    HealthField("lateness_p99_ms", ("tick_lateness_p99", "lateness_p99"), "duration"),
    HealthField("lateness_max_ms", ("tick_lateness_max", "lateness_max"), "duration"),
    HealthField("deadline_misses", ("deadline_misses", "missed_deadlines"), "counter"),
    HealthField("messages_in", ("messages_in", "msgs_in"), "counter"),
    HealthField("messages_out", ("messages_out", "msgs_out"), "counter"),
    HealthField("rejections", ("rejections", "rejected"), "counter", parts=True),
)
_UNIT_MS = (("_ns", 1e-6), ("_us", 1e-3), ("_ms", 1.0), ("_s", 1e3), ("", 1e3))


@dataclass
class HealthRecord:
    """One health message: the node it came from, when it was received, its fields."""

    node: str
    log_time: int
    fields: dict[str, float | str | None]
    #: whether the document is one of the model's (hil.net.health); the report reads
    #: others field by field where it can, and counts them
    of_schema: bool = True


def flatten(doc: object, prefix: str = "") -> dict[str, object]:
    """Nested JSON objects as one level of ``a_b_c`` keys (lists are left out)."""
    out: dict[str, object] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            key = f"{prefix}_{k}" if prefix else str(k)
            if isinstance(v, dict):
                out.update(flatten(v, key))
            elif not isinstance(v, list):
                out[key] = v
    return out


def _number(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def _read_field(flat: dict[str, object], f: HealthField) -> float | str | None:
    for stem in f.stems:
        if f.kind == "text":
            if isinstance(flat.get(stem), str):
                return flat[stem]  # type: ignore[return-value]
        elif f.kind == "duration":
            for suffix, scale in _UNIT_MS:
                x = _number(flat.get(stem + suffix))
                if x is not None:
                    return x * scale
        else:
            x = _number(flat.get(stem, flat.get(stem + "_total")))
            if x is not None:
                return x
            parts = [x for k, v in flat.items()
                     if f.parts and k.startswith(stem + "_") and (x := _number(v)) is not None]
            if parts:
                return sum(parts)
    return None


def parse_health(node: str, log_time: int, payload: bytes) -> HealthRecord | None:
    """A health message's fields, or None when the payload is not a JSON object. A
    document of the model (hil.net.health, what the nodes write) is read through it; any
    other JSON object (an older node's, another tool's) is read by the stems tried."""
    model = health.parse(payload)
    if model is not None:
        doc: object = model.model_dump()
    else:
        try:
            doc = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return None
        if not isinstance(doc, dict):
            return None
    flat = flatten(doc)
    return HealthRecord(node, log_time, {f.name: _read_field(flat, f) for f in HEALTH_FIELDS},
                        model is not None)


def read_health(rec: Recording) -> tuple[list[HealthRecord], int]:
    """Every health message of a recording and the number of unparsable ones (only the
    authentic ones of a signed run: the recorder sets the others apart, health_auth)."""
    out = []
    for topic, msgs in rec.json.items():
        m = HEALTH_TOPIC.match(topic)
        if m is None:
            continue
        out += [parse_health(m["name"], j.log_time, j.data) for j in msgs]
    good = sorted((r for r in out if r is not None), key=lambda r: r.log_time)
    return good, len(out) - len(good)


def health_auth(rec: Recording) -> dict[str, object]:
    """The recorder's verdict on the run's health documents (hil.net.healthauth):
    ``verified`` (None: a recording from before signed health) and, per node, how many it
    set apart as unauthenticated (read_health never reads those)."""
    meta = rec.metadata.get("health_auth")
    forged = {m["name"]: len(msgs) for topic, msgs in sorted(rec.json.items())
              if (m := UNAUTHENTICATED_TOPIC.match(topic))}
    return {"verified": None if meta is None else meta.get("verified") == "true",
            "unauthenticated": forged}


def counter_total(values: list[float]) -> float | None:
    """Total of a cumulative counter across restarts (a drop starts a new segment)."""
    if not values:
        return None
    total, last = 0.0, None
    for v in values:
        if last is not None and v < last:
            total += last
        last = v
    return total + (last or 0.0)


def node_kind(name: str, declared: object) -> str:
    """The process kind: the declared one, else the name without its agent number."""
    if isinstance(declared, str) and declared:
        return declared
    return re.sub(r"[-_]?\d+$", "", name) or name


def node_summary(name: str, records: list[HealthRecord], origin_ns: int) -> dict:
    """One node's health over the run: lateness per window, totals of its counters."""
    def col(field: str) -> list[float]:
        return [v for r in records if isinstance(v := r.fields.get(field), float)]

    p50, p99, mx = col("lateness_p50_ms"), col("lateness_p99_ms"), col("lateness_max_ms")
    ticks, misses = counter_total(col("ticks")), counter_total(col("deadline_misses"))
    return {
        "node": name,
        "kind": node_kind(name, records[0].fields.get("kind") if records else None),
        "health_messages": len(records),
        "lateness_p50_ms": float(np.median(p50)) if p50 else None,
        "lateness_p99_ms": max(p99) if p99 else None,
        "lateness_max_ms": max(mx) if mx else None,
        "ticks": ticks,
        "deadline_misses": misses,
        "deadline_miss_ratio": misses / ticks if misses is not None and ticks else None,
        "messages_in": counter_total(col("messages_in")),
        "messages_out": counter_total(col("messages_out")),
        "rejections": counter_total(col("rejections")),
        "series": {
            "t_s": [(r.log_time - origin_ns) / 1e9 for r in records],
            **{f: [r.fields.get(f) if isinstance(r.fields.get(f), float) else None
                   for r in records]
               for f in ("lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms")},
        },
    }


def parse_t0_ns(run_meta: dict[str, str]) -> int | None:
    """The run's wall-clock origin from ``run`` metadata: ns, seconds or an ISO time."""
    raw = run_meta.get("t0_ns") or run_meta.get("t0")
    if not raw:
        return None
    try:
        x = float(raw)
    except ValueError:
        try:
            return int(datetime.fromisoformat(raw).timestamp() * 1e9)
        except ValueError:
            return None
    if not math.isfinite(x):
        return None
    return int(x) if "t0_ns" in run_meta or x > 1e14 else int(round(x * 1e9))


def _plant_lateness(ch: dict[str, Series], agents: list[int],
                    t0_ns: int) -> dict[int, Array]:
    """Per plant, ms between each y publication and its tick's deadline t0 + t_sim."""
    out = {}
    for i in agents:
        y = ch.get(kx.agent_channel(i, "y"))
        if y is not None and len(y):
            out[i] = (y.publish_time - t0_ns - np.round(y.t_sim * 1e9)).astype(float) / 1e6
    return out


def plant_lateness_samples(ch: dict[str, Series], agents: list[int],
                           t0_ns: int | None) -> Array | None:
    """Every plant tick's publication lateness in ms (None without t0 or outputs)."""
    per = _plant_lateness(ch, agents, t0_ns) if t0_ns is not None else {}
    return np.concatenate(list(per.values())) if per else None


def plant_tick_lateness(ch: dict[str, Series], agents: list[int], t0_ns: int | None,
                        tick_s: float) -> dict | None:
    """Lateness of every plant tick's publication against t0 + t_sim, pooled and per plant."""
    if t0_ns is None:
        return None
    samples = _plant_lateness(ch, agents, t0_ns)
    if not samples:
        return None
    per: dict[str, dict] = {}
    for i, late in samples.items():
        per[str(i)] = {**distribution(late), "late_over_one_tick": int(np.sum(
            late > tick_s * 1e3))}
        per[str(i)].pop("histogram", None)
    allv = np.concatenate(list(samples.values()))
    return {**distribution(allv), "late_over_one_tick": int(np.sum(allv > tick_s * 1e3)),
            "per_plant": per}


def jitter_report(health: list[HealthRecord], unparsable: int, ch: dict[str, Series],
                  agents: list[int], t0_ns: int | None, origin_ns: int, tick_s: float) -> dict:
    """Every node's health summary (in data-flow order) and the plant tick lateness."""
    by_node: dict[str, list[HealthRecord]] = {}
    for r in health:
        by_node.setdefault(r.node, []).append(r)
    nodes = [node_summary(n, rs, origin_ns) for n, rs in by_node.items()]
    nodes.sort(key=lambda d: (_flow_rank(d["kind"]), d["kind"], _natural(d["node"])))
    return {"fields_read": [f.name for f in HEALTH_FIELDS], "health_messages": len(health),
            "unparsable_health_messages": unparsable, "nodes": nodes,
            "plant_tick_lateness": plant_tick_lateness(ch, agents, t0_ns, tick_s)}


#: Process kinds in the order of the data flow (others follow, by name).
KIND_ORDER = ("plant", "gateway", "controller", "attacker", "recorder", "router")


def _flow_rank(kind: str) -> int:
    return KIND_ORDER.index(kind) if kind in KIND_ORDER else len(KIND_ORDER)


def _natural(name: str) -> tuple:
    """plant_2 before plant_10."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))
