"""Shared fixtures: the shipped scenarios and cached simulator runs (each costs ~1-3 s)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from hil.scenario import load_scenario
from hil.sim.run import SimResult, simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def scenario_path(name: str) -> Path:
    return SCENARIOS / f"{name}.toml"


@cache
def sim_summary(name: str, seed: int | None = None, attacks: bool = True,
                defense: bool = True, duration: float | None = None) -> dict:
    """summary.json of a simulation (no MCAP written), cached for the session."""
    sc = load_scenario(scenario_path(name), seed)
    res: SimResult = simulate(sc, None, duration, attacks=attacks, defense=defense,
                              twin=defense and attacks)
    return res.summary


@pytest.fixture(scope="session")
def sc():
    """The paper's case A as a run loads it (hil.scenario.tick.load_for_run)."""
    from hil.scenario.tick import load_for_run

    return load_for_run(str(scenario_path("paper_case_a")))


@pytest.fixture
def summary_of():
    return sim_summary


def agent(summary: dict, i: int) -> dict:
    return next(a for a in summary["agents"] if a["id"] == i)


def claim(summary: dict, cid: str) -> dict:
    return next(c for c in summary["claims"] if c["id"] == cid)
