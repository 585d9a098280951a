"""Everything a report says about one recording, recomputed from the recording alone.

The scenario comes from the recording too (metadata ``scenario`` key ``toml``, else the
attachment ``scenario.toml``), so a report needs no other file. When it does not parse, the
report still gives detection, latency and jitter, without the parts that need the agents'
designs (MIET bound, estimate-error bound), and says so in one note.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.core.detector import SWITCHING, test_mask
from hil.errors import UserError
from hil.net.codec import STATUS_FIELDS
from hil.recording.reader import Recording, RecordingError, Series, read_recording
from hil.report.auth import authentication
from hil.report.clock import estimate as clock_estimate
from hil.report.clock import last_health
from hil.report.jitter import (
    HealthRecord,
    health_auth,
    jitter_report,
    parse_t0_ns,
    read_health,
)
from hil.report.latency import latency_report
from hil.report.summary import decaying_agents, detector_facts, summarise
from hil.report.timing import timing, timing_line
from hil.scenario.load import Scenario, build, parse_text


@dataclass
class Analysis:
    """One recording, its scenario (when it parses) and every computed section."""

    path: str
    rec: Recording
    scenario: Scenario | None
    run: dict[str, str]
    tick_s: float
    duration_s: float
    summary: dict
    latency: dict
    jitter: dict
    health: list[HealthRecord]
    recording: dict
    #: Measurement authentication per agent (hil.report.auth).
    auth: dict = field(default_factory=dict)
    designs: list | None = None
    decaying: set[int] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)

    @property
    def ch(self) -> dict[str, Series]:
        return self.rec.series

    @property
    def agents(self) -> list[int]:
        return [a["id"] for a in self.summary["agents"]]

    @property
    def label(self) -> str:
        """Short name of the run in comparisons: mode, defense, file."""
        d = "defense" if self.summary["defense"] else "no defense"
        return f"{self.summary['mode']}, {d} ({Path(self.path).parent.name}/{Path(self.path).name})"

    def with_reference(self, spread_without_defense: dict) -> None:
        """Re-evaluate the claims with a no-defense run's spread (adds 'defense_helps')."""
        self.summary.update(summarise(
            self.ch, self.agents, self.duration_s, self.designs, self.tick_s, self.decaying,
            self.summary["defense"], spread_without_defense, switch=switching(self.scenario)))


def switching(sc: Scenario | None) -> int:
    """The tests that raise the alarm in the scenario's runs (default without a scenario)."""
    return test_mask(sc.cfg.detector.switch_on) if sc is not None else SWITCHING


def load(path: str | Path) -> Recording:
    """Read a recording (a truncated one as far as it goes); not MCAP is a RecordingError."""
    return read_recording(path)


def scenario_of(rec: Recording, seed: int | None) -> tuple[Scenario | None, str | None]:
    """The recorded scenario with its designs, or None and a one-line reason."""
    text = rec.metadata.get("scenario", {}).get("toml")
    if text is None and "scenario.toml" in rec.attachments:
        text = rec.attachments["scenario.toml"].decode("utf-8", "replace")
    if text is None:
        return None, "the recording holds no scenario"
    name = rec.metadata.get("scenario", {}).get("path") or "scenario.toml"
    try:
        sc = build(parse_text(text, name), name, text, seed)
        sc.designs  # noqa: B018 - fail here, with a note, rather than inside a figure
    except UserError as exc:
        return None, f"the recorded scenario does not load ({exc})"
    return sc, None


def _int(v: str | None) -> int | None:
    try:
        return None if v is None else int(v)
    except ValueError:
        return None


def _float(v: str | None) -> float | None:
    try:
        x = None if v is None else float(v)
    except ValueError:
        return None
    return x if x is not None and math.isfinite(x) and x > 0 else None


def _bool(v: str | None, default: bool) -> bool:
    return default if v is None else v.strip().lower() in ("1", "true", "yes", "on")


def _tick_s(sc: Scenario | None, run: dict[str, str], ch: dict[str, Series]) -> float:
    """The plant tick: the scenario's, else the run's tick_hz, else the y sample spacing."""
    if sc is not None:
        return sc.dt
    hz = _float(run.get("tick_hz"))
    if hz:
        return 1.0 / hz
    diffs = [np.median(np.diff(s.t_sim)) for t, s in ch.items()
             if t.endswith("/y") and len(s) > 1]
    return float(np.median(diffs)) if diffs else 1e-3


def _last_t_sim(ch: dict[str, Series]) -> float:
    return max((float(s.t_sim.max()) for s in ch.values() if len(s)), default=0.0)


def recording_facts(rec: Recording, health: int, bad_health: int, span_s: float,
                    expected_s: float | None, off_schema: int = 0) -> dict:
    """What was recovered from the file: messages, whether it was cut, how much of the run."""
    return {
        "path": rec.path,
        "bytes": Path(rec.path).stat().st_size,
        "truncated": rec.truncated,
        "messages": rec.messages + health,
        "codec_messages": rec.messages,
        "health_messages": health,
        "health_off_schema": off_schema,
        "undecodable": max(0, rec.undecodable - health - bad_health) + bad_health,
        "topics": len(rec.series),
        "recovered_span_s": span_s,
        "expected_duration_s": expected_s,
        "recovered_fraction": min(1.0, span_s / expected_s) if expected_s else None,
    }


