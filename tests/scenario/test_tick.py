"""The tick override (--tick-hz) of a scenario."""

from __future__ import annotations

import pytest

from hil.nodes.protocol import scenario_digest
from hil.scenario.errors import ScenarioError
from hil.scenario.tick import load_for_run, with_tick_hz
from tests.e2e.conftest import SCENARIO


def test_tick_override_rewrites_the_effective_scenario(sc) -> None:
    fast = load_for_run(SCENARIO, 500.0)
    assert fast.cfg.tick_hz == 500.0 and fast.dt == 0.002
    assert "tick_hz = 500.0" in fast.text and scenario_digest(fast.text) != scenario_digest(
        sc.text)
    assert with_tick_hz('name = "a"\n[x]\ntick_hz = 3\n', 7.0).startswith("tick_hz = 7.0\n")
    assert load_for_run(SCENARIO, sc.cfg.tick_hz) is not None
    # An edit the line rule would get wrong is refused, naming the file, never misread.
    with pytest.raises(ScenarioError, match=r"odd\.toml.*cannot set --tick-hz"):
        with_tick_hz('tick_hz = """\n5"""\nname = "a"\n', 7.0, "odd.toml")
