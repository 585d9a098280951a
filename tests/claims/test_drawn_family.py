"""The mitigation claims on drawn scenarios (hil.scenario.drawn): a short sweep of scenarios
nobody tuned for. The full one (20 scenarios x 10 seeds at 1 kHz and 200 Hz) is
``hil bench drawn``; this one runs 3 scenarios x 3 seeds at 1 kHz, in the claims' time
budget.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from hil.bench.drawn import sweep_one
from hil.scenario.drawn import draw
from hil.scenario.load import build, parse_text

SCENARIOS = (0, 1, 2)
SEEDS = [0, 1, 2]


@cache
def row(seed: int, tmp: str) -> dict:
    return sweep_one(seed, SEEDS, 1000.0, Path(tmp))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("drawn"))


def test_the_family_is_the_one_the_assumptions_hold_for():
    """Strictly passive agents with identity storage (A + A' < 0, B = C'), 2-4 states, 1-2
    inputs, on strongly connected digraphs, balanced for even seeds; each scenario is the
    same text for the same seed."""
    import numpy as np

    for s in range(8):
        text = draw(s)
        assert text == draw(s)
        sc = build(parse_text(text, f"drawn_{s}"), f"drawn_{s}", text)
        assert sc.graph.strongly_connected()
        assert sc.graph.balanced() == (s % 2 == 0)
        for m in sc.models:
            assert 2 <= m.m <= 4 and m.p in (1, 2)
            assert np.allclose(m.B, m.C.T)
            assert np.linalg.eigvalsh(m.A + m.A.T).max() < 0


@pytest.mark.parametrize("seed", SCENARIOS)
def test_drawn_scenarios_are_flagged_without_false_alarms_and_defended(seed, workdir):
    r = row(seed, workdir)
    assert r["false_alarms"] == 0, r
    assert r["missed_after_arming"] == 0, r
    assert r["flagged"] == r["windows"] - r["covered"], r
    assert r["defense_available"] == r["attacked"], r  # the ESO exists for every agent
    assert r["bounded"], r
    assert r["never_returned"] == 0, r


@pytest.mark.parametrize("seed", SCENARIOS)
def test_ramps_of_the_resolution_slope_are_flagged_within_1_s(seed, workdir):
    """Target: a ramp of slope at least min_attack per second is flagged within 1 s of its
    onset (the drift test, hil.core.drift; the passivity test alone took up to 4 s)."""
    r = row(seed, workdir)
    assert all(d <= 1.0 for d in r["ramp_delays_s"]), r
