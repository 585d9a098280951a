"""The node plan and the node options a run starts its processes with."""

from __future__ import annotations

from hil.nodes.options import NodeArgs
from hil.runtime.plan import parse_only, plan
from tests.e2e.conftest import SCENARIO


def test_plan_and_node_command_lines(sc) -> None:
    names = [s.name for s in plan(sc.n)]
    assert names[0] == "recorder" and names[-1] == "attacker" and len(names) == 17
    assert parse_only("plants,gateways") == ("plant", "gateway")
    common = NodeArgs("", SCENARIO, "r1", connect=("tcp/127.0.0.1:7447",), keys="keys",
                      out="out.mcap", attack=False, defense=False, tick_hz=400.0, spin_us=20.0)
    argv = {s.name: common.for_node(s.kind, s.agent).argv() for s in plan(sc.n)}
    assert "--keys" in argv["gateway-1"] and "--keys" not in argv["plant-1"]
    assert "--out" in argv["recorder"] and "--out" not in argv["attacker"]
    assert "--no-attack" in argv["attacker"] and "--no-defense" in argv["controller-2"]
    assert "--no-attack" not in argv["controller-2"] and "--spin-us" in argv["plant-3"]
    assert "400.0" in argv["plant-3"] and "--spin-us" not in argv["controller-1"]


def test_node_options_read_back_what_they_write(sc) -> None:
    """One type writes a node's argv and reads it back through ``hil node``'s own parser."""
    from hil.cli.node import node as node_cmd

    full = NodeArgs("controller", SCENARIO, "r1", agent=3, connect=("tcp/a:1", "tcp/b:2"),
                    listen=("tcp/127.0.0.1:0",), keys="k", defense=False, start_timeout_s=5.0,
                    tick_hz=250.0, mode="client", lowlatency=True, spin_us=3.5, realtime=True,
                    credentials="c.txt", tls_ca="ca.pem")
    for args in (full, NodeArgs("recorder", SCENARIO, "r1", connect=("tcp/a:1",), out="o")):
        kind, *rest = args.argv()
        ctx = node_cmd.make_context("node", [kind, *rest])
        assert NodeArgs.from_params(ctx.params["kind"], ctx.params) == args
