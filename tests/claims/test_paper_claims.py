"""The paper's claims on the shipped scenarios, as measured by this implementation.

Where a claim does not hold here, the test pins the observed behaviour and checks that
summary.json says ``"holds": false``; the numbers are never bent to match the paper.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import agent, claim, scenario_path, sim_summary

CASE_A = "paper_case_a"


def test_detection_follows_the_onset_for_armed_attacked_agents():
    s = sim_summary(CASE_A)
    for i in (1, 2, 4):
        a = agent(s, i)
        assert a["attacked"] and a["attack_onset_s"] == pytest.approx(2.0, abs=2e-3)
        assert 0 < a["detection_delay_s"] < 0.6, (i, a["detection_delay_s"])
        assert a["armed_at_s"] < a["attack_onset_s"]


def test_agent_5_is_missed_because_its_detector_was_not_armed_at_the_onset():
    """Observed, not claimed by the paper: with seed 1 the balance of agent 5 does not
    settle before t = 2 s (Assumption assum_obs fails), so its detector arms too late."""
    s = sim_summary(CASE_A)
    a5 = agent(s, 5)
    assert a5["attacked"] and a5["detected_at_s"] is None
    assert a5["armed_at_s"] > a5["attack_onset_s"]
    c = claim(s, "detection")
    assert c["holds"] is False and c["measured"]["delay_s"]["5"] is None


@pytest.mark.parametrize("seed", range(10))
def test_silence_without_attack(seed):
    s = sim_summary(CASE_A, seed, attacks=False, duration=6.0)
    assert all(a["alarms"] == [] for a in s["agents"])
    assert claim(s, "no_false_alarms")["holds"] is True
    assert all(a["armed_at_s"] is not None for a in s["agents"])


def test_unattacked_agent_3_is_never_flagged():
    s = sim_summary(CASE_A)
    a3 = agent(s, 3)
    assert not a3["attacked"] and a3["alarms"] == [] and a3["false_alarms"] == 0
    assert claim(s, "unattacked_silent")["holds"] is True


def test_outputs_stay_bounded_under_attack_with_defense():
    s = sim_summary(CASE_A)
    sp = s["output_spread"]
    assert np.isfinite(sp["during_attack"]["max"])
    assert sp["during_attack"]["max"] < 0.05 * sp["initial"]["max"]
    assert claim(s, "bounded_under_attack")["holds"] is True
    assert claim(s, "practical_consensus")["holds"] is True


def test_defense_against_no_defense_measured_both_ways():
    with_def = sim_summary(CASE_A)
    without = sim_summary(CASE_A, defense=False)
    c = claim(with_def, "defense_helps")
    assert c["holds"] is True
    assert c["measured"]["with_defense_mean"] == pytest.approx(
        with_def["output_spread"]["during_attack"]["mean"])
    assert c["measured"]["without_defense_mean"] == pytest.approx(
        without["output_spread"]["during_attack"]["mean"])
    assert with_def["output_spread"]["during_attack"]["mean"] < 0.5 * without[
        "output_spread"]["during_attack"]["mean"]
    assert all(a["max_estimation_error"] is None for a in without["agents"])


def test_zeno_free_and_inter_event_time_against_the_miet_bound():
    s = sim_summary(CASE_A)
    for a in s["agents"]:
        assert a["min_inter_event_s"] >= 1e-3 - 1e-12  # events only on ticks
        assert a["min_inter_event_s"] >= a["miet_bound_s"]
    assert claim(s, "miet")["holds"] is True


def test_event_density_before_during_after_the_attack():
    r = sim_summary(CASE_A)["event_rate_per_agent_hz"]
    assert r["before_attack"] > r["during_attack"] > r["after_attack"] > 0
    assert claim(sim_summary(CASE_A), "event_density")["holds"] is True


def test_attack_estimate_error_exceeds_the_remark_bound():
    """Remark attack_estimate_error_bound claims ||u^a - uahat|| <= psi t_d; with event-
    triggered ybar the estimator integrates the held-sample error and the bound fails."""
    c = claim(sim_summary(CASE_A), "estimate_bound")
    assert c["holds"] is False
    assert all(v["max_error"] > 10 * v["bound_psi_td"] for v in c["measured"].values())


def test_case_c_has_more_events_than_case_a():
    a = sum(x["events"] for x in sim_summary(CASE_A, attacks=False)["agents"])
    c = sum(x["events"] for x in sim_summary("paper_case_c", attacks=False)["agents"])
    assert c > 1.5 * a


def test_the_decaying_attack_keeps_passivity_and_stays_undetected():
    s = sim_summary("paper_undetectable")
    assert agent(s, 2)["attacked"] and agent(s, 2)["alarms"] == []
    assert claim(s, "undetectable_2")["holds"] is True
    assert all(a["alarms"] == [] for a in s["agents"])


def test_check_fails_on_case_b_as_printed_and_passes_the_others():
    def check(name: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "hil.cli.main", "check",
                               str(scenario_path(name)), "--json"],
                              capture_output=True, text=True)

    r = check("paper_case_b")
    assert r.returncode == 1
    assert "0.5+0.866j" in r.stdout and "0.5-0.866j" in r.stdout
    for name in ("paper_case_a", "paper_case_b_damped", "paper_case_c", "paper_undetectable"):
        assert check(name).returncode == 0, name
    # at the tick of the README's networked quick start: checked on its own constants
    r = subprocess.run([sys.executable, "-m", "hil.cli.main", "check",
                        str(scenario_path("paper_case_a")), "--json", "--tick-hz", "200"],
                       capture_output=True, text=True)
    at200 = json.loads(r.stdout)["constants"]
    at1k = json.loads(check("paper_case_a").stdout)["constants"]
    assert r.returncode == 0 and at200 != at1k
