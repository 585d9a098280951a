"""Detection times, health-message jitter and plant tick lateness of the synthetic run."""

from __future__ import annotations

import json

import pytest

from hil.report.jitter import counter_total, parse_health, parse_t0_ns
from tests.report import synth
from tests.report.conftest import Synthetic


def _agent(s: Synthetic, i: int) -> dict:
    return next(a for a in s.analysis.summary["agents"] if a["id"] == i)


def test_detection_times(synthetic: Synthetic) -> None:
    a1, a2 = _agent(synthetic, 1), _agent(synthetic, 2)
    assert a1["windows"] == [pytest.approx(list(synth.ATTACK))]
    assert a1["attack_onset_s"] == pytest.approx(0.4)
    assert a1["detected_at_s"] == pytest.approx(0.47)
    assert a1["detection_delay_s"] == pytest.approx(0.07)
    assert a1["returned_to_normal_s"] == pytest.approx(0.9)  # the end of its alarm
    assert a1["false_alarms"] == 0 and a1["missed_windows"] == []
    assert a1["armed_at_s"] == pytest.approx(synth.ARMED_AT)
    assert not a2["attacked"] and a2["false_alarm_times_s"] == [pytest.approx(0.2)]
    assert a2["defense_intervals"] == []


def test_claims_and_designs_come_from_the_recorded_scenario(synthetic: Synthetic) -> None:
    s = synthetic.analysis.summary
    assert s["scenario"] == "synthetic_pair" and s["seed"] == 3 and s["mode"] == "hil"
    ids = {c["id"]: c for c in s["claims"]}
    assert ids["no_false_alarms"]["holds"] is False
    assert ids["detection"]["holds"] is True
    assert all(a["miet_bound_s"] for a in s["agents"])
    # the synthetic run's health has deadline misses and gaps: only the real-time verdict
    notes = synthetic.analysis.notes
    assert len(notes) == 1 and notes[0].startswith("the run did NOT keep real time"), notes
    assert synthetic.analysis.jitter["real_time"]["worst_node"] == "plant_1"


def test_recording_facts(synthetic: Synthetic) -> None:
    r = synthetic.analysis.recording
    assert r["messages"] == synthetic.expected.messages
    assert r["health_messages"] == 20 and r["undecodable"] == 1
    assert r["health_off_schema"] == 20  # synth.py's documents are another tool's, not ours
    assert not r["truncated"] and r["recovered_fraction"] == pytest.approx(1.0)


def test_health_per_node(synthetic: Synthetic) -> None:
    j = synthetic.analysis.jitter
    assert [n["node"] for n in j["nodes"]] == ["plant_1", "plant_2", "gateway_1",
                                               "controller_1", "attacker"]
    assert j["unparsable_health_messages"] == 1
    p2 = next(n for n in j["nodes"] if n["node"] == "plant_2")
    assert p2["kind"] == "plant"
    assert p2["lateness_p50_ms"] == pytest.approx(0.051)
    assert p2["lateness_p99_ms"] == pytest.approx(0.150)
    assert p2["lateness_max_ms"] == pytest.approx(0.600)
    assert p2["ticks"] == 1000 and p2["deadline_misses"] == 4  # restarted half way
    assert p2["deadline_miss_ratio"] == pytest.approx(0.004)
    assert p2["rejections"] == 4 and p2["messages_out"] == 20000
    att = next(n for n in j["nodes"] if n["node"] == "attacker")
    assert att["lateness_max_ms"] is None and att["deadline_misses"] is None


def test_plant_tick_lateness_from_t0(synthetic: Synthetic) -> None:
    p = synthetic.analysis.jitter["plant_tick_lateness"]
    assert p["count"] == len(synthetic.expected.plant_lateness_ms)
    assert p["p50_ms"] == pytest.approx(0.05, abs=6e-4)
    assert p["late_over_one_tick"] == 0


@pytest.mark.parametrize("doc, want", [
    ({"tick_lateness_p99_ms": 0.4}, 0.4),
    ({"lateness_p99_us": 400}, 0.4),
    ({"tick_lateness": {"p99_ns": 400_000}}, 0.4),
    ({"lateness_p99": 0.0004}, 0.4),
    ({"other": 1}, None),
    ({"lateness_p99_ms": "slow"}, None),
])
def test_health_units_nesting_and_missing_fields(doc: dict, want: float | None) -> None:
    rec = parse_health("n", 0, json.dumps(doc).encode())
    assert rec is not None
    got = rec.fields["lateness_p99_ms"]
    assert got == (pytest.approx(want) if want is not None else None)


def test_health_rejects_non_objects_and_counts_restarts() -> None:
    assert parse_health("n", 0, b"[1, 2]") is None
    assert parse_health("n", 0, b"\xff") is None
    assert counter_total([1, 3, 5, 1, 2]) == 7
    assert counter_total([]) is None


def test_t0_forms() -> None:
    assert parse_t0_ns({"t0_ns": "1700000000000000000"}) == 1_700_000_000_000_000_000
    assert parse_t0_ns({"t0": "1700000000.5"}) == 1_700_000_000_500_000_000
    assert parse_t0_ns({"t0": "2023-11-14T22:13:20+00:00"}) == 1_700_000_000_000_000_000
    assert parse_t0_ns({}) is None and parse_t0_ns({"t0": "soon"}) is None
