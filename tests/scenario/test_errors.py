"""A bad scenario file gets one line naming the file, the field and the reason."""

import subprocess
import sys

import pytest

from hil.scenario import ScenarioError, load_scenario
from tests.conftest import scenario_path

BASE = scenario_path("paper_case_c").read_text()


def bad(tmp_path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert msg.startswith(str(p)) and "\n" not in msg
    return msg


def test_missing_field(tmp_path):
    assert "graph: missing field" in bad(tmp_path, BASE.replace("[graph]", "[graphx]"))


def test_unknown_field(tmp_path):
    assert "control.Kp: unknown field" in bad(tmp_path, BASE.replace("K = 1.0", "Kp = 1.0"))


def test_wrong_matrix_shape(tmp_path):
    text = BASE.replace("\nB = [[0], [1]]", "\nB = [[0], [1], [2]]", 1)
    assert "agents[1]: B must have 2 rows" in bad(tmp_path, text)


def test_nan_entry(tmp_path):
    assert "agents[1].A: row 1 has a non-finite entry" in bad(
        tmp_path, BASE.replace("\nA = [[0, 1], [-1, 0]]", "\nA = [[0, nan], [-1, 0]]", 1))


def test_graph_not_strongly_connected(tmp_path):
    text = BASE.replace("[-1, 1, 0, 0, 0]", "[0, 0, 0, 0, 0]")
    assert "graph: is not strongly connected" in bad(tmp_path, text)


def test_negative_rate(tmp_path):
    assert "tick_hz: Input should be greater than 0" in bad(
        tmp_path, BASE.replace("tick_hz = 1000.0", "tick_hz = -5.0"))


def test_attack_on_missing_agent(tmp_path):
    assert "attacks[1].agent: is 9, only 5 agents" in bad(
        tmp_path, BASE.replace("agent = 1\n", "agent = 9\n", 1))


def test_not_toml_and_missing_file(tmp_path):
    assert "not valid TOML" in bad(tmp_path, "name = [")
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")


def test_cli_prints_one_line_and_exits_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(BASE.replace("tick_hz = 1000.0", "tick_hz = -5.0"))
    r = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "tick_hz" in r.stderr and "Traceback" not in r.stderr
