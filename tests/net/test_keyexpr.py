"""Key expressions: builders, the parser and run-id validation."""

from __future__ import annotations

import pytest

from hil.net import keyexpr as kx


@pytest.mark.parametrize(("parts", "expected"), [
    (("agent", 3, "meas"), "hil/r1/agent/3/meas"),
    (("truth", 2, "ua"), "hil/r1/truth/2/ua"),
    (("node", "plant-1", "alive"), "hil/r1/node/plant-1/alive"),
    (("attacker", "cmd"), "hil/r1/attacker/cmd"),
    (("control", "start"), "hil/r1/control/start"),
])
def test_key_builds_and_parse_inverts(parts: tuple, expected: str) -> None:
    k = kx.key("r1", *parts)
    assert k == expected
    p = kx.parse(k)
    assert p.run_id == "r1" and p.topic == parts[0]
    assert kx.topic(k) == expected.removeprefix("hil/r1/")


def test_parse_fields() -> None:
    assert kx.parse("hil/run_A-2/agent/12/status") == ("run_A-2", "agent", 12, "status", None)
    assert kx.parse("hil/r/node/ctrl-3/health") == ("r", "node", None, "health", "ctrl-3")
    assert kx.parse("hil/r/attacker/cmd") == ("r", "attacker", None, "cmd", None)


def test_convenience_builders_agree_with_key() -> None:
    assert kx.agent_key("r", 1, "y") == kx.key("r", "agent", 1, "y")
    assert kx.truth_key("r", 1, "x") == "hil/r/truth/1/x"
    assert kx.node_key("r", "rec", "health") == "hil/r/node/rec/health"
    assert kx.attacker_cmd("r") == "hil/r/attacker/cmd"
    assert kx.control_start("r") == "hil/r/control/start"
    assert kx.run_pattern("r") == "hil/r/**"
    assert kx.agents_pattern("r", "yhat") == "hil/r/agent/*/yhat"
    assert kx.nodes_pattern("r") == "hil/r/node/*/alive"


@pytest.mark.parametrize("run_id", ["", "a/b", "r*", "r$", "x" * 65, "héllo", "a b", "**"])
def test_bad_run_ids_are_refused_clearly(run_id: str) -> None:
    with pytest.raises(ValueError, match="invalid run id"):
        kx.key(run_id, "agent", 1, "y")


@pytest.mark.parametrize("parts", [
    ("agent", 0, "y"), ("agent", -1, "y"), ("agent", True, "y"), ("agent", 70000, "y"),
    ("agent", 1, "x"), ("truth", 1, "y"), ("agent", 1), ("node", "a/b", "alive"),
    ("node", "n", "y"), ("attacker", "x"), ("control",), ("plants", 1, "y"),
])
def test_bad_shapes_are_refused(parts: tuple) -> None:
    with pytest.raises(ValueError):
        kx.key("r", *parts)


@pytest.mark.parametrize("k", [
    "hil/r", "other/r/agent/1/y", "hil/r/agent/01/y", "hil/r/agent/one/y", "hil/r/agent/1/y/z",
    "hil/r/agent/*/y", "hil/r/**", "hil/bad*/agent/1/y",
])
def test_parse_refuses_non_keys(k: str) -> None:
    with pytest.raises(ValueError):
        kx.parse(k)


def test_topic_keeps_unknown_keys_of_a_run() -> None:
    assert kx.topic("hil/r/custom/thing") == "custom/thing"
    with pytest.raises(ValueError):
        kx.topic("elsewhere/r/x")


def test_channel_topics_are_keys_without_the_run() -> None:
    """A recording's channel topic is built and parsed here like a key, and is exactly the
    key without ``hil/<run-id>/``."""
    assert kx.agent_channel(3, "meas") == "agent/3/meas" == kx.topic(kx.agent_key("r", 3, "meas"))
    assert kx.truth_channel(2, "ua") == "truth/2/ua" and kx.node_channel("plant-1") == \
        "node/plant-1/health"
    p = kx.parse_channel("agent/12/status")
    assert (p.topic, p.agent, p.leaf, p.node) == ("agent", 12, "status", None)
    assert kx.parse_channel("node/gateway-2/health").node == "gateway-2"
    for bad in ("agent/0/y", "agent/1/nope", "agent/1", "other/1/y", "agent/01/y"):
        with pytest.raises(ValueError, match="channel"):
            kx.parse_channel(bad)
    with pytest.raises(ValueError):
        kx.agent_channel(1, "bogus")


@pytest.mark.parametrize("k", ["hil/r1/agent/3/meas", "hil/r1/truth/2/x", "hil/r1/agent/1/status",
                               "hil/r1/node/controller-4/health"])
def test_run_key_inverts_the_recorders_topic(k: str) -> None:
    """What the recorder does to a key (``topic``), ``run_key`` undoes, in any run."""
    assert kx.run_key("r1", kx.topic(k)) == k
    assert kx.run_key("other", kx.topic(k)) == k.replace("hil/r1/", "hil/other/")


@pytest.mark.parametrize(("run_id", "topic"), [
    ("r1", "agent/*/meas"), ("r1", "**"), ("r1", "agent/1/nope"), ("r1", "custom/thing"),
    ("bad*", "agent/1/y"), ("a/b", "agent/1/y")])
def test_run_key_refuses_what_is_not_one_key_of_one_run(run_id: str, topic: str) -> None:
    with pytest.raises(ValueError):
        kx.run_key(run_id, topic)
