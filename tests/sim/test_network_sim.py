"""The simulator with links (hil.sim.network): the ideal simulator's twin when the links
change nothing, and a deterministic reference of detection through a delayed sensor link."""

from __future__ import annotations

import numpy as np
import pytest

from hil.scenario.tick import load_for_run, with_sensor_latency
from hil.sim.engine import Simulation
from hil.sim.network import NetworkedSimulation, has_links
from hil.sim.run import simulate
from tests.conftest import scenario_path

HZ = 100.0


@pytest.fixture(scope="module")
def case_a():
    return load_for_run(str(scenario_path("paper_case_a")), HZ)


def test_without_links_it_is_the_ideal_simulator_to_the_bit(case_a) -> None:
    assert not has_links(case_a)
    ideal = Simulation(case_a, attacks=False)
    ideal.stepwise = True
    a = ideal.run(3.0)
    b = NetworkedSimulation(case_a, attacks=False).run(3.0)
    for f in ("y", "x", "u", "uc", "yhat", "statistic", "threshold", "event"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def _with_latency(tmp_path, latency_ms: float):
    path = tmp_path / f"lat{latency_ms:g}.toml"
    path.write_text(with_sensor_latency(scenario_path("paper_case_a").read_text(), latency_ms))
    return load_for_run(str(path), HZ)


@pytest.mark.parametrize("latency_ms", [20.0, 50.0])
def test_a_delayed_sensor_link_delays_detection_by_its_latency_and_raises_no_alarm(
        tmp_path, latency_ms: float) -> None:
    """Every attacked agent flagged, the delay the zero-latency one plus the latency (to a
    tick and the controller's half-tick phase), no false alarm, no agent degraded, no
    timing alarm: the late measurements are put back at their ticks (note 16)."""
    ideal = simulate(load_for_run(str(scenario_path("paper_case_a")), HZ), None,
                     attacks=True, twin=False).summary
    sc = _with_latency(tmp_path, latency_ms)
    assert has_links(sc)
    got = simulate(sc, None, attacks=True, twin=False).summary
    for a0, a in zip(ideal["agents"], got["agents"], strict=True):
        assert a["false_alarms"] == 0, a["id"]
        if not a0["attacked"]:
            continue
        assert a["detection_delay_s"] is not None, a["id"]
        extra = a["detection_delay_s"] - a0["detection_delay_s"]
        assert latency_ms / 1e3 - 1 / HZ <= extra <= latency_ms / 1e3 + 2 / HZ, (a["id"], extra)
    for name, h in got["detector_health"].items():
        assert h["degraded_s"] == 0.0 and not h["timing_alarm"], (name, h)
