"""The timing alarm (hil.core.timing_alarm): its bound derived, its rate measured, and what
raises it (an attacker's timing) and what does not (a platform's stall)."""

from __future__ import annotations

import numpy as np
from scipy.stats import binom

from hil.core.timing_alarm import CAP, TimingMonitor, rate_upper_bound, timing_bound


def test_the_bound_is_the_least_count_the_union_bound_allows() -> None:
    b = timing_bound(500, 0.05, 1e-3, 1000)
    per_window = 1e-3 / 1000
    assert binom.sf(b.bound - 1, 500, 0.05) <= per_window < binom.sf(b.bound - 2, 500, 0.05)
    assert timing_bound(100, 0.9, 1e-3, 1000).bound <= 101  # a hopeless rate: never above


def test_the_rate_bound_is_clopper_pearson() -> None:
    # no fault in n ticks: 1 - alpha^(1/n)
    assert np.isclose(rate_upper_bound(0, 100, 1e-3), 1 - 1e-3 ** (1 / 100))
    assert rate_upper_bound(30, 100, 1e-3) > 0.3 and rate_upper_bound(100, 100, 1e-3) == 1.0


def _run(mon: TimingMonitor, faulty) -> int | None:
    for k, f in enumerate(faulty):
        mon.tick(k, bool(f))
    return mon.raised_at


def test_a_stall_of_the_platform_is_diluted_and_an_attackers_timing_is_not() -> None:
    """At 100 Hz with the defaults (5 s window, calibrated over 1 s): a quiet platform
    with 5% faults and one 20-tick stall raises nothing; one that turns every tick faulty
    after 3 s raises the alarm within 1.5 s; one faulty from the start (the
    attacker plays while the rate is measured) raises it when the calibration ends."""
    rng = np.random.default_rng(0)
    quiet = rng.random(1000) < 0.05
    quiet[400:420] = True
    assert _run(TimingMonitor(500, 0.05, 1e-3, 1000, 100), quiet) is None
    attacked = quiet.copy()
    attacked[300:] = True
    at = _run(TimingMonitor(500, 0.05, 1e-3, 1000, 100), attacked)
    assert at is not None and 300 < at < 450
    mon = TimingMonitor(500, 0.05, 1e-3, 1000, 100)
    assert _run(mon, np.ones(1000)) == 99 and mon.measured == (100, 100) and CAP == 0.5


def test_a_busy_platform_raises_its_own_bound() -> None:
    rng = np.random.default_rng(1)
    busy = rng.random(1000) < 0.25  # a loaded machine: a quarter of the ticks slip
    mon = TimingMonitor(500, 0.05, 1e-3, 1000, 100)
    assert _run(mon, busy) is None and mon.bound.p0 > 0.25


def test_check_prints_the_networked_constants_with_their_derivations() -> None:
    """``hil check --json`` carries them, derived from the scenario at the tick it uses."""
    import json

    from click.testing import CliRunner

    from hil.cli.main import cli
    from tests.conftest import scenario_path

    r = CliRunner().invoke(cli, ["check", str(scenario_path("paper_case_a")), "--json",
                                 "--tick-hz", "100"])
    net = json.loads(r.output)["network"]
    assert (net["horizon_ticks"], net["command_hold_ticks"], net["heartbeat_ticks"],
            net["deadline_ticks"]) == (100, 50, 12, 25)  # 1 s, 0.5 s, 0.25 s / 2, 0.25 s
    bound = timing_bound(500, 0.05, 1e-3, 1000)
    assert net["timing_alarm_bound"] == bound.bound and "Clopper-Pearson" in net["timing_alarm"]
    assert net["stated_sensor_lag_ticks"] == {str(i): 0 for i in range(1, 6)}
