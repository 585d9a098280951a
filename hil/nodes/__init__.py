"""One module per process kind of a networked run (plant, gateway, controller, attacker,
recorder) on a shared base (hil.nodes.base). Each is a thin loop around the core objects that
hil.scenario.assemble builds; none re-implements any mathematics.
"""

from __future__ import annotations

import importlib

from hil.nodes.protocol import KINDS

#: kind -> (module, class)
_CLASSES = {"plant": ("hil.nodes.plant", "PlantNode"),
            "gateway": ("hil.nodes.gateway", "GatewayNode"),
            "controller": ("hil.nodes.controller", "ControllerNode"),
            "attacker": ("hil.nodes.attacker", "AttackerNode"),
            "recorder": ("hil.nodes.recorder", "RecorderNode")}


def node_class(kind: str) -> type:
    """The Node subclass of a kind (imported on demand: a process loads only its own)."""
    mod, cls = _CLASSES[kind]
    return getattr(importlib.import_module(mod), cls)


__all__ = ["KINDS", "node_class"]