def _header(sc: Scenario | None, rec: Recording, run: dict[str, str], duration: float,
            tick_s: float, defense: bool) -> dict:
    """The run facts that head summary.json, from the scenario or the run metadata."""
    det = detector_facts(sc) if sc else {"form": "?"}
    return {
        "scenario": sc.name if sc else (run.get("scenario") or Path(rec.path).stem),
        "scenario_path": sc.path if sc else None,
        "mode": run.get("mode", "?"),
        "seed": sc.seed if sc else _int(run.get("seed")),
        "duration_s": duration,
        "tick_hz": 1.0 / tick_s,
        "defense": defense,
        "detector": det,
        "run_id": run.get("run_id") or run.get("run"),
    }


def real_time(last: dict[str, dict], links: list[dict], tick_s: float) -> dict | None:
    """hil.report.timing's verdict from the nodes' last health and the links' sequence
    gaps (latency_report's rows); None without paced nodes' health (a simulated run)."""
    if not any(d.get("ticks") for d in last.values()):
        return None
    return timing(last, {r["key"]: {"missing": r.get("lost", 0)} for r in links}, 1.0 / tick_s)


def analyse(path: str | Path) -> Analysis:
    """Read a recording and compute every section of its report."""
    rec = load(path)
    health, bad_health = read_health(rec)
    if rec.messages == 0 and not health:
        raise RecordingError(f"{rec.path}: holds no complete message"
                             + (" (truncated)" if rec.truncated else ""))
    run = rec.metadata.get("run", {})
    sc, why = scenario_of(rec, _int(run.get("seed")))
    notes = [f"Without the scenario's designs (no MIET or estimate bounds): {why}."] if why else []
    tick_s = _tick_s(sc, run, rec.series)
    agents = list(range(1, sc.n + 1)) if sc else rec.agents()
    span = _last_t_sim(rec.series) + tick_s if rec.series else 0.0
    expected = _float(run.get("duration_s")) or (sc.duration if sc else None)
    defense = _bool(run.get("defense"), sc.cfg.control.defense if sc else True)
    attacks = sc.attacks if sc and _bool(run.get("attacks"), True) else []
    designs = sc.designs if sc else None
    decaying = decaying_agents(attacks)
    body = summarise(rec.series, agents, span, designs, tick_s, decaying, defense,
                     switch=switching(sc))
    summary = {**_header(sc, rec, run, span, tick_s, defense), **body}
    layout = _status_layout_note(rec.series)
    if layout:
        notes.append(layout)
    if rec.truncated:
        notes.append(_truncation_note(rec.messages + len(health), span, expected))
    auth = health_auth(rec)
    if auth["unauthenticated"]:
        notes.append(_forged_note(auth["unauthenticated"]))  # type: ignore[arg-type]
    latency = latency_report(rec.series, agents, tick_s)
    last = last_health(rec)
    verdict = real_time(last, latency["links"], tick_s)
    if verdict is not None and not verdict["kept"]:
        notes.append(timing_line(verdict).removeprefix("warning: "))
    t0 = parse_t0_ns(run)
    origin = t0 if t0 is not None else min(
        (int(s.log_time.min()) for s in rec.series.values() if len(s)), default=0)
    return Analysis(
        path=rec.path, rec=rec, scenario=sc, run=run, tick_s=tick_s, duration_s=span,
        summary=summary,
        latency={**latency, "clock": clock_estimate(last, agents)},
        jitter={**jitter_report(health, bad_health, rec.series, agents, t0, origin, tick_s),
                "real_time": verdict},
        health=health,
        recording={**recording_facts(rec, len(health), bad_health, span, expected,
                                     sum(not h.of_schema for h in health)),
                   "health_auth": auth},
        auth=authentication(rec.series, agents),
        designs=designs, decaying=decaying, notes=notes)


def _status_layout_note(ch: dict[str, Series]) -> str | None:
    """A recording from a codec with other STATUS fields would shift uahat: say so."""
    for topic, s in ch.items():
        y = ch.get(topic.replace("/status", "/y"))
        if topic.endswith("/status") and y is not None and len(s) and len(y):
            want = len(STATUS_FIELDS) + y.values.shape[1]
            if s.values.shape[1] != want:
                return (f"{topic} carries {s.values.shape[1]} values, this version expects "
                        f"{want} ({len(STATUS_FIELDS)} STATUS_FIELDS + p): status figures may "
                        "be shifted (recorded by another codec version).")
    return None


def _forged_note(forged: dict[str, int]) -> str:
    return (f"{sum(forged.values())} health documents failed authentication and are left "
            "out (recorded apart, node/<name>/health_unauthenticated): "
            + ", ".join(f"{node} {n}" for node, n in forged.items()) + ".")


def _truncation_note(messages: int, span: float, expected: float | None) -> str:
    of = f" of {expected:g} s ({100 * min(1.0, span / expected):.0f} %)" if expected else ""
    return (f"The recording is truncated (a killed run): recovered {messages} complete "
            f"messages covering {span:.3f} s{of}; the figures stop there.")
