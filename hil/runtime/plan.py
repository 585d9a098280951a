"""Which node processes a run has, and the command line of each.

``--only`` selects kinds (``plants,gateways,controllers,attacker,recorder``; singular or
plural) so that one scenario can span hosts: each host's ``hil run`` starts its share, and
the one that runs the recorder leads (it waits for every node of the scenario, sends the
start message and writes the summary).
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.errors import UserError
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
