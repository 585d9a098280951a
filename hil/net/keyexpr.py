"""Zenoh key expressions of a run: the one place that spells them.

Every key of a run lives under ``hil/<run-id>/`` so that one wildcard subscription
(``hil/<run-id>/**``) records a whole run and two runs on the same network never mix:

    agent/<i>/y        plant -> gateway, every tick          (codec Kind.Y)
    agent/<i>/meas     gateway -> controller, signed events  (Kind.MEAS, HMAC tag)
    agent/<i>/yhat     controller -> neighbours              (Kind.YHAT)
    agent/<i>/u        controller -> attacker (actuator hop) (Kind.U)
    agent/<i>/uc       attacker -> plant                     (Kind.UC)
    agent/<i>/status   controller status                     (Kind.STATUS)
    truth/<i>/x        plant ground truth                    (Kind.TRUTH_X)
    truth/<i>/ua       attacker ground truth                 (Kind.TRUTH_UA)
    attacker/cmd       queryable: live attack commands
    node/<name>/health periodic node health
    node/<name>/alive  liveliness token of a node process
    control/start      start message fixing t0

Agent ids are 1-based integers. Run ids and node names are ``[A-Za-z0-9_-]{1,64}``: no
``/`` and none of Zenoh's wildcard or verbatim characters, so a value can never widen a
subscription or escape its run.
"""

from __future__ import annotations

import re
from typing import NamedTuple

ROOT = "hil"
AGENT_LEAVES = ("y", "meas", "yhat", "u", "uc", "status", "jam", "nack")
TRUTH_LEAVES = ("x", "ua")
NODE_LEAVES = ("health", "alive")
#: Topics whose second level is fixed: topic -> its only leaf.
SINGLETONS = {"attacker": "cmd", "control": "start"}

_NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_AGENT_RE = re.compile(r"[1-9][0-9]{0,4}")
MAX_AGENT = 65535  # the codec's agent field is u16


class KeyParts(NamedTuple):
    """A parsed key. ``agent`` is set for agent/truth keys, ``node`` for node keys."""

    run_id: str
    topic: str
    agent: int | None
    leaf: str
    node: str | None = None


def check_run_id(run_id: str) -> str:
    """Return ``run_id`` if it is a valid run id, else raise a ValueError saying why."""
    return _check_name(run_id, "run id")


def check_node_name(name: str) -> str:
    """Return ``name`` if it is a valid node name, else raise a ValueError saying why."""
    return _check_name(name, "node name")


def _check_name(value: str, what: str) -> str:
    if not isinstance(value, str) or not _NAME_RE.fullmatch(value):
        raise ValueError(f"invalid {what} {value!r}: use 1-64 characters from A-Z a-z 0-9 _ -")
    return value


def check_agent(agent: object) -> int:
    """Return ``agent`` if it is a valid 1-based agent id (it must fit the codec's u16)."""
    if isinstance(agent, bool) or not isinstance(agent, int) or not 1 <= agent <= MAX_AGENT:
        raise ValueError(f"invalid agent id {agent!r}: expected an integer 1..{MAX_AGENT}")
    return agent


def key(run_id: str, topic: str, *rest: int | str) -> str:
    """Build and validate one key, e.g. ``key("r1", "agent", 3, "meas")``.

    Accepted shapes: ``agent, i, leaf``; ``truth, i, leaf``; ``node, name, leaf``;
    ``attacker, "cmd"``; ``control, "start"``.
    """
    parts = (topic, *(str(p) for p in rest))
    _check_shape(parts, given=(topic, *rest))
    return "/".join((ROOT, check_run_id(run_id), *parts))


def _check_shape(parts: tuple[str, ...], given: tuple[object, ...]) -> None:
    """Raise a ValueError unless ``parts`` (after the run id) is one of the documented keys."""
    topic = parts[0]
    if topic in SINGLETONS:
        if parts[1:] != (SINGLETONS[topic],):
            raise ValueError(f"{topic} key must be {topic}/{SINGLETONS[topic]}, got {given!r}")
        return
    leaves = {"agent": AGENT_LEAVES, "truth": TRUTH_LEAVES, "node": NODE_LEAVES}.get(topic)
    if leaves is None:
        raise ValueError(f"unknown topic {topic!r}: expected one of "
                         "agent, truth, node, attacker, control")
    if len(parts) != 3:
        raise ValueError(f"{topic} key needs an id and a leaf, got {given!r}")
    if topic == "node":
        check_node_name(parts[1])
    else:
        _parse_agent(given[1])
    if parts[2] not in leaves:
        raise ValueError(f"unknown {topic} leaf {parts[2]!r}: expected one of {', '.join(leaves)}")


def _parse_agent(value: object) -> int:
    """An agent id given as int or as its decimal key segment (no sign, no leading zero)."""
    if isinstance(value, str):
        if not _AGENT_RE.fullmatch(value):
            raise ValueError(f"invalid agent id {value!r} in key")
        return check_agent(int(value))
    return check_agent(value)


def agent_key(run_id: str, agent: int, leaf: str) -> str:
    """``hil/<run>/agent/<i>/<leaf>``."""
    return key(run_id, "agent", agent, leaf)


