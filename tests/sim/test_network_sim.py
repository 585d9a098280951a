"""The simulator with links (hil.sim.network): the ideal simulator's twin when the links
change nothing, and a deterministic reference of detection through a delayed sensor link."""

from __future__ import annotations

import json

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


def test_jitter_and_burst_loss_are_recovered_without_a_false_alarm(tmp_path) -> None:
    """20 ms of latency, 10 ms of uniform jitter (it reorders at 100 Hz) and 5% Gilbert-
    Elliott loss on every sensor link: holes are asked for again and put back, so every
    attacked agent is flagged and none falsely."""
    path = tmp_path / "lossy.toml"
    path.write_text(scenario_path("paper_case_a").read_text() + (
        "\n[network.links.sensor]\nlatency_ms = 20.0\n"
        'jitter = { dist = "uniform", high_ms = 10.0 }\n'
        "burst = { p = 0.02, r = 0.3, loss_bad = 0.8 }\n"))
    sc = load_for_run(str(path), HZ)
    sim = NetworkedSimulation(sc)
    from hil.report.summary import build_summary
    from hil.sim.record import to_series

    tr = sim.run()
    s = build_summary(sc, to_series(tr, sc), "sim", sc.duration, sc.attacks)
    assert all(a["false_alarms"] == 0 for a in s["agents"])
    assert all(a["detection_delay_s"] is not None for a in s["agents"] if a["attacked"])
    lost = sum(loop.lost for loop in sim.loops)
    asked = sum(loop.recovered + loop.late_meas for loop in sim.loops)
    dropped = sum(link.model.dropped["burst"] for link in sim.sensor if link.model)
    print(f"burst drops {dropped}, lost for good {lost}, late or recovered {asked}")
    assert dropped > 20 and lost < dropped / 4


def test_the_latency_sweep_writes_one_row_per_latency_and_refuses_a_bad_list(tmp_path) -> None:
    from click.testing import CliRunner

    from hil.cli.main import cli

    out = tmp_path / "sweep"
    args = ["sim", str(scenario_path("paper_case_a")), "-o", str(out), "--tick-hz", "100",
            "--duration", "3", "--seeds", "0", "--jobs", "1"]
    r = CliRunner().invoke(cli, [*args, "--sensor-latency-ms", "0,20"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "latency.json").read_text())
    assert [row["latency_ms"] for row in doc["rows"]] == [0.0, 20.0]
    assert all(row["flagged"] == row["windows"] > 0 and row["false_alarms"] == 0
               for row in doc["rows"]), doc["rows"]
    assert "| 20 |" in (out / "latency.md").read_text()
    bad = CliRunner().invoke(cli, [*args, "--sensor-latency-ms", "5,x"])
    assert bad.exit_code == 2 and "--sensor-latency-ms" in bad.output
    alone = CliRunner().invoke(cli, [*args[:-4], "--sensor-latency-ms", "5"])
    assert alone.exit_code == 2 and "needs --seeds" in alone.output
