"""The options of one node process, written once: ``NodeArgs``.

Each field's metadata is its ``hil node`` option (flag, help); from it come the click
options of ``hil node`` (``click_options``), the argv that ``hil run``'s supervisor, the
plan and ``hil compose`` start a node with (``NodeArgs.argv``), and the reading back of such
an argv (``NodeArgs.from_params``, after click parses it). A field at its default is not
written, so command lines stay short; a round trip gives the same NodeArgs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import click

from hil.nodes.protocol import KINDS, node_name

#: Kinds that hold an agent's key, and what each kind takes besides the common options.
KEYED = ("gateway", "controller")
ONLY_FOR = {"keys": KEYED, "out": ("recorder",), "foxglove": ("recorder",),
            "spin_us": ("plant",), "attack": ("attacker",), "defense": ("controller",)}


def _opt(flag: str, help: str, kind: Any = None, *, negate: bool = False,
         required: bool = False) -> dict:
    return {"flag": flag, "help": help, "type": kind, "negate": negate, "required": required}


@dataclass(frozen=True)
class NodeArgs:
    """Command-line facts of one node process (``hil node KIND ...``)."""

    kind: str
    scenario: str = field(metadata=_opt(
        "--scenario", "Scenario file (the same file on every host of the run).",
        click.Path(dir_okay=False), required=True))
    run_id: str = field(metadata=_opt("--run-id", "Run id: the key prefix hil/<run-id>/.",
                                      required=True))
    agent: int | None = field(default=None, metadata=_opt(
        "--agent", "1-based agent (plant, gateway, controller).", int))
    connect: tuple[str, ...] = field(default=(), metadata=_opt(
        "--connect", "Zenoh endpoint of the run's router, e.g. tcp/127.0.0.1:7447 "
        "(repeatable).", required=True))
    listen: tuple[str, ...] = field(default=(), metadata=_opt(
        "--listen", "Endpoint for direct peer links (default: tcp/127.0.0.1:0 on loopback)."))
    keys: str | None = field(default=None, metadata=_opt(
        "--keys", "Key directory (gateway, controller).", click.Path(file_okay=False)))
    out: str | None = field(default=None, metadata=_opt(
        "--out", "Recording file (recorder).", click.Path(dir_okay=False)))
    #: HOST:PORT of the live view (hil.nodes.live): the recorder serves the run over the
    #: Foxglove WebSocket protocol there.
    foxglove: str | None = field(default=None, metadata=_opt(
        "--foxglove", "Recorder: serve every message live over the Foxglove WebSocket "
        "protocol on HOST:PORT.", str))
    attack: bool = field(default=True, metadata=_opt(
        "--no-attack", "Attacker: ignore the scenario's attacks.", negate=True))
    defense: bool = field(default=True, metadata=_opt(
        "--no-defense", "Controller: never switch to defense mode.", negate=True))
    start_timeout_s: float = field(default=120.0, metadata=_opt(
        "--start-timeout", "Seconds to wait for the start message.", float))
    tick_hz: float | None = field(default=None, metadata=_opt(
        "--tick-hz", "Run the scenario at this tick rate instead of its own tick_hz.", float))
    mode: str = field(default="peer", metadata=_opt(
        "--mode", "Zenoh mode: peer (direct links between nodes) or client (all via the "
        "router).", click.Choice(["peer", "client"])))
    lowlatency: bool = field(default=False, metadata=_opt(
        "--lowlatency", "Zenoh's lowlatency transport (no batching); must match the router."))
    spin_us: float | None = field(default=None, metadata=_opt(
        "--spin-us", "Paced nodes: busy-wait this long before each deadline (default: plant "
        "60, controller 0).", float))
    #: Paced nodes' pacing thread under SCHED_FIFO (hil.sched.realtime).
    realtime: bool = field(default=False, metadata=_opt(
        "--realtime", "Paced nodes: pace under SCHED_FIFO (needs CAP_SYS_NICE) instead of "
        "spinning."))
    #: ``user:password`` file of this node (secure runs: hil.net.acl).
    credentials: str | None = field(default=None, metadata=_opt(
        "--credentials", "user:password file of this node (secure runs; the router's ACL).",
        click.Path(dir_okay=False)))
    #: CA certificate that the run's TLS router must present (hil.net.tls).
    tls_ca: str | None = field(default=None, metadata=_opt(
        "--tls-ca", "CA certificate of the run's TLS router.", click.Path(dir_okay=False)))

    @property
    def name(self) -> str:
        return node_name(self.kind, self.agent)

    def argv(self) -> list[str]:
        """``KIND`` and the options that differ from their defaults, as ``hil node`` takes
        them (``python -m hil.cli.node`` followed by these)."""
        out = [self.kind]
        for f in _option_fields():
            value, meta = getattr(self, f.name), f.metadata
            if f.default is not MISSING and value == f.default:
                continue
            if isinstance(value, bool):
                out.append(meta["flag"])  # a flag differs from its default: it is given
            elif isinstance(value, tuple):
                for v in value:
                    out += [meta["flag"], str(v)]
            else:
                out += [meta["flag"], repr(value) if isinstance(value, float) else str(value)]
        return out

    @classmethod
    def from_params(cls, kind: str, params: dict[str, Any]) -> NodeArgs:
        """The NodeArgs of ``hil node``'s parsed options (click's ``params``)."""
        values = {}
        for f in _option_fields():
            v = params[_param(f)]
            values[f.name] = (not v) if f.metadata["negate"] else v
        return cls(kind, **values)

    def for_node(self, kind: str, agent: int | None,
                 credentials: Callable[[str], Path] | None = None) -> NodeArgs:
        """These run-wide options specialised for one node: what a kind does not take
        (ONLY_FOR) is left out, and each node gets its own credentials file."""
        own = {name: getattr(self, name) if kind in kinds else _default(name)
               for name, kinds in ONLY_FOR.items()}
        name = node_name(kind, agent)
        return replace(self, kind=kind, agent=agent, **own,
                       credentials=str(credentials(name)) if credentials else self.credentials)


def _option_fields() -> list:
    return [f for f in fields(NodeArgs) if "flag" in f.metadata]


def _default(name: str) -> object:
    return next(f.default for f in fields(NodeArgs) if f.name == name)


def _param(f: Any) -> str:
    """click's parameter name of a field's option (``--no-attack`` -> ``no_attack``)."""
    return f.metadata["flag"].lstrip("-").replace("-", "_")


def click_options(command: Callable) -> Callable:
    """Decorate ``hil node``'s command with KIND and one option per NodeArgs field."""
    for f in reversed(_option_fields()):
        meta = f.metadata
        kw: dict[str, Any] = {"help": meta["help"], "required": meta["required"]}
        if isinstance(f.default, bool):
            kw["is_flag"] = True
        elif "tuple" in str(f.type):
            kw |= {"multiple": True, "metavar": "EP"}
        else:
            kw |= {"type": meta["type"], "default": None if f.default is MISSING else f.default,
                   "show_default": f.default not in (None, MISSING)}
        command = click.option(meta["flag"], _param(f), **kw)(command)
    return click.argument("kind", type=click.Choice(KINDS))(command)
