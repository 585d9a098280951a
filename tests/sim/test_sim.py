"""The simulator is deterministic, and its recording holds exactly what it produced."""

import hashlib
import json
import subprocess
import sys

import numpy as np

from hil.recording import read_recording
from hil.scenario import load_scenario
from hil.sim.engine import Simulation
from hil.sim.record import to_series, write_mcap
from tests.conftest import scenario_path


def _sim_cli(out, *extra):
    r = subprocess.run([sys.executable, "-m", "hil.cli.main", "sim",
                        str(scenario_path("paper_case_a")), "-o", str(out), "--duration", "3",
                        "--no-twin", *extra], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


def test_same_inputs_same_bytes(tmp_path):
    """Same scenario, seed and epoch: the same file. The epoch defaults to the time of the
    run (a viewer shows real dates), so reproducing a file byte for byte pins it."""
    epoch = "1765591200000000000"
    _sim_cli(tmp_path / "a", "--epoch-ns", epoch)
    r = _sim_cli(tmp_path / "b", "--epoch-ns", epoch)
    digest = [hashlib.sha256((tmp_path / d / "run.mcap").read_bytes()).hexdigest() for d in "ab"]
    assert digest[0] == digest[1]
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["mode"] == "sim" and s["seed"] == 1 and s["duration_s"] == 3.0
    assert {"id", "attacked", "attack_onset_s", "detected_at_s", "detection_delay_s",
            "false_alarms", "events", "min_inter_event_s", "miet_bound_s",
            "max_estimation_error"} <= set(s["agents"][0])
    assert "agent" in r.stdout and "claims" in r.stdout
    _sim_cli(tmp_path / "c", "--seed", "2")
    assert (tmp_path / "c" / "run.mcap").read_bytes() != (tmp_path / "a" / "run.mcap").read_bytes()


def test_another_tick_is_the_scenario_a_networked_run_would_use(tmp_path):
    """hil sim --tick-hz simulates exactly the effective scenario of hil run --tick-hz
    (the recording stores it, so a report against a networked run compares like with
    like), with the seed override kept."""
    from hil.scenario.tick import load_for_run

    _sim_cli(tmp_path / "t", "--tick-hz", "200", "--seed", "3")
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert s["tick_hz"] == 200.0 and s["seed"] == 3
    rec = read_recording(tmp_path / "t" / "run.mcap")
    expected = load_for_run(str(scenario_path("paper_case_a")), 200.0, 3)
    assert rec.metadata["scenario"]["toml"] == expected.text
    assert np.allclose(np.diff(rec.series["agent/1/y"].t_sim[:3]), 1 / 200.0)


def test_recording_holds_what_was_simulated(tmp_path):
    sc = load_scenario(scenario_path("paper_case_a"))
    tr = Simulation(sc).run(1.0)
    path = tmp_path / "run.mcap"
    epoch = 1_765_591_200_000_000_000  # 2025-12-13: a real date in a viewer, not 1970
    n = write_mcap(str(path), tr, sc, {"mode": "sim"}, epoch)
    rec = read_recording(path)
    assert not rec.truncated and rec.messages == n and rec.undecodable == 0
    assert rec.attachments["scenario.toml"].decode() == sc.text
    assert rec.metadata["run"]["mode"] == "sim"
    assert int(rec.metadata["run"]["t0_ns"]) == epoch
    y = rec.series["agent/1/y"]
    assert np.array_equal(y.log_time, epoch + np.round(y.t_sim * 1e9).astype(np.int64))
    mem = to_series(tr, sc, epoch)
    assert set(mem) == set(rec.series)
    for topic, s in mem.items():
        r = rec.series[topic]
        assert np.array_equal(r.values, s.values), topic
        assert np.array_equal(r.seq, s.seq) and np.array_equal(r.publish_time, s.publish_time)
    assert len(rec.series["agent/1/y"]) == 1000
    assert len(rec.series["agent/1/meas"]) == int(tr.event[:, 0].sum())


def test_vectorised_bank_equals_one_agent_at_a_time():
    """The simulator (all agents at once) and a node (N = 1) compute the same numbers."""
    from hil.core.controller import consensus_input
    from hil.scenario import assemble

    sc = load_scenario(scenario_path("paper_case_a"))
    tr = Simulation(sc).run(0.3)
    i = 2
    plant = assemble.plants(sc, [i])
    trig = assemble.triggers(sc, [i])
    bank = assemble.controllers(sc, [i])
    m = sc.models[i].m
    held = np.zeros((1, sc.p))  # the networked plant applies the previous tick's command
    for k in range(len(tr.t)):
        assert np.array_equal(plant.x[0, :m], tr.x[k, i, :m])
        y = plant.output()
        trig.step(y)
        un = consensus_input(sc.cfg.control.K, sc.graph.laplacian[i:i + 1], tr.yhat[k])
        step = bank.step(trig.ybar, un)
        assert step.u[0, 0] == tr.u[k, i, 0]  # bit for bit: the same kernels
        plant.step(held)
        held = step.u + tr.ua[k, i]


def test_compiled_loop_equals_the_stepwise_loop():
    sc = load_scenario(scenario_path("paper_case_a"))
    fast = Simulation(sc, attacks=False).run(0.5)
    slow_sim = Simulation(sc, attacks=False)
    slow_sim.stepwise = True
    slow = slow_sim.run(0.5)
    for name in ("y", "x", "u", "uahat", "statistic", "event", "alarm", "armed"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
