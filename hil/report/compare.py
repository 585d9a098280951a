"""Two runs side by side: this run against another (networked against sim, defense against none).

A comparison is a few sections, each a table with one row per key (an agent, a phase, a
link, a claim) and, per metric, the value of this run, of the other and ``delta = this -
other`` (numbers only; claims say "same" or "changed"). The HTML page, the terminal and
report.json all show these same sections.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hil.report.analysis import Analysis
from hil.report.latency import LINKS

PHASES = ("before_attack", "during_attack", "after_attack")
E2E = "end to end [ticks]"


def _num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def triple(this: object, other: object, scale: float = 1.0) -> dict:
    """This, other and their difference; numbers are scaled (s -> ms) first."""
    a = this * scale if _num(this) else this
    b = other * scale if _num(other) else other
    delta: object = a - b if _num(a) and _num(b) else None
    if isinstance(a, bool) and isinstance(b, bool):
        delta = "same" if a == b else "changed"
    return {"this": a, "other": b, "delta": delta}


@dataclass(frozen=True)
class Metric:
    name: str
    get: Callable[[Analysis, object], object]
    scale: float = 1.0


@dataclass(frozen=True)
class Section:
    title: str
    key: str
    keys: Callable[[Analysis, Analysis], list]
    metrics: tuple[Metric, ...]


def _agent(a: Analysis, i: object) -> dict:
    return next((r for r in a.summary["agents"] if r["id"] == i), {})


def _agent_field(field: str) -> Callable[[Analysis, object], object]:
    return lambda a, i: _agent(a, i).get(field)


def _spread(stat: str) -> Callable[[Analysis, object], object]:
    return lambda a, phase: (a.summary["output_spread"].get(phase) or {}).get(stat)


def _link(field: str) -> Callable[[Analysis, object], object]:
    def get(a: Analysis, name: object) -> object:
        if name == E2E:
            return a.latency["end_to_end"]["ticks"].get(field.replace("_ms", "_ticks"))
        return next((r.get(field) for r in a.latency["links"] if r["link"] == name), None)
    return get


def _claim(a: Analysis, cid: object) -> object:
    return next((c["holds"] for c in a.summary["claims"] if c["id"] == cid), None)


def _agent_ids(a: Analysis, b: Analysis) -> list:
    return sorted({r["id"] for r in a.summary["agents"]} | {r["id"] for r in b.summary["agents"]})


def _claim_ids(a: Analysis, b: Analysis) -> list:
    return list(dict.fromkeys(c["id"] for s in (a, b) for c in s.summary["claims"]))


def _links(a: Analysis, b: Analysis) -> list:
    if a.latency["zero_by_construction"] and b.latency["zero_by_construction"]:
        return []
    return [link.name for link in LINKS] + [E2E]


SECTIONS = (
    Section("Detection and events per agent", "agent", _agent_ids, (
        Metric("detection delay [ms]", _agent_field("detection_delay_s"), 1e3),
        Metric("false alarms", _agent_field("false_alarms")),
        Metric("back to normal at [s]", _agent_field("returned_to_normal_s")),
        Metric("events", _agent_field("events")),
        Metric("min inter-event [ms]", _agent_field("min_inter_event_s"), 1e3))),
    Section("Output spread and event rate per phase", "phase", lambda a, b: list(PHASES), (
        Metric("spread max", _spread("max")), Metric("spread mean", _spread("mean")),
        Metric("spread at end", _spread("end")),
        Metric("events [Hz/agent]", lambda a, p: a.summary["event_rate_per_agent_hz"].get(p)))),
    Section("Latency per link", "link", _links, (
        Metric("p50 [ms]", _link("p50_ms")), Metric("p99 [ms]", _link("p99_ms")),
        Metric("lost", _link("lost")))),
    Section("Claims", "claim", _claim_ids, (Metric("holds", _claim),)),
)


def _section(sec: Section, a: Analysis, b: Analysis) -> dict:
    rows = [{"key": k, "values": {m.name: triple(m.get(a, k), m.get(b, k), m.scale)
                                  for m in sec.metrics}} for k in sec.keys(a, b)]
    note = None
    if sec.key == "link" and not rows:
        note = ("Both runs are simulated: their latencies are zero by construction, "
                "so there is nothing to compare.")
    return {"title": sec.title, "key": sec.key, "metrics": [m.name for m in sec.metrics],
            "rows": rows, "note": note}


def compare(a: Analysis, b: Analysis) -> dict:
    """The comparison document: labels, sections, a note when scenario or seed differ."""
    notes = [f"The runs differ in {key}: {a.summary.get(key)!r} against {b.summary.get(key)!r}."
             for key in ("scenario", "seed") if a.summary.get(key) != b.summary.get(key)]
    return {"this": a.label, "other": b.label, "this_path": a.path, "other_path": b.path,
            "delta": "this - other", "notes": notes,
            "sections": [_section(s, a, b) for s in SECTIONS]}
