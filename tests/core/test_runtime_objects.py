"""Trigger, estimator, detector and switching law, one behaviour each."""

import numpy as np
import pytest

from hil.core.attacks import AttackSchedule, AttackSpec
from hil.core.controller import SwitchingLaw
from hil.core.detector import DetectorConstants, PassivityDetector
from hil.core.estimator import AttackEstimator
from hil.core.trigger import EventTrigger
from tests.builders import case_a


def trigger(omega: float = 1.0, gamma: float = 99.0) -> EventTrigger:
    one = np.ones(1)
    return EventTrigger(gamma * one, 0 * one, omega * one, one, one, one, 1e-3, 0 * one, 1)


def test_trigger_fires_first_then_when_the_error_reaches_the_threshold():
    tr = trigger()  # (gamma + d c2) |e|^2 >= Omega  <=>  |e| >= 0.1 with eta = 0
    assert tr.step(np.array([[1.0]]))[0]
    assert not tr.step(np.array([[1.09]]))[0]
    assert tr.eta[0] > 0  # eta integrates c2 |e|^2 between events
    assert tr.step(np.array([[1.2]]))[0]
    assert tr.ybar[0, 0] == 1.2


def test_dynamic_variable_delays_events():
    """d c1 eta enlarges the threshold: the same drift fires later with eta0 > 0."""
    def first_event(eta0: float) -> int:
        one = np.ones(1)
        tr = EventTrigger(99 * one, 0 * one, one, one, one, one, 1e-3, eta0 * one, 1)
        tr.step(np.zeros((1, 1)))
        return next(k for k in range(1, 10000) if tr.step(np.array([[k * 1e-3]]))[0])
    assert first_event(50.0) > first_event(0.0)


def _estimate(reading: str, steps: int) -> float:
    """The exact loop of one case-A agent under a constant attack, defense on from t = 0."""
    from hil.core.design import GainSpec, design_gains
    from hil.core.loop import SampledLoop

    m, dt, ua = case_a(2), 1e-3, 3.0
    g = design_gains(m, GainSpec("paper-search"), dt)
    lp = SampledLoop.of(m, g.H, g.G, dt)
    est = AttackEstimator([g.G])
    x, xh = np.zeros(3), np.zeros(3)
    for _ in range(steps):
        prev = est.uahat[0].copy()
        u = -prev  # u^d = u^n - uahat_{k-1}, with u^n = 0 (one agent)
        r = m.C @ x - m.C @ xh
        est.step(r[None], np.array([True]))
        if reading == "applied":  # u in (attack_estimate) read as the applied control
            est.uahat[0] += prev
        xh = lp.Ad @ xh + lp.Bd @ (u + prev) + lp.Hd @ r
        x = lp.Ad @ x + lp.Bd @ (u + ua)
    return float(est.uahat[0, 0])


def test_causal_estimator_recovers_a_constant_attack_and_the_other_reading_diverges():
    """Note 2: with u_k = u^n_k - uahat_{k-1} the estimate converges to u^a; reading u in
    (attack_estimate) as the applied control doubles the previous estimate each step."""
    assert abs(_estimate("causal", 3000) - 3.0) < 0.05
    assert abs(_estimate("applied", 60)) > 1e6


def _detector(form: str = "instantaneous", window: int = 1, arm: int = 3,
              envelope: tuple[float, ...] = (1.0,), delay: int = 0) -> PassivityDetector:
    """A one-state agent (A = -1, B = C = 1, P = 1, H = 2): passive with identity storage."""
    one = np.ones((1, 1))
    c = DetectorConstants(A=-one, B=one, H=2 * one, P=one, nu=0.0, noise=0.1,
                          envelope=np.array(envelope), arm_ticks=arm, residual=0.0)
    return PassivityDetector([c], 1e-3, form, window, delay_ticks=delay)


def _tick(det: PassivityDetector, x: float, u: float, r: float):
    a = lambda v: np.array([[v]])  # noqa: E731
    return det.step(a(u), a(x), a(x), a(r))


def test_statistic_is_the_dissipation_minus_the_innovation_term_and_the_threshold_bounds_it():
    """statistic = D(xhat, u) - xhat' P H r exactly, D = x^2 here; the threshold is
    ||H' P xhat|| r_bar (+ rounding), r_bar = noise + the initial-error envelope."""
    det = _detector(arm=0, envelope=(0.5,))
    t = _tick(det, x=2.0, u=0.3, r=0.05)
    assert t.statistic[0] == pytest.approx(2.0**2 - 2.0 * 2.0 * 0.05)
    assert t.threshold[0] == pytest.approx(2 * 2.0 * (0.1 + 0.5), rel=1e-6)
    t = _tick(det, x=2.0, u=0.3, r=0.05)  # past the envelope: noise alone
    assert t.threshold[0] == pytest.approx(2 * 2.0 * 0.1, rel=1e-6)


def test_detector_tests_only_from_its_arming_tick_and_flags_an_innovation_beyond_the_bound():
    det = _detector(arm=3)
    for _ in range(3):  # an innovation far beyond the bound, before arming: not tested
        t = _tick(det, x=1.0, u=0.0, r=10.0)
        assert not t.armed[0] and not t.violation[0]
    t = _tick(det, x=1.0, u=0.0, r=0.09)  # within the bound: silent
    assert t.armed[0] and not t.violation[0]
    t = _tick(det, x=1.0, u=0.0, r=10.0)
    assert t.violation[0] and t.flag[0]
    assert not _tick(det, x=1.0, u=0.0, r=-10.0).violation[0]  # energy drawn, not supplied


