"""Which node processes a run has, and the command line of each.

``--only`` selects kinds (``plants,gateways,controllers,attacker,recorder``; singular or
plural) so that one scenario can span hosts: each host's ``hil run`` starts its share, and
the one that runs the recorder leads (it waits for every node of the scenario, sends the
start message and writes the summary).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from hil.errors import UserError
from hil.net.acl import RunSecrets
from hil.nodes.protocol import KINDS, PER_AGENT, node_name

ALIASES = {**{k: k for k in KINDS}, **{f"{k}s": k for k in KINDS}}


@dataclass(frozen=True)
class NodeSpec:
    kind: str
    agent: int | None

    @property
    def name(self) -> str:
        return node_name(self.kind, self.agent)


def parse_only(text: str | None) -> tuple[str, ...]:
    """``"plants,gateways"`` -> ("plant", "gateway"); None -> every kind."""
    if not text:
        return KINDS
    out = []
    for part in (p.strip().lower() for p in text.split(",")):
        if part not in ALIASES:
            raise UserError(f"--only: unknown node kind {part!r} (use "
                            f"{', '.join(k + 's' if k in PER_AGENT else k for k in KINDS)})")
        out.append(ALIASES[part])
    return tuple(k for k in KINDS if k in out)


def plan(n: int, kinds: tuple[str, ...] = KINDS) -> list[NodeSpec]:
    """The nodes of kinds ``kinds`` for n agents, the recorder first (it must see all)."""
    out = []
    for kind in KINDS:
        if kind not in kinds:
            continue
        if kind in PER_AGENT:
            out += [NodeSpec(kind, i) for i in range(1, n + 1)]
        else:
            out.append(NodeSpec(kind, None))
    return out


@dataclass(frozen=True)
class NodeCommand:
    """The options shared by every node of a run (per-node ones are added by ``argv``)."""

    scenario: str
    run_id: str
    connect: str
    keys: str | None
    recording: str | None
    attack: bool
    defense: bool
    tick_hz: float | None = None
    spin_us: float | None = None
    lowlatency: bool = False
    mode: str = "peer"
    #: A secure run's hil.net.acl.RunSecrets directory: each node gets its own user file.
    secrets: str | None = None
    #: The CA certificate of a TLS router.
    tls_ca: str | None = None
    #: Paced nodes (plants, controllers) pace under SCHED_FIFO.
    realtime: bool = False

    def argv(self, spec: NodeSpec) -> list[str]:
        a = [sys.executable, "-m", "hil.cli.node", spec.kind, "--scenario", self.scenario,
             "--run-id", self.run_id, "--connect", self.connect]
        if spec.agent is not None:
            a += ["--agent", str(spec.agent)]
        if self.tick_hz is not None:
            a += ["--tick-hz", repr(self.tick_hz)]
        if self.lowlatency:
            a.append("--lowlatency")
        if self.mode != "peer":
            a += ["--mode", self.mode]
        if self.secrets:
            a += ["--credentials", str(RunSecrets(Path(self.secrets)).user_file(spec.name))]
        if self.tls_ca:
            a += ["--tls-ca", self.tls_ca]
        if self.realtime:
            a.append("--realtime")
        if spec.kind == "plant" and self.spin_us is not None:
            a += ["--spin-us", repr(self.spin_us)]
        if spec.kind in ("gateway", "controller") and self.keys:
            a += ["--keys", self.keys]
        if spec.kind == "recorder" and self.recording:
            a += ["--out", self.recording]
        if spec.kind == "attacker" and not self.attack:
            a.append("--no-attack")
        if spec.kind == "controller" and not self.defense:
            a.append("--no-defense")
        return a
