"""summary.json: the same document for ``hil sim`` (mode "sim") and ``hil run`` (mode "hil")."""

from __future__ import annotations

from hil.core.attacks import AttackSpec
from hil.recording.reader import Series
from hil.report import claims as claims_mod
from hil.report.metrics import agent_metrics, event_rates, output_spread, phases_of
from hil.scenario.load import Scenario


def build_summary(sc: Scenario, ch: dict[str, Series], mode: str, duration: float,
                  attacks: list[AttackSpec], defense: bool = True,
                  spread_without_defense: dict | None = None, **extra: object) -> dict:
    agents = list(range(1, sc.n + 1))
    metrics = [agent_metrics(i, ch) for i in agents]
    phases = phases_of(metrics, duration)
    spread = output_spread(ch, agents, phases)
    rates = event_rates(ch, agents, phases)
    miet = {m.id: sc.designs[m.id - 1].miet(m.sigma) for m in metrics if m.sigma}
    bound = {m.id: sc.designs[m.id - 1].trigger.psi * (sc.designs[m.id - 1].gains.t_d or sc.dt)
             for m in metrics}
    decaying = {a.agent + 1 for a in attacks if a.kind == "decaying"}
    rows = []
    for m in metrics:
        d = m.as_dict()
        d["miet_bound_s"] = miet.get(m.id)
        rows.append(d)
    return {
        "scenario": sc.name,
        "scenario_path": sc.path,
        "mode": mode,
        "seed": sc.seed,
        "duration_s": duration,
        "tick_hz": sc.cfg.tick_hz,
        "defense": defense,
        "detector": {"form": sc.cfg.detector.form, "margin": sc.cfg.detector.margin},
        **extra,
        "agents": rows,
        "output_spread": spread,
        "event_rate_per_agent_hz": rates,
        "claims": claims_mod.evaluate(metrics, spread, rates, miet, bound, decaying,
                                      spread_without_defense, defense),
    }
