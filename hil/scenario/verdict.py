"""The checks of one scenario at its tick (``hil check``), and the refusal of ``hil sim`` and
``hil run`` to run a scenario whose checks fail (unless forced)."""

from __future__ import annotations

from hil.core.checks import Finding, agent_findings, network_findings
from hil.scenario.errors import ScenarioError
from hil.scenario.load import Scenario


def findings(sc: Scenario) -> list[Finding]:
    """Every finding of the scenario: the network's, then each agent's."""
    out = network_findings(sc.models, sc.graph, sc.cfg.control.K, sc.dt)
    onsets: dict[int, float] = {}
    fastest: dict[int, float] = {}
    for a in sc.attacks:
        if a.when == "time":
            onsets[a.agent] = min(onsets.get(a.agent, a.start), a.start)
    for a in sc.cfg.attacks:
        if a.kind in ("sine", "decaying"):
            w = max(a.omega) if isinstance(a.omega, list) else a.omega
            fastest[a.agent - 1] = max(fastest.get(a.agent - 1, 0.0), float(w))
    designs = sc.designs
    for i, (m, d) in enumerate(zip(sc.models, designs, strict=True)):
        out += agent_findings(i + 1, m, d, sc.observer_cfg(i).t_d, sc.storage_errors.get(i),
                              onsets.get(i), sc.cfg.control.defense, fastest.get(i))
    return out


def failures(sc: Scenario) -> list[Finding]:
    return [f for f in findings(sc) if f.level == "fail"]


def describe(failed: list[Finding]) -> str:
    """One line naming the failed checks."""
    names = [f"{'agent ' + str(f.agent) + ' ' if f.agent else ''}{f.check}" for f in failed]
    more = f" (and {len(names) - 8} more)" if len(names) > 8 else ""
    return ", ".join(names[:8]) + more


def refuse_failing(sc: Scenario, force: bool) -> list[str]:
    """Raise a ScenarioError naming the failed checks, unless ``force``: then return them
    (the caller warns and records them in summary.json)."""
    failed = failures(sc)
    if not failed:
        return []
    if not force:
        raise ScenarioError(sc.path, "", f"hil check fails at {sc.cfg.tick_hz:g} Hz: "
                            f"{describe(failed)}; see `hil check {sc.path} --tick-hz "
                            f"{sc.cfg.tick_hz:g}`, or run anyway with --force")
    return [f"{'agent ' + str(f.agent) + ' ' if f.agent else ''}{f.check}: {f.message}"
            for f in failed]
