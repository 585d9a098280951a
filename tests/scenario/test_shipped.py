"""Shipped scenarios by name (hil/shipped: the repository's scenarios/ as package data)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli.scenarios import scenarios
from hil.scenario import ScenarioError, load_scenario, shipped
from tests.conftest import ROOT


def test_every_file_of_scenarios_ships_and_loads_by_name() -> None:
    files = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert shipped.names() == files and "paper_case_a" in files
    sc = load_scenario("paper_case_a")
    assert sc.name == "paper_case_a"
    assert Path(sc.path).read_text() == (ROOT / "scenarios" / "paper_case_a.toml").read_text()
    assert load_scenario("paper_case_a.toml").name == "paper_case_a"


def test_a_path_wins_over_a_name_and_an_unknown_name_lists_the_shipped(tmp_path, monkeypatch
                                                                        ) -> None:
    monkeypatch.chdir(tmp_path)
    own = (ROOT / "scenarios" / "paper_case_c.toml").read_text().replace(
        'name = "paper_case_c"', 'name = "mine"')
    Path("paper_case_a").write_text(own)  # a file named like a shipped scenario
    assert load_scenario("paper_case_a").name == "mine"
    with pytest.raises(ScenarioError) as e:
        load_scenario("paper_case_z")
    msg = str(e.value)
    assert "no such file" in msg and "paper_case_a" in msg and "\n" not in msg


def test_hil_scenarios_lists_them_with_a_summary() -> None:
    res = CliRunner().invoke(scenarios, ["--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert [r["name"] for r in rows] == shipped.names()
    a = next(r for r in rows if r["name"] == "paper_case_a")
    assert a["summary"].startswith("Section Sim, case A")