def test_a_test_waits_for_its_data_and_is_void_when_it_never_comes():
    """delay_ticks = 2 (the networked controller's history horizon): a tick's violation is
    decided once the caller settles it (every measurement up to it is in), or at the
    deadline two ticks later: then void, counted, never a violation (no evidence)."""
    det = _detector(arm=0, delay=2)
    seen = [_tick(det, x=1.0, u=0.0, r=r).violation[0] for r in (0.0, 10.0, 0.0, 0.0)]
    assert seen == [False, False, False, False]  # tick 1's violation: its data never came
    assert det.state.voided[0] == 2  # ticks 0 and 1, decided at the deadline
    det.settle(0)  # every measurement up to this tick is in: its test is final at once
    t = _tick(det, x=1.0, u=0.0, r=10.0)
    assert t.violation[0] and t.flag[0]
    _tick(det, x=1.0, u=0.0, r=10.0)  # tick 5 violates, unsettled ...
    det.withdraw(1, 1)  # ... and its data is lost for good: withdrawn before its decision
    det.settle(0)
    assert not _tick(det, x=1.0, u=0.0, r=0.0).violation[0]
    assert det.state.voided[0] == 3
    inst = _detector(arm=0)
    assert _tick(inst, x=1.0, u=0.0, r=10.0).violation[0]  # delay 0 (the simulator): at once


def test_windowed_form_integrates_statistic_and_threshold_over_the_window():
    W = 4
    det, inst = _detector("windowed", W, arm=0), _detector(arm=0)
    rng = np.random.default_rng(0)
    s, th = [], []
    for x, u, r in rng.normal(size=(12, 3)):
        a, b = _tick(det, x, u, r), _tick(inst, x, u, r)
        s.append((a.statistic[0], b.statistic[0]))
        th.append((a.threshold[0], b.threshold[0]))
    k = 10
    assert s[k][0] == pytest.approx(1e-3 * sum(v for _, v in s[k - W + 1:k + 1]))
    assert th[k][0] == pytest.approx(1e-3 * sum(v for _, v in th[k - W + 1:k + 1]))


def test_hysteresis_releases_only_after_a_quiet_window_with_a_small_estimate():
    law = SwitchingLaw(1, "hysteresis", 3, np.array([1.0]))
    on, off, big, small = np.array([True]), np.array([False]), np.array([5.0]), np.array([0.1])
    assert law.update(on, on, big)[0][0] and law.mode[0] == 1
    for _ in range(5):
        law.update(off, off, big)
    assert law.mode[0] == 1  # estimate still large
    law.update(off, off, small)
    law.update(off, off, small)
    assert law.mode[0] == 1  # small, but not yet for the whole window
    law.update(off, off, small)
    assert law.mode[0] == 0
    latched = SwitchingLaw(1, "latched", 1, np.array([1e9]))
    latched.update(on, on, small)
    for _ in range(5):
        latched.update(off, off, small)
    assert latched.mode[0] == 1
    no_def = SwitchingLaw(1, "latched", 1, np.array([1.0]), defense_enabled=False)
    no_def.update(on, on, small)
    assert no_def.alarm[0] and no_def.mode[0] == 0


def test_attack_schedule_windows_and_condition_triggers():
    sine = AttackSpec(agent=0, kind="sine", amplitude=2.0, omega=3.0, start=1.0, stop=2.0)
    cond = AttackSpec(agent=1, kind="step", amplitude=4.0, when="output_above", level=5.0,
                      duration=0.5)
    s = AttackSchedule([sine, cond], 2, 1)
    assert np.all(s.inject(0.5, np.zeros((2, 1))) == 0)
    assert s.inject(1.5, np.zeros((2, 1)))[0, 0] == 2.0 * np.sin(4.5)
    assert s.inject(2.0, np.zeros((2, 1)))[0, 0] == 0
    assert s.inject(3.0, np.array([[0.0], [6.0]]))[1, 0] == 4.0
    assert s.inject(3.6, np.zeros((2, 1)))[1, 0] == 0
    r = AttackSpec(agent=0, kind="random", amplitude=1.0, hold=0.1, seed=7)
    assert r.signal(0.05, 0.0) == r.signal(0.09, 0.0) != r.signal(0.15, 0.0)
    d = AttackSpec(agent=0, kind="decaying", amplitude=1.0, rate=2.0, omega=1.0)
    assert abs(d.signal(5.0, 0.0)) <= np.exp(-10.0)


def test_random_attack_with_a_negative_amplitude_is_bounded_by_its_size() -> None:
    """uniform in [-|a|, |a|] (numpy refuses a reversed interval): found by hypothesis
    through the attacker's command path; the scalar and vectorised paths agree."""
    from hil.core.attacks import AttackSpec

    t = np.linspace(0.0, 2.0, 41)
    up, down = (AttackSpec(agent=0, kind="random", amplitude=a, hold=0.1, seed=7, start=0.0,
                           stop=10.0) for a in (4.0, -4.0))
    assert np.array_equal(up.signals(t, 0.0), down.signals(t, 0.0))
    assert np.abs(down.signals(t, 0.0)).max() <= 4.0
    assert [down.signal(x, 0.0) for x in t] == down.signals(t, 0.0).tolist()
