"""The baseline detectors beside the paper's (hil.core.baseline): on the same observer and
innovation, recorded in STATUS ``tests``, reported per test, switching only when asked."""

from __future__ import annotations

import numpy as np
import pytest

from hil.core.detector import PASSIVITY, RESIDUAL
from hil.scenario.load import build, parse_text
from hil.sim.engine import Simulation
from hil.sim.run import simulate
from tests.conftest import scenario_path


def _case_a(text: str | None = None):
    text = text or scenario_path("paper_case_a").read_text()
    return build(parse_text(text, "case_a"), "case_a", text)


@pytest.fixture(scope="module")
def attacked():
    return Simulation(_case_a()).run(6.0)


def test_the_passivity_test_fires_only_where_the_residual_test_fires(attacked):
    """x_hat' P H r > D + ||H' P x_hat|| r_bar implies ||r|| > r_bar (Cauchy-Schwarz, D >= 0):
    the instantaneous passivity test is never more sensitive than the two-sided residual
    test with the same bound, tick by tick."""
    bits = attacked.tests
    assert ((bits & PASSIVITY) != 0).sum() > 0
    assert not np.any(((bits & PASSIVITY) != 0) & ((bits & RESIDUAL) == 0))


def test_the_residual_test_keeps_the_guarantee_and_chi2_is_counted():
    """Attack-free, the residual test never fires (its bound is the passivity test's
    r_bar); the chi-square test's false alarms are whatever its model gives: counted."""
    s = simulate(_case_a(), None, 6.0, attacks=False, defense=True, twin=False).summary
    for a in s["agents"]:
        dets = a["detectors"]
        assert set(dets) == {"passivity", "drift", "residual", "chi2"}
        assert dets["residual"]["false_alarms"] == 0 and dets["passivity"]["false_alarms"] == 0
        assert a["alarms"] == []  # the baselines never raise the alarm by default
        assert isinstance(dets["chi2"]["false_alarms"], int)


def test_every_attack_window_has_each_tests_verdict():
    s = simulate(_case_a(), None, 6.0, attacks=True, defense=True, twin=False).summary
    for a in s["agents"]:
        for name, d in a["detectors"].items():
            assert len(d["delays_s"]) == len(a["windows"]), name
        for w in a["detections"]:  # which test raised the alarm: never a baseline
            assert set(w["tests"]) <= {"passivity", "drift"}, w
        # the residual test flags every window the passivity test flags, no later (the
        # same innovation and bound)
        dp, dr = a["detectors"]["passivity"]["delays_s"], a["detectors"]["residual"]["delays_s"]
        for p, r in zip(dp, dr, strict=True):
            assert p is None or (r is not None and r <= p)


def test_a_scenario_may_switch_on_a_baseline():
    """switch_on = ["residual"]: the alarm is then the residual test's, tick for tick."""
    text = scenario_path("paper_case_a").read_text().replace(
        "[detector]\n", '[detector]\nswitch_on = ["residual"]\n', 1)
    sc = _case_a(text)
    s = simulate(sc, None, 4.0, attacks=True, defense=True, twin=False).summary
    flagged_windows = [w for a in s["agents"] for w in a["detections"] if w["flagged_at"]]
    assert flagged_windows and all(w["tests"] == ["residual"] for w in flagged_windows)
    tr = Simulation(sc).run(4.0)
    flagged = tr.flag.any(axis=0)
    assert flagged.any()
    first = np.argmax(tr.flag, axis=0)
    for i in np.flatnonzero(flagged):
        assert tr.tests[first[i], i] & RESIDUAL
        assert first[i] == np.argmax((tr.tests[:, i] & RESIDUAL) != 0)
