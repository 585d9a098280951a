"""The exact model of the sampled loop (hil.core.loop) is what the simulator runs.

Each agent's loop is written there as a plain linear recursion, independently of the core's
compiled kernels; fed with what the simulator recorded of the agent's surroundings (the
neighbours' share of u^n, the events, the mode, the injection), it must reproduce the
simulator's trajectory to round-off, in normal and in defense mode, at 1 kHz and at 200 Hz.
The design and every radius ``hil check`` prints are computed on this same model.
"""

import numpy as np
import pytest

from hil.core.loop import simulate_agent
from hil.scenario.tick import load_for_run
from hil.sim.engine import Simulation
from tests.conftest import scenario_path


@pytest.mark.parametrize("tick_hz", [1000.0, 200.0])
def test_exact_model_reproduces_the_simulator_to_round_off(tick_hz):
    sc = load_for_run(str(scenario_path("paper_case_a")), tick_hz, 1)
    tr = Simulation(sc).run(3.5)
    assert tr is not None
    K, L = sc.cfg.control.K, sc.graph.laplacian
    defended = 0
    for i in range(sc.n):
        d = sc.designs[i]
        others = L[i].copy()
        others[i] = 0.0
        u_ext = -K * np.einsum("j,kjp->kp", others, tr.yhat)
        mode_before = np.concatenate([[0], tr.mode[:-1, i]]) > 0
        defended += int(mode_before.any())
        model = simulate_agent(d.loop, sc.models[i], sc.x0[i], u_ext, tr.ua[:, i],
                               tr.event[:, i], mode_before, K * L[i, i],
                               d.eso.L if d.estimator == "eso" else None)
        for key in ("y", "yhat", "u", "uahat"):
            got, want = model[key], getattr(tr, key)[:, i]
            scale = max(1.0, float(np.abs(want).max()))
            assert np.abs(got - want).max() <= 1e-9 * scale, (i + 1, key)
    assert defended >= 3  # the attacked agents went through defense mode


def test_the_loop_the_checks_pass_stays_bounded_and_one_they_fail_diverges():
    """An ESO gain whose exact error loop has radius > 1 makes the simulator's defense
    diverge, the design's does not (the check's verdict is the simulator's)."""
    from hil.core.eso import augmented
    from hil.core.loop import radius

    sc = load_for_run(str(scenario_path("paper_case_a")), 200.0, 1)
    good = Simulation(sc).run(5.0)
    assert good is not None and np.isfinite(good.y).all() and np.abs(good.y).max() < 50
    d = sc.designs[4]
    assert d.estimator == "eso" and d.estimation_radius < 1
    assert (good.mode[:, 4] > 0).any()  # agent 5 is attacked and defends
    bad = Simulation(sc)
    est = bad.bank.estimator
    est.La[4] *= 8.0  # a gain the exact model calls unstable
    Aa, _, Ca = augmented(d.loop.Ad, d.loop.Bd, d.loop.C)
    m = d.loop.m
    idx = np.r_[np.arange(m), est.M + np.arange(sc.p)]
    assert radius(Aa - est.La[4][idx] @ Ca) > 1
    tr = bad.run(5.0)
    assert tr is not None
    assert not np.isfinite(tr.y).all() or np.abs(tr.y[:, 4]).max() > 1e3
