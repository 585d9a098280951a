"""[network.links.*] and kind = "jam" in the scenario file: validation, the actuator link's
older spelling, and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.scenario.errors import ScenarioError
from hil.scenario.load import build, parse_text

BASE = (Path(__file__).resolve().parents[2] / "scenarios" / "paper_case_a.toml").read_text()
HEAD = BASE[: BASE.index("[[attacks]]")]


def _cfg(extra: str, head: str = HEAD):
    return parse_text(head + "\n" + extra + "\n", "x.toml")


def test_links_and_older_actuator_keys() -> None:
    cfg = _cfg('[network.links.sensor]\nlatency_ms = 5\njitter = {dist = "pareto", '
               'scale_ms = 1, shape = 3}\nburst = {p = 0.1, r = 0.4}\n')
    assert cfg.network.links.sensor.jitter.shape == 3
    old = _cfg("", HEAD.replace("latency_ms = 0.0", "latency_ms = 4.0")
               .replace("jitter_ms = 0.0", "jitter_ms = 2.0"))
    act = old.network.actuator_link()
    assert (act.latency_ms, act.jitter.dist, act.jitter.high_ms) == (4.0, "uniform", 2.0)


@pytest.mark.parametrize("extra, where", [
    ("[network.links.sensor]\nloss = 1.0", "network.links.sensor.loss"),
    ('[network.links.sensor]\njitter = {dist = "normal"}', "std_ms: missing field"),
    ('[network.links.neighbour]\njitter = {dist = "pareto", scale_ms = 1, shape = 1}',
     "shape"),
    ("[network.links.sensor]\nqueue_bytes = 100", "queue_bytes needs a bandwidth"),
    ("[network.links.radio]\nlatency_ms = 1", "network.links.radio: unknown field"),
    ('[[attacks]]\nagent = 2\nkind = "jam"\nmode = "delay"\nstart_s = 1\nstop_s = 2',
     "delay_ms goes with"),
    ('[[attacks]]\nagent = 2\nkind = "jam"\nstart_s = 1', "a jam is a time window"),
    ('[[attacks]]\nagent = 2\nmode = "drop"', "go with kind"),
])
def test_one_line_errors(extra: str, where: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        _cfg(extra)
    assert where in str(exc.value) and "\n" not in str(exc.value)


def test_both_spellings_of_the_actuator_link_refused() -> None:
    head = HEAD.replace("latency_ms = 0.0", "latency_ms = 3.0")
    with pytest.raises(ScenarioError, match="not both"):
        _cfg("[network.links.actuator]\nlatency_ms = 2", head)


def test_jam_attacks_become_windows_not_injections() -> None:
    text = HEAD + '\n[[attacks]]\nagent = 2\nkind = "jam"\nmode = "replay"\nstart_s = 3\n' \
        "duration_s = 1.5\n"
    sc = build(parse_text(text, "x.toml"), "x.toml", text)
    assert sc.attacks == [] and [(w.agent, w.mode, w.start_s, w.stop_s) for w in sc.jams] \
        == [(2, "replay", 3.0, 4.5)]
