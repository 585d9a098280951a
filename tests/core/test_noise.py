"""Sensor noise and quantisation (hil.core.noise) and their place in the design."""

from __future__ import annotations

import numpy as np
import pytest

from hil.core.noise import BLOCK, SensorNoise, SensorReader, noise_rows, quantise


@pytest.mark.parametrize("kind", ["uniform", "gaussian"])
def test_noise_stays_within_its_bound_and_is_centred(kind):
    nz = SensorNoise(kind, 0.3)
    w = noise_rows([nz], 7, 0, 20_000, 2)[:, 0]
    assert np.abs(w).max() <= 0.3
    assert abs(w.mean()) < 0.01
    assert w.std() > (0.3 / np.sqrt(3) * 0.9 if kind == "uniform" else 0.3 / 3 * 0.8)


def test_the_node_reads_what_the_simulator_draws_across_blocks_and_skips():
    """One value per (seed, agent, tick), whatever order or gaps the ticks come in (a plant
    restarted mid-run, a tick skipped)."""
    nz = SensorNoise("gaussian", 0.2, quantum=0.05)
    rows = noise_rows([SensorNoise(), nz], 3, BLOCK - 5, 3 * BLOCK + 7, 2)
    reader = SensorReader(nz, 3, 1, 2)
    y = np.array([1.234, -0.5])
    for k in (BLOCK - 5, BLOCK - 1, BLOCK, 2 * BLOCK + 3, BLOCK + 1, 3 * BLOCK + 6):
        got = reader.read(k, y)
        assert np.array_equal(got, quantise(y + rows[k - (BLOCK - 5), 1], 0.05))
    assert not rows[:, 0].any()  # an exact sensor draws nothing
    other = noise_rows([nz, nz], 4, 0, 10, 2)
    assert not np.array_equal(other[:, 0], other[:, 1])  # agents have their own streams


def test_quantisation_error_is_at_most_half_a_step():
    y = np.linspace(-3, 3, 10_001)
    assert np.abs(quantise(y, 0.1) - y).max() <= 0.05 + 1e-12
    assert np.allclose(quantise(y, 0.1) / 0.1, np.round(quantise(y, 0.1) / 0.1))


def test_the_measurement_bound_is_the_worst_reading_error():
    nz = SensorNoise("uniform", 0.2, quantum=0.1)
    assert nz.measurement_bound(2) == pytest.approx(np.sqrt(2) * 0.25)
    assert SensorNoise(quantum=0.1).measurement_bound(1) == pytest.approx(0.05)
    assert SensorNoise().exact and SensorNoise().measurement_bound(3) == 0.0


def _design(sc, i: int, sensor: SensorNoise):
    from hil.core.design import design_agent

    d = sc.designs[i]
    return design_agent(sc.models[i], d.gains, d.storage, d.trigger, d.resolution, d.r0,
                        sc.cfg.control.K * sc.graph.laplacian[i, i], d.estimator,
                        sensor=sensor)


def test_noise_enters_every_bound_where_the_event_error_does(sc):
    """(e_max + w)(1 + l1) is the innovation's noise bound; e_max keeps the resolution
    while it can and is floored where noise alone would fire the trigger; the detectable
    step is min_attack while the floor does not bind, larger once it does."""
    exact = _design(sc, 0, SensorNoise())
    assert exact.detectable == pytest.approx(exact.resolution.min_attack)
    small = _design(sc, 0, SensorNoise("uniform", exact.e_max / 20))
    w = small.measurement_bound
    assert small.noise_bound == pytest.approx((small.e_max + w) * (1 + small.l1))
    assert small.e_max + w == pytest.approx(exact.e_max)  # the resolution kept
    assert small.detectable == pytest.approx(exact.resolution.min_attack)
    big = _design(sc, 0, SensorNoise("uniform", exact.e_max * 2))
    assert big.e_max == pytest.approx(big.e_floor) and big.e_floor > exact.e_max
    assert big.detectable == pytest.approx(
        2 * (big.e_max + big.measurement_bound) * (1 + big.l1) / big.footprint)
    assert big.detectable > big.resolution.min_attack
    # the trigger's firing level is above any two readings' difference of a constant y
    assert big.e_threshold >= 2 * big.measurement_bound * (1 - 1e-9)
    assert big.drift.noise > exact.drift.noise


def test_check_says_which_attacks_stay_detectable_at_the_noise(sc):
    from hil.core.checks import agent_findings

    d = _design(sc, 0, SensorNoise("uniform", sc.designs[0].e_max * 2))
    noise = [f for f in agent_findings(0, sc.models[0], d) if f.check == "noise"]
    assert len(noise) == 1 and noise[0].level == "warn"
    assert f"{d.detectable:.3g}" in noise[0].message and "not guaranteed" in noise[0].message


NOISY = '\n[sensor]\nnoise = "gaussian"\nbound = 0.02\nquantum = 0.005\n'


@pytest.fixture(scope="module")
def noisy_case_a():
    from hil.scenario.load import build, parse_text
    from tests.conftest import scenario_path

    text = scenario_path("paper_case_a").read_text() + NOISY
    return build(parse_text(text, "noisy_a"), "noisy_a", text)


def test_every_simulator_path_reads_the_plant_nodes_sensor(noisy_case_a):
    """The compiled loop, the stepwise loop and the networked simulator record as y the
    reading Q(C x + w) that the plant node's SensorReader gives for the same tick."""
    from hil.sim.engine import Simulation
    from hil.sim.network import NetworkedSimulation

    sc = noisy_case_a
    fast = Simulation(sc, attacks=False).run(0.4)
    slow_sim = Simulation(sc, attacks=False)
    slow_sim.stepwise = True
    slow = slow_sim.run(0.4)
    net = NetworkedSimulation(sc, attacks=False).run(0.4)
    readers = [SensorReader(sc.sensor(i), sc.seed, i, sc.p) for i in range(sc.n)]
    for k in (0, 1, 57, 399):
        for i, r in enumerate(readers):
            m = sc.models[i]
            y = m.C @ fast.x[k, i, : m.m]
            assert np.array_equal(fast.y[k, i], r.read(k, y)), (k, i)
    for f in ("y", "x", "u", "statistic", "event"):
        assert np.array_equal(fast.y, slow.y) and np.array_equal(getattr(slow, f),
                                                                  getattr(net, f)), f
    for i, m in enumerate(sc.models):  # off the output by at most the measurement bound
        err = fast.y[:, i] - fast.x[:, i, : m.m] @ m.C.T
        assert 0 < np.abs(err).max() <= sc.sensor(i).measurement_bound(sc.p) + 1e-12
