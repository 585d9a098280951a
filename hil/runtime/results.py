"""What a finished networked run reports: summary.json (as ``hil sim`` writes it, mode "hil")
plus the run's facts, per-node health totals and the network figures, and their tables.

Network figures, both measured, both in the summary:

* ``links``: per hop, the recorder's ``log_time - publish_time`` of every message on the
  hop's key (hil.report.latency.link_stats) with the sequence gaps (loss), and ``sent``
  (the senders' own count, from health) against what was recorded (``missing``);
* ``nodes``: each node's final health, whose ``rx_latency`` is the same hop as its real
  receiver saw it, and whose ``lateness``/``deadline_misses`` are the pacing figures.

A node restarted mid-run (``network.restart``) has ``restarts`` (also the top-level
``restarts``: node -> count); its counters (COUNTERS, and the per-key ``sent`` and
``rejected``) add up the last health of every earlier process to its current one, so that
the totals cover the whole run (up to the last second before each death: health is sent
once a second); its other fields are the current process's. Attacks commanded with
``hil attack`` live in the attacker process: a restarted attacker has only the scenario's.
"""

from __future__ import annotations

import math

from rich.table import Table

from hil.core.attacks import AttackSpec
from hil.recording.reader import Recording, read_recording
from hil.report.jitter import health_auth
from hil.report.latency import LINKS, link_stats
from hil.report.summary import build_summary
from hil.report.terminal import compact_table
from hil.report.timing import detector_health, timing
from hil.runtime.supervisor import RunConfig, RunOutcome


def commanded_attacks(health: dict[str, dict]) -> list[AttackSpec]:
    """The attacks started by command during the run, from the attacker's final health."""
    out = []
    for a in health.get("attacker", {}).get("attacks", []):
        if a.get("source") != "command" or a.get("start_s") is None:
            continue
        stop = a.get("stop_s")
        out.append(AttackSpec(agent=int(a["agent"]) - 1, kind=a["kind"],
                              amplitude=float(a["amplitude"]), omega=float(a["omega"]),
                              phase=float(a["phase"]), offset=float(a["offset"]),
                              start=float(a["start_s"]),
                              stop=math.inf if stop is None else float(stop)))
    return out


#: Health fields that count from a process's start (added up across restarts).
COUNTERS = ("ticks", "deadline_misses", "msgs_in", "msgs_out", "cpu_s", "events",
            "failsafe_entries", "accepted", "steps", "waiting_ticks", "alarms", "lost",
            "commands", "written", "ignored", "callback_errors", "slips", "late_meas",
            "slips_seen", "reruns", "rerun_ticks", "refused", "lost_meas", "heartbeats",
            "hold_expired")
COUNTER_MAPS = ("sent", "rejected", "degraded")


def _add_counts(a: dict, b: dict) -> dict:
    return {k: a.get(k, 0) + b.get(k, 0) for k in {*a, *b}}


def merge_restarts(doc: dict, previous: list[dict]) -> dict:
    """A restarted node's health with its counters totalled over every process."""
    out = dict(doc)
    for old in previous:
        for k in COUNTERS:
            if isinstance(old.get(k), int | float) and isinstance(out.get(k, 0), int | float):
                out[k] = out.get(k, 0) + old[k]
        for k in COUNTER_MAPS:
            if isinstance(old.get(k), dict):
                out[k] = _add_counts(out.get(k) or {}, old[k])
    return out


def run_health(outcome: RunOutcome) -> dict[str, dict]:
    """node -> its health over the whole run (restarts merged, ``restarts`` added)."""
    out = {}
    for name in sorted({*outcome.health, *outcome.previous_health}):
        doc = merge_restarts(outcome.health.get(name, {}), outcome.previous_health.get(name, []))
        if outcome.restarts.get(name):
            doc["restarts"] = outcome.restarts[name]
        out[name] = doc
    return out


def node_totals(health: dict[str, dict]) -> dict[str, dict]:
    """Each node's final health document without the bulky or per-message fields."""
    drop = {"node", "seq", "t_send_ns", "final"}
    return {name: {k: v for k, v in doc.items() if k not in drop}
            for name, doc in sorted(health.items())}