def truth_key(run_id: str, agent: int, leaf: str) -> str:
    """``hil/<run>/truth/<i>/<leaf>`` (read by the recorder only)."""
    return key(run_id, "truth", agent, leaf)


def node_key(run_id: str, name: str, leaf: str) -> str:
    """``hil/<run>/node/<name>/<leaf>``: health publications and liveliness tokens."""
    return key(run_id, "node", name, leaf)


def attacker_cmd(run_id: str) -> str:
    """The attacker's queryable, which the ``hil attack`` CLI queries."""
    return key(run_id, "attacker", "cmd")


def control_start(run_id: str) -> str:
    """The start message that fixes t0 for every node."""
    return key(run_id, "control", "start")


def run_pattern(run_id: str) -> str:
    """Every key of one run (the recorder's subscription)."""
    return f"{ROOT}/{check_run_id(run_id)}/**"


def agents_pattern(run_id: str, leaf: str, topic: str = "agent") -> str:
    """One leaf of every agent, e.g. ``hil/<run>/agent/*/yhat``."""
    key(run_id, topic, 1, leaf)  # validates topic and leaf
    return f"{ROOT}/{run_id}/{topic}/*/{leaf}"


def nodes_pattern(run_id: str, leaf: str = "alive") -> str:
    """One leaf of every node, e.g. the supervisor's liveliness subscription."""
    key(run_id, "node", "x", leaf)
    return f"{ROOT}/{run_id}/node/*/{leaf}"


def _split_run(k: str) -> tuple[str, list[str]]:
    """Split ``hil/<run>/rest...`` into the validated run id and the remaining segments."""
    segs = str(k).split("/")
    if len(segs) < 3 or segs[0] != ROOT:
        raise ValueError(f"key {k!r} is not under {ROOT}/<run-id>/")
    return check_run_id(segs[1]), segs[2:]


def parse(k: str) -> KeyParts:
    """Parse a concrete key of a run; any other key is a ValueError naming it."""
    run_id, segs = _split_run(k)
    return _parts(run_id, segs, f"key {k!r}")


def _parts(run_id: str, segs: list[str], shown: str) -> KeyParts:
    try:
        _check_shape(tuple(segs), given=tuple(segs))
    except ValueError as e:
        raise ValueError(f"{shown}: {e}") from None
    topic = segs[0]
    if topic in SINGLETONS:
        return KeyParts(run_id, topic, None, segs[1])
    if topic == "node":
        return KeyParts(run_id, topic, None, segs[2], node=segs[1])
    return KeyParts(run_id, topic, int(segs[1]), segs[2])


def channel(topic: str, ident: int | str, leaf: str) -> str:
    """A key without its ``hil/<run-id>/`` prefix, e.g. ``agent/3/meas``: the topic of its
    MCAP channel in a recording (``channel("agent", 3, "meas")``; validated as ``key``)."""
    parts = (topic, str(ident), leaf)
    _check_shape(parts, given=(topic, ident, leaf))
    return "/".join(parts)


def agent_channel(agent: int, leaf: str) -> str:
    """``agent/<i>/<leaf>``, a recording's channel topic."""
    return channel("agent", agent, leaf)


def truth_channel(agent: int, leaf: str) -> str:
    """``truth/<i>/<leaf>``, a recording's channel topic."""
    return channel("truth", agent, leaf)


def node_channel(name: str, leaf: str = "health") -> str:
    """``node/<name>/<leaf>``, a recording's channel topic."""
    return channel("node", name, leaf)


def every(topic: str, leaf: str) -> str:
    """One leaf of every agent or node, relative to the run: ``agent/*/yhat`` (the ACL's
    key expressions, which the router prefixes with ``hil/<run-id>/``)."""
    channel(topic, "x" if topic == "node" else 1, leaf)  # validates topic and leaf
    return f"{topic}/*/{leaf}"


def singleton(topic: str) -> str:
    """The one key of ``attacker`` or ``control``, relative to the run (``control/start``)."""
    if topic not in SINGLETONS:
        raise ValueError(f"{topic!r} has no single key: expected one of {', '.join(SINGLETONS)}")
    return f"{topic}/{SINGLETONS[topic]}"


def parse_channel(topic: str) -> KeyParts:
    """Parse a recording's channel topic (a key without ``hil/<run-id>/``); the run id of
    the result is empty. Any other text is a ValueError naming it."""
    return _parts("", topic.split("/"), f"channel {topic!r}")


def topic(k: str) -> str:
    """The part of a key after ``hil/<run-id>/``: the MCAP channel topic.

    Deliberately lenient about the rest (only the run prefix is checked), so that the
    recorder keeps whatever arrives under the run, even a key this module does not know.
    """
    return "/".join(_split_run(k)[1])


def run_key(run_id: str, topic: str) -> str:
    """The bus key of a recording's channel topic in run ``run_id``: the inverse of
    ``topic`` (what the recorder does to a key), for the topics it records
    (``run_key("r1", "agent/3/meas")`` -> ``hil/r1/agent/3/meas``). A topic that is not one
    of the documented keys is a ValueError naming it, so a replay never puts on a key
    outside its run."""
    parse_channel(topic)
    return f"{ROOT}/{check_run_id(run_id)}/{topic}"
