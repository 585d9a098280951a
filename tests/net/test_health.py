"""The health model is what the nodes write: every kind's document validates, and the
recording's JSON Schema is generated from the same classes."""

from __future__ import annotations

import json

import pytest

from hil.net import health
from hil.report.jitter import parse_health
from tests.builders import make_node


@pytest.mark.parametrize("kind", health.KINDS)
def test_every_kind_of_node_writes_a_document_of_the_model(kind: str, sc, tmp_path) -> None:
    agent = 1 if kind in ("plant", "gateway", "controller") else None
    if kind == "recorder":
        from hil.nodes import node_class
        from hil.nodes.options import NodeArgs

        node = node_class(kind)(NodeArgs(kind, sc.path, "r", out=str(tmp_path / "r.mcap")), sc)
    else:
        node = make_node(kind, sc, tmp_path, agent)
    try:
        doc = json.loads(json.dumps(node.health_doc()))
        model = health.validate(doc)
        assert model.kind == kind and model.node == node.name
        declared = set(type(model).model_fields)
        assert set(doc) <= declared, f"fields not in the model: {set(doc) - declared}"
        assert health.parse(json.dumps(doc).encode()) == model
        read = parse_health(node.name, 0, json.dumps(doc).encode())  # as the report reads it
        assert read is not None and read.of_schema and read.fields["kind"] == kind
    finally:
        node.finish()


def test_a_document_that_is_not_of_the_model_is_refused() -> None:
    assert health.parse(b'{"kind": "plant"}') is None  # the common fields missing
    assert health.parse(b'{"kind": "router"}') is None
    assert health.parse(b"\xff") is None


def test_the_json_schema_names_every_field_of_every_kind() -> None:
    schema = json.loads(health.json_schema())
    defs = schema["$defs"]
    for name in ("PlantHealth", "GatewayHealth", "ControllerHealth", "AttackerHealth",
                 "RecorderHealth"):
        cls = getattr(health, name)
        assert set(defs[name]["properties"]) == set(cls.model_fields)
    assert schema["discriminator"]["propertyName"] == "kind"