def summarise(cfg: RunConfig, outcome: RunOutcome) -> dict:
    """summary.json of the run (the recorder's file must exist)."""
    sc = cfg.sc
    assert outcome.recording is not None
    rec = read_recording(outcome.recording)
    duration = outcome.start.duration_s if outcome.start else cfg.duration
    attacks = (list(sc.attacks) if cfg.attack else []) + commanded_attacks(outcome.health)
    health = run_health(outcome)
    agents = list(range(1, sc.n + 1))
    links = {}
    for link in LINKS:
        st = link_stats(rec.series, link, agents)
        st.pop("histogram", None)
        sent = sum(int((doc.get("sent") or {}).get(link.key, 0))
                   for doc in health.values())
        st["sent"] = sent
        st["missing"] = max(0, sent - int(st.get("count", 0)))  # lost or cut off at the end
        links[link.key] = st
    return build_summary(
        sc, rec.series, "hil", duration, attacks, cfg.defense, None,
        run_id=cfg.run_id, endpoint=outcome.endpoint,
        t0_ns=outcome.start.t0_ns if outcome.start else None,
        interrupted=outcome.interrupted, recording_truncated=rec.truncated,
        messages=rec.messages, links=links, nodes=node_totals(health),
        timing=timing(health, links, sc.cfg.tick_hz),
        detector_health=detector_health(health, sc.cfg.tick_hz),
        restarts=dict(outcome.restarts), startup_s=outcome.startup_s,
        health_auth=run_health_auth(outcome, rec))


def run_health_auth(outcome: RunOutcome, rec: Recording) -> dict[str, object]:
    """summary.json's ``health_auth``: whether the run's health was signed, the documents
    the supervisor ignored as forged and those the recorder set apart, per node."""
    recorded = health_auth(rec)
    return {"signed": outcome.health_signed, "forged": dict(outcome.forged_health),
            "recorder_verified": recorded["verified"],
            "recorded_unauthenticated": recorded["unauthenticated"]}


def _f(v: object, fmt: str = "{:.0f}") -> str:
    return fmt.format(v) if isinstance(v, int | float) else "-"


def timing_table(summary: dict) -> Table:
    """Per plant and controller: tick lateness and deadline misses; per node: traffic."""
    t = compact_table("pacing and traffic (node health)")
    for col in ("node", "ticks", "late ms\np50/p99/max", "misses", "in", "out", "rejec\nted",
                "rx ms\np50/p99", "restarts"):
        t.add_column(col, justify="right", overflow="fold", no_wrap=col == "node")
    for name, doc in summary.get("nodes", {}).items():
        late = doc.get("lateness") or {}
        rej = doc.get("rejected") or {}
        rx = list((doc.get("rx_latency") or {}).items())
        t.add_row(name, _f(doc.get("ticks")),
                  _ms("p50_us", late) + "/" + _ms("p99_us", late) + "/" + _ms("max_us", late),
                  _f(doc.get("deadline_misses")),
                  _f(doc.get("msgs_in")), _f(doc.get("msgs_out")),
                  _f(sum(rej.values()) if rej else 0),
                  "\n".join(f"{k} {_ms('p50_us', v)}/{_ms('p99_us', v)}" for k, v in rx) or "-",
                  _f(doc.get("restarts", 0)))
    return t


def _ms(field: str, d: dict) -> str:
    """A latency field of ``d`` (us) in ms, two significant digits."""
    v = d.get(field)
    return f"{v / 1e3:.2g}" if isinstance(v, int | float) else "-"


def link_table(summary: dict) -> Table:
    """Per hop: latency percentiles (recorder's view) and sequence gaps."""
    t = compact_table("hops (recorder: log_time - publish_time)")
    for col in ("key", "hop", "sent", "recor\nded", "p50 us", "p90 us", "p99 us", "max us",
                "gaps", "miss\ning"):
        t.add_column(col, justify="right", overflow="fold")
    for key, st in summary.get("links", {}).items():
        ms = {q: st.get(f"{q}_ms") for q in ("p50", "p90", "p99", "max")}
        t.add_row(key, st.get("link", ""), _f(st.get("sent")), _f(st.get("count")),
                  *(_f(v * 1e3) if isinstance(v, float) else "-" for v in ms.values()),
                  _f(st.get("lost")), _f(st.get("missing")))
    return t
