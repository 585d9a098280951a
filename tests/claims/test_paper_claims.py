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
           "paper_case_b_damped", "paper_case_c", "msd_velocity", "noisy_exact_passive")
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


@pytest.mark.parametrize(("name", "hz"), cases(SHARP + VELOCITY))
def test_every_attack_after_arming_is_flagged_fast(name, hz):
    """Targets: every attack that starts after arming flagged; delay median <= 25 ms at
    1 kHz and <= 50 ms at 200 Hz, max <= 150 ms. Velocity outputs too: there a constant
    attack is visible only in its transient, which the drift test's low-passed innovation
    sees before the passivity test's worst-case bound does (it flagged 26 of msd_velocity's
    40 windows at 1 kHz; with the passivity test alone delays ran to 2.5 s and one ramp was
    missed)."""
    doc = sweep(name, hz)
    v = doc["verdict"]
    assert v["missed_after_arming"] == 0
    assert all(not a["missed"] for a in doc["agents"])
    assert v["delay_p50_s"] <= (0.025 if hz == 1000 else 0.050)
    assert v["delay_max_s"] <= 0.150


@pytest.mark.parametrize("hz", TICKS)
def test_with_sensor_noise_steps_above_the_detectable_size_are_flagged_and_events_stay_rare(hz):
    """noisy_exact_passive: the steps on agents 2 and 5 are above the size hil check states
    detectable within detect_within_s at that noise, so they are flagged in every seed
    (the ramp and the sine on agents 3 and 1 are below it: measured, not promised); no
    reading of the noise alone fires the trigger, so events stay well under half the
    ticks (0 false alarms: the test above)."""
    from hil.scenario.tick import load_for_run

    sc = load_for_run(str(scenario_path("noisy_exact_passive")), hz)
    doc = sweep("noisy_exact_passive", hz)
    for i in (2, 5):
        a = next(x for x in doc["agents"] if x["agent"] == i)
        size = max(abs(x.amplitude) for x in sc.attacks if x.agent == i - 1)
        assert size > sc.designs[i - 1].detectable, (i, size, sc.designs[i - 1].detectable)
        assert a["flagged"] == a["windows"] == len(SEEDS), a
    for r in run_sweep(str(scenario_path("noisy_exact_passive")), SEEDS[:2], hz, jobs=2):
        for a in r.attack_free["agents"]:
            assert a["events"] < 0.5 * sc.ticks(), a


#: scenarios that run the defense: their agents have no zero at s = 0, so defense mode's ESO
#: exists for each (hil.core.eso); for velocity outputs it cannot (a constant injection is
#: unobservable: hil check prints the rank as the proof) and the paper's estimator loop has
#: no stabilising gain with a usable observer, so those scenarios run detection only
DEFENDED = ("paper_case_a", "large_hetero_24", "exact_passive")


@pytest.mark.parametrize(("name", "hz"), cases(DEFENDED))
def test_defense_is_available_for_every_agent(name, hz):
    """Target: defense for every agent where the assumptions hold (large_hetero_24: at least
    22 of 24), with its loop's radius below 1 on the exact sampled model."""
    from hil.scenario.tick import load_for_run

    sc = load_for_run(str(scenario_path(name)), hz)
    for d in sc.designs:
        assert d.estimator == "eso" and d.defense_available
        assert d.defense_radius < 1


@pytest.mark.parametrize(("name", "hz"), cases(DEFENDED))
def test_defense_stays_bounded(name, hz):
    """The paper's 'bounded under attack': the spread during the attack never exceeds the
    initial spread (claim bounded_under_attack), with defense on, in every seed."""
    doc = sweep(name, hz)
    assert doc["verdict"]["defense_bounded"]
    for s in doc["seeds_detail"]:
        assert s["spread_max_defense"] <= s["initial_spread"], s
        assert "bounded_under_attack" not in s["claims_failed"], s


@pytest.mark.parametrize(("name", "hz"), cases(DEFENDED))
def test_defense_lowers_the_spread_in_every_seed(name, hz):
    assert sweep(name, hz)["verdict"]["defense_lower_spread_every_seed"]


@pytest.mark.parametrize(("name", "hz"), cases(DEFENDED))
def test_every_defended_agent_returns_to_normal_within_1_s(name, hz):
    """Target: back to normal within 1 s of an attack's end: release_s (0.5 s) of silence
    once the ESO's estimate is below its release level and the detector's observer has
    forgotten the attack."""
    for a in sweep(name, hz)["agents"]:
        if a["windows"]:
            assert a["never_returned"] == 0, a
            assert a["returned_after_max_s"] <= 1.0, a


@pytest.mark.parametrize(("name", "hz"), cases(DEFENDED))
def test_the_compensation_error_is_smaller_than_the_attack(name, hz):
    """RMS(u^a - uahat) < RMS(u^a) over the attack windows of every seed: the compensation
    removes part of every attack, except where the scenario's sines (up to 31 rad/s) run
    above an agent's ESO bandwidth (case A's agent 1 at 200 Hz): hil check warns for that
    agent, and its error stays below the error gain's peak that check prints."""
    from hil.scenario.tick import load_for_run
    from hil.scenario.verdict import findings

    sc = load_for_run(str(scenario_path(name)), hz)
    warned = {f.agent for f in findings(sc) if f.check == "defense" and f.level == "warn"}
    for a in sweep(name, hz)["agents"]:
        if a["windows"]:
            d = sc.designs[a["agent"] - 1]
            assert a["rms_ratio_max"] < 1 or (a["agent"] in warned
                                              and a["rms_ratio_max"] < d.eso.peak), a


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
    is one and the derived threshold it is flagged (by the drift test, about 0.45 s in; the
    passivity test alone flagged it at 0.8 s), when its injection is still a few units: the
    claim is reported as not holding."""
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
    from click.testing import CliRunner

    from hil.cli.main import cli

    def check(name: str, *extra: str):
        # in this process: the designs the sweeps above made are reused (a fresh
        # interpreter per scenario cost 30 s of the suite)
        return CliRunner().invoke(cli, ["check", str(scenario_path(name)), "--json", *extra])

    r = check("paper_case_b")
    assert r.exit_code == 1
    assert "0.5+0.866j" in r.stdout and "0.5-0.866j" in r.stdout
    for name in PASSING:
        assert check(name).exit_code == 0, name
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
