"""Builders that several test modules share: agent models, node objects fed by hand, and
a stand-in for a Zenoh sample. (Fixtures are in tests/conftest.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.core.model import AgentModel
from hil.nodes.base import Node
from hil.nodes.options import NodeArgs
from hil.scenario.load import Scenario

#: A lightly damped oscillator's input and output matrices (tests/core).
OSC_B = np.array([[0.0], [1.0]])
OSC_C = np.array([[0.0, 1.0]])


def case_a(i: int) -> AgentModel:
    """Agent i of the paper's case A."""
    A = i * np.array([[-6, i, 0.5 * i], [i, -9, 0.4 * i], [0.5 * i, 0.4 * i, -9.0]])
    return AgentModel(A, i * np.array([[0.0], [0.0], [0.5]]), np.array([[2.0 / i, 0, 0]]))


class Sample:
    """Just enough of a zenoh.Sample for a node's callback."""

    def __init__(self, payload: bytes, key: str = "hil/r/agent/1/y") -> None:
        self.payload = type("Z", (), {"to_bytes": lambda _self: payload})()
        self.key_expr = key


def make_node(kind: str, sc: Scenario, tmp_path: Path, agent: int | None = 1) -> Node:
    """A node of ``kind`` for ``sc`` with keys in ``tmp_path/keys``, never started: its
    callbacks and loops are fed by hand."""
    from hil.net.keys import generate
    from hil.nodes import node_class

    keys = tmp_path / "keys"
    if not keys.exists():
        generate(keys, sc.n)
    return node_class(kind)(NodeArgs(kind, sc.path, "r", agent, keys=str(keys)), sc)
