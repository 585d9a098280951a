"""Two runs side by side: this run against another (networked against sim, defense against none).

Every comparison is a row ``metric, this, other, delta`` with ``delta = this - other`` where
both values are numbers, grouped in sections; the HTML page, the terminal and report.json
all print these same rows.
"""

from __future__ import annotations

import math

from hil.report.analysis import Analysis

PHASES = ("before_attack", "during_attack", "after_attack")


def _num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def row(metric: str, this: object, other: object, scale: float = 1.0) -> dict:
    """One comparison row; numbers are scaled (e.g. s -> ms) before the difference."""
    a = this * scale if _num(this) else this
    b = other * scale if _num(other) else other
    delta = a - b if _num(a) and _num(b) else None
    if isinstance(a, bool) and isinstance(b, bool):
        delta = "same" if a == b else "changed"
    return {"metric": metric, "this": a, "other": b, "delta": delta}


def _agents(a: Analysis) -> dict[int, dict]:
    return {r["id"]: r for r in a.summary["agents"]}


def detection_rows(a: Analysis, b: Analysis) -> list[dict]:
    ra, rb = _agents(a), _agents(b)
    out = []
    for i in sorted(set(ra) | set(rb)):
        x, y = ra.get(i, {}), rb.get(i, {})
        if not (x.get("attacked") or y.get("attacked") or x.get("alarms") or y.get("alarms")):
            continue
        out += [row(f"agent {i} detection delay [ms]", x.get("detection_delay_s"),
                    y.get("detection_delay_s"), 1e3),
                row(f"agent {i} false alarms", x.get("false_alarms"), y.get("false_alarms")),
                row(f"agent {i} back to normal at [s]", x.get("returned_to_normal_s"),
                    y.get("returned_to_normal_s"))]
    return out


def spread_rows(a: Analysis, b: Analysis) -> list[dict]:
    sa, sb = a.summary["output_spread"], b.summary["output_spread"]
    out = []
    for phase in PHASES:
        for stat in ("max", "mean", "end"):
            out.append(row(f"spread {phase.replace('_', ' ')} {stat}",
                           (sa.get(phase) or {}).get(stat), (sb.get(phase) or {}).get(stat)))
    return out


def event_rows(a: Analysis, b: Analysis) -> list[dict]:
    ra, rb = _agents(a), _agents(b)
    out = [row(f"agent {i} events", ra.get(i, {}).get("events"), rb.get(i, {}).get("events"))
           for i in sorted(set(ra) | set(rb))]
    out += [row(f"agent {i} min inter-event [ms]", ra.get(i, {}).get("min_inter_event_s"),
                rb.get(i, {}).get("min_inter_event_s"), 1e3) for i in sorted(set(ra) | set(rb))]
    ea, eb = a.summary["event_rate_per_agent_hz"], b.summary["event_rate_per_agent_hz"]
    out += [row(f"event rate {p.replace('_', ' ')} [Hz/agent]", ea.get(p), eb.get(p))
            for p in PHASES]
    return out


def latency_rows(a: Analysis, b: Analysis) -> list[dict]:
    lb = {r["link"]: r for r in b.latency["links"]}
    out = []
    for r in a.latency["links"]:
        o = lb.get(r["link"], {})
        out += [row(f"{r['link']} p50 [ms]", r.get("p50_ms"), o.get("p50_ms")),
                row(f"{r['link']} p99 [ms]", r.get("p99_ms"), o.get("p99_ms")),
                row(f"{r['link']} lost", r.get("lost"), o.get("lost"))]
    ea, eb = a.latency["end_to_end"]["ticks"], b.latency["end_to_end"]["ticks"]
    out += [row("end to end p50 [ticks]", ea.get("p50_ticks"), eb.get("p50_ticks")),
            row("end to end p99 [ticks]", ea.get("p99_ticks"), eb.get("p99_ticks"))]
    return out


def claim_rows(a: Analysis, b: Analysis) -> list[dict]:
    ca = {c["id"]: c["holds"] for c in a.summary["claims"]}
    cb = {c["id"]: c["holds"] for c in b.summary["claims"]}
    return [row(cid, ca.get(cid), cb.get(cid)) for cid in dict.fromkeys([*ca, *cb])]


SECTIONS = (("Detection", detection_rows), ("Output spread", spread_rows),
            ("Events", event_rows), ("Latency", latency_rows), ("Claims", claim_rows))


def compare(a: Analysis, b: Analysis) -> dict:
    """The comparison document: labels, a note when the runs differ in scenario or seed."""
    notes = []
    for key in ("scenario", "seed"):
        if a.summary.get(key) != b.summary.get(key):
            notes.append(f"The runs differ in {key}: {a.summary.get(key)!r} against "
                         f"{b.summary.get(key)!r}.")
    return {"this": a.label, "other": b.label, "this_path": a.path, "other_path": b.path,
            "delta": "this - other", "notes": notes,
            "sections": [{"title": t, "rows": fn(a, b)} for t, fn in SECTIONS]}
