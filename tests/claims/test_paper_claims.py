"""The paper's claims on every shipped scenario, judged by 10-seed sweeps at 1 kHz and 200 Hz.

Each scenario that passes ``hil check`` is swept (hil.sim.sweep: per seed the attacked run
with and without defense, and an attack-free run). Where a claim does not hold here the test
pins what is measured and why, and the product says so (``holds: false`` in summary.json);
the numbers are never bent to match the paper.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache

import pytest

from hil.sim.sweep import aggregate, run_sweep
from tests.conftest import agent, claim, scenario_path, sim_summary

SEEDS = list(range(10))
TICKS = (1000.0, 200.0)
#: every shipped scenario that passes hil check (paper_case_b fails it, tested below)
PASSING = ("paper_case_a", "paper_undetectable", "large_hetero_24", "exact_passive",
           "paper_case_b_damped", "paper_case_c", "msd_velocity")
#: agents with a transmission zero at s = 0 (velocity outputs): a constant attack is visible
#: only in its transient, and the estimate keeps an offset the output cannot see
VELOCITY = ("paper_case_b_damped", "paper_case_c", "msd_velocity")
#: scenarios whose every agent is free of that zero and whose attacks start after arming
SHARP = ("paper_case_a", "large_hetero_24", "exact_passive")


@cache
def sweep(name: str, tick_hz: float) -> dict:
    return aggregate(run_sweep(str(scenario_path(name)), SEEDS, tick_hz, jobs=2))


def cases(names=PASSING):
    return [pytest.param(n, hz, id=f"{n}-{hz:g}Hz") for n in names for hz in TICKS]


@pytest.mark.parametrize(("name", "hz"), cases())
def test_no_false_alarm_in_attacked_or_attack_free_seeds(name, hz):
    doc = sweep(name, hz)
    assert doc["verdict"]["false_alarms"] == 0, [
        (a["agent"], a["false_alarms_attacked"], a["false_alarms_attack_free"])
        for a in doc["agents"]]


@pytest.mark.parametrize(("name", "hz"), cases())
def test_every_detector_arms_when_its_design_says_and_within_1_5_s_or_check_says_so(name, hz):
    """The arming time is a fixed time of the design (no event can reset it): every seed's
    detector arms exactly then. The design keeps it within 1.5 s; where its search cannot
    (one agent of large_hetero_24 at 200 Hz: 1.565 s), hil check warns."""
    from hil.scenario.tick import load_for_run
    from hil.scenario.verdict import findings

    sc = load_for_run(str(scenario_path(name)), hz)
    late = {f.agent for f in findings(sc) if f.check == "arming" and f.level == "warn"}
    for a in sweep(name, hz)["agents"]:
        d = sc.designs[a["agent"] - 1]
        assert a["armed_at_max_s"] == pytest.approx(d.arm_s, abs=1e-9), a
        assert d.arm_s <= 1.5 or a["agent"] in late, a


@pytest.mark.parametrize(("name", "hz"), cases(SHARP))
def test_every_attack_after_arming_is_flagged_fast(name, hz):
    """Targets: every attack that starts after arming flagged; delay median <= 25 ms at
    1 kHz and <= 50 ms at 200 Hz, max <= 150 ms."""
    doc = sweep(name, hz)
    v = doc["verdict"]
    assert v["missed_after_arming"] == 0
    assert all(not a["missed"] for a in doc["agents"])
    assert v["delay_p50_s"] <= (0.025 if hz == 1000 else 0.050)
    assert v["delay_max_s"] <= 0.150


@pytest.mark.parametrize(("name", "hz"), cases(VELOCITY))
def test_velocity_outputs_are_flagged_but_slowly_when_the_attack_starts_small(name, hz):
    """Measured, not the targets: with a zero at s = 0 an attack is seen only through its
    transient; delays run to 1-2.5 s for slow-starting attacks (|u^a| at the flag is then
    small) and one ramp of msd_velocity, started while its agent still moves fast, is
    masked by the plant's own dissipation (D of hil.core.detector) and missed. These
    scenarios run with defense off (DEFENDED below)."""
    doc = sweep(name, hz)
    flagged = sum(a["flagged"] for a in doc["agents"])
    windows = sum(a["windows"] - a["covered"] for a in doc["agents"])
    assert flagged >= windows - 1 and doc["verdict"]["missed_after_arming"] <= 1
    assert doc["verdict"]["delay_p50_s"] <= 0.2
    assert doc["verdict"]["delay_max_s"] <= 3.0


#: scenarios that run the defense (for velocity outputs the paper's estimator loop has no
#: stabilising gain with a usable observer once the tick of command delay is in the loop,
#: so their scenarios run detection only: hil check says why, docs/design.md note 14)
DEFENDED = ("paper_case_a", "large_hetero_24", "exact_passive")


@pytest.mark.parametrize(("name", "hz"), [
    *cases(("paper_case_a", "exact_passive")),
    pytest.param("large_hetero_24", 1000.0, id="large_hetero_24-1000Hz")])
def test_defense_stays_bounded(name, hz):
    """The paper's 'bounded under attack': the spread during the attack never exceeds the
    initial spread (claim bounded_under_attack), with defense on, in every seed."""
    doc = sweep(name, hz)
    assert doc["verdict"]["defense_bounded"]
    for s in doc["seeds_detail"]:
        assert s["spread_max_defense"] <= s["initial_spread"], s
        assert "bounded_under_attack" not in s["claims_failed"], s


@pytest.mark.parametrize(("name", "hz"), [
    pytest.param("paper_case_a", 1000.0, id="paper_case_a-1000Hz"),
    pytest.param("exact_passive", 1000.0, id="exact_passive-1000Hz"),
    pytest.param("exact_passive", 200.0, id="exact_passive-200Hz")])
def test_defense_lowers_the_spread_in_every_seed(name, hz):
    assert sweep(name, hz)["verdict"]["defense_lower_spread_every_seed"]


@pytest.mark.parametrize(("name", "hz"), cases(("paper_case_a", "exact_passive")))
def test_every_defended_agent_returns_to_normal(name, hz):
    for a in sweep(name, hz)["agents"]:
        if a["windows"]:
            assert a["never_returned"] == 0, a


@pytest.mark.parametrize("hz", TICKS)
def test_large_hetero_defense_is_limited_by_the_paper_estimator(hz):
    """Measured, not the target. With the tick of command delay, 14 of the 24 agents have no
    gain that keeps the paper's estimation loop stable with the detector armed within 1.5 s:
    they run without defense (hil check warns for each). Where it runs, the estimate is
    limited by the agents' slow transmission zeros (docs/design.md note 14): the spread with
    defense stays within 10% of the spread without it, in every seed."""
    from hil.scenario.tick import load_for_run

    sc = load_for_run(str(scenario_path("large_hetero_24")), hz)
    assert sum(not d.gains.defense for d in sc.designs) >= 10
    for s in sweep("large_hetero_24", hz)["seeds_detail"]:
        assert abs(s["spread_mean_defense"] - s["spread_mean_no_defense"]) <= 0.1 * s[
            "spread_mean_no_defense"], s


def test_at_200_hz_the_defense_cannot_track_the_fastest_sines():
    """Measured, not the target: at 5 ms ticks, with the tick of command delay, the
    estimate's bandwidth (printed by hil check) is below the paper's fastest sines (up to
    31 rad/s). Case A: the spread with defense is lower in 9 seeds of 10 and within 1% in
    the tenth. large_hetero_24: an agent whose estimate's event noise exceeds the release
    level stays in defense mode after the attack; hil check warns for each such agent."""
    a = sweep("paper_case_a", 200.0)
    worse = [s for s in a["seeds_detail"]
             if s["spread_mean_defense"] >= s["spread_mean_no_defense"]]
    assert len(worse) <= 1
    assert all(s["spread_mean_defense"] <= 1.01 * s["spread_mean_no_defense"] for s in worse)
    big = sweep("large_hetero_24", 200.0)
    assert any(r["never_returned"] for r in big["agents"])
    # and hil check warned: the estimate's event noise exceeds the release level there
    from hil.scenario.tick import load_for_run
    from hil.scenario.verdict import findings

    sc = load_for_run(str(scenario_path("large_hetero_24")), 200.0)
    warned = {f.agent for f in findings(sc) if f.check == "release" and f.level == "warn"}
    stuck = {r["agent"] for r in big["agents"] if r["never_returned"]}
    assert stuck <= warned


def test_case_a_returns_to_normal_within_about_1_s_at_1_khz():
    """Target (1 s) met at 1 kHz by agents 2, 4 and 5; agent 1, whose estimate is the
    slowest (relative degree 2, the weakest output), takes up to 1.09 s. At 200 Hz its
    estimate settles more slowly still and it returns up to about 2.2 s after the attack."""
    back = {a["agent"]: a["returned_after_max_s"] for a in sweep("paper_case_a", 1000.0)[
        "agents"] if a["windows"]}
    assert all(back[i] <= 1.0 for i in (2, 4, 5)), back
    assert back[1] <= 1.1, back


def test_case_a_estimate_beats_no_estimate_where_its_bandwidth_allows():
    """RMS(u^a - uahat) < RMS(u^a) for the agents whose estimator is fast (4, 5 at 1 kHz);
    agents 1 and 2 track the paper's sines only up to about 11 and 19 rad/s (the defense
    bandwidth hil check prints), so in the seeds with faster sines their ratio exceeds 1."""
    doc = sweep("paper_case_a", 1000.0)
    ratio = {a["agent"]: a["rms_ratio_max"] for a in doc["agents"] if a["windows"]}
    assert ratio[4] < 1 and ratio[5] < 1
    assert ratio[1] > 1


def test_case_a_summary_claims_agree_with_the_sweep():
    s = sim_summary("paper_case_a")
    assert claim(s, "detection")["holds"] is True
    assert claim(s, "no_false_alarms")["holds"] is True
    assert claim(s, "unattacked_silent")["holds"] is True
    assert claim(s, "defense_helps")["holds"] is True
    assert claim(s, "practical_consensus")["holds"] is True
    a3 = agent(s, 3)
    assert not a3["attacked"] and a3["alarms"] == []


def test_zeno_free_and_inter_event_time_against_the_miet_bound():
    s = sim_summary("paper_case_a")
    for a in s["agents"]:
        assert a["min_inter_event_s"] >= 1e-3 - 1e-12  # events only on ticks
        assert a["min_inter_event_s"] >= a["miet_bound_s"]
    assert claim(s, "miet")["holds"] is True


def test_attack_estimate_error_exceeds_the_remark_bound():
    """Remark attack_estimate_error_bound claims ||u^a - uahat|| <= psi t_d; the estimator
    integrates the held-sample innovation and converges in tens of ms, so the bound fails."""
    c = claim(sim_summary("paper_case_a"), "estimate_bound")
    assert c["holds"] is False
    assert max(v["max_error"] / v["bound_psi_td"] for v in c["measured"].values()) > 10


def test_case_c_has_more_events_than_case_a():
    a = sum(x["events"] for x in sim_summary("paper_case_a", attacks=False)["agents"])
    c = sum(x["events"] for x in sim_summary("paper_case_c", attacks=False)["agents"])
    assert c > 1.5 * a


def test_the_decaying_attack_of_the_conclusion_is_flagged_here():
    """The conclusion says its decaying attack keeps passivity; with a storage function that
    is one and the derived threshold it is flagged, about 0.8 s in, when its injection is
    still a few units: the claim is reported as not holding."""
    s = sim_summary("paper_undetectable")
    a2 = agent(s, 2)
    assert a2["attacked"] and a2["alarms"]
    assert claim(s, "undetectable_2")["holds"] is False
    assert all(a["alarms"] == [] for a in s["agents"] if a["id"] != 2)


def test_practical_consensus_is_measured_at_the_end_when_the_attack_lasts_to_it():
    s = sim_summary("paper_undetectable")
    c = claim(s, "practical_consensus")
    assert c["measured"]["final"] == pytest.approx(s["output_spread"]["final"]["end"])
    assert c["holds"] is True


def test_check_fails_on_case_b_as_printed_and_passes_the_others():
    def check(name: str, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "hil.cli.main", "check",
                               str(scenario_path(name)), "--json", *extra],
                              capture_output=True, text=True)

    r = check("paper_case_b")
    assert r.returncode == 1
    assert "0.5+0.866j" in r.stdout and "0.5-0.866j" in r.stdout
    for name in PASSING:
        assert check(name).returncode == 0, name
    at200 = json.loads(check("paper_case_a", "--tick-hz", "200").stdout)["constants"]
    at1k = json.loads(check("paper_case_a").stdout)["constants"]
    assert at200["1"]["dt"] == 5e-3 and at1k["1"]["dt"] == 1e-3
    assert at200 != at1k  # designed again at the tick


def test_sim_refuses_a_scenario_whose_check_fails(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hil.cli.main", "sim",
                        str(scenario_path("paper_case_b")), "-o", str(tmp_path / "b")],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert "hil check fails" in r.stderr and "--force" in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "hil.cli.main", "sim",
                        str(scenario_path("paper_case_b")), "-o", str(tmp_path / "b"),
                        "--force", "--duration", "0.5", "--no-twin"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    forced = json.loads((tmp_path / "b" / "summary.json").read_text())["forced_past_checks"]
    assert any("passivity" in f for f in forced) and any("closed_loop" in f for f in forced)
