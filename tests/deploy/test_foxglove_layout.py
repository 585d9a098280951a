"""The shipped Foxglove layout: what ``hil layout`` makes for case A, and every message path
in it a channel and a field of a case A recording (decoded by an independent reader,
mcap-ros2-support, not by hil's own codec)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.deploy.foxglove import agents_of, layout_text, message_paths
from hil.scenario import load_scenario
from hil.sim.engine import Simulation
from hil.sim.record import write_mcap
from tests.conftest import scenario_path

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "docs" / "foxglove" / "hil-layout.json"
#: ``topic.field`` or ``topic.field[index]`` (the only paths the layout writes).
PATH = re.compile(r"^(?P<topic>[a-z]+/[0-9]+/[a-z]+)\.(?P<field>[a-z_]+)(\[(?P<k>[0-9]+)\])?$")


@pytest.fixture(scope="module")
def case_a():
    return load_scenario(scenario_path("paper_case_a"))


@pytest.fixture(scope="module")
def recorded(case_a, tmp_path_factory) -> dict[str, object]:
    """topic -> the first message of each channel of a short case A recording, decoded."""
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    write_mcap(str(path), Simulation(case_a).run(0.2), case_a, {"mode": "sim"}, 0)
    first: dict[str, object] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            first.setdefault(channel.topic, decoded)
    return first


def test_the_shipped_layout_is_the_generated_one(case_a) -> None:
    assert SHIPPED.read_text() == layout_text(agents_of(case_a)), (
        "regenerate it: hil layout paper_case_a -o docs/foxglove/hil-layout.json")


def test_every_path_is_a_channel_and_a_field_of_the_recording(recorded) -> None:
    paths = message_paths(json.loads(SHIPPED.read_text()))
    assert len(paths) > 5 * 6
    for path in paths:
        m = PATH.match(path)
        assert m, f"{path}: not topic.field[index]"
        assert m["topic"] in recorded, f"{path}: no channel {m['topic']} in the recording"
        value = getattr(recorded[m["topic"]], m["field"])  # AttributeError names the field
        if m["k"] is not None:
            assert int(m["k"]) < len(value), f"{path}: the field has {len(value)} values"
        else:
            assert isinstance(value, float), f"{path}: not a scalar field"


def test_the_layout_covers_every_agent_and_panel(case_a) -> None:
    doc = json.loads(SHIPPED.read_text())
    tabs = doc["configById"][doc["layout"]]["tabs"]
    assert [t["title"] for t in tabs] == ["all agents"] + [f"agent {i}" for i in range(1, 6)]
    for tab in tabs:  # every panel the tree places has its settings, and vice versa
        assert all(p in doc["configById"] for p in _leaves(tab["layout"]))
    placed = {p for t in tabs for p in _leaves(t["layout"])} | {doc["layout"]}
    assert placed == set(doc["configById"])
    paths = set(message_paths(doc))
    for i in range(1, 6):  # agent 4 hears agents 3 and 5 (row 4 of the Laplacian)
        assert {f"agent/{i}/y.y[0]", f"truth/{i}/ua.ua[0]", f"agent/{i}/status.uahat[0]",
                f"agent/{i}/meas.ybar[0]", f"agent/{i}/status.mode"} <= paths
    assert {"agent/3/yhat.yhat[0]", "agent/5/yhat.yhat[0]"} <= {
        p["value"] for p in doc["configById"]["Plot!a4-output"]["paths"]}


def _leaves(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict)
    return _leaves(node["first"]) + _leaves(node["second"])
