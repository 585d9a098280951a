"""The paper's claims, evaluated on one run. A claim that does not hold says so."""

from __future__ import annotations

import math

from hil.report.metrics import AgentMetrics


def _claim(cid: str, text: str, holds: bool | None, measured: object) -> dict:
    return {"id": cid, "text": text, "holds": holds, "measured": measured}


def evaluate(agents: list[AgentMetrics], spread: dict, rates: dict, miet: dict[int, float],
             bound_estimate: dict[int, float], decaying: set[int],
             spread_without_defense: dict | None = None, defense: bool = True) -> list[dict]:
    """Claims of Sections Sim and Conclusions, with the measured values behind each verdict."""
    attacked = [a for a in agents if a.attacked and a.id not in decaying]
    out = []
    if attacked:
        delays = {a.id: a.detection_delay_s for a in attacked}
        out.append(_claim(
            "detection", "every detectably attacked agent is flagged after its attack starts",
            all(d is not None for d in delays.values()), {"delay_s": delays}))
    fa = {a.id: a.false_alarm_times_s for a in agents if a.false_alarms}
    out.append(_claim("no_false_alarms", "no agent is flagged outside an attack on it",
                      not fa, {"false_alarm_times_s": fa}))
    quiet = [a.id for a in agents if not a.attacked]
    if quiet and attacked:
        flagged = [a.id for a in agents if not a.attacked and a.alarms]
        out.append(_claim("unattacked_silent", f"unattacked agents {quiet} are never flagged, "
                          "although their neighbours are attacked", not flagged,
                          {"flagged": flagged}))
    during, initial = spread.get("during_attack"), spread.get("initial")
    if during and initial:
        out.append(_claim(
            "bounded_under_attack", "output disagreement stays bounded during the attack "
            "(max spread during the attack <= initial spread)" + (
                "" if defense else " [defense disabled]"),
            math.isfinite(during["max"]) and during["max"] <= initial["max"],
            {"during_max": during["max"], "initial": initial["max"]}))
    final = spread.get("final")
    if final and initial:
        out.append(_claim("practical_consensus", "practical output consensus at the end of the "
                          "run (final spread <= 5% of the initial spread; measured at the "
                          "run's end, also when an attack lasts to it)",
                          final["end"] <= 0.05 * initial["max"],
                          {"final": final["end"], "initial": initial["max"]}))
    if spread_without_defense and during and spread_without_defense.get("during_attack"):
        nd = spread_without_defense["during_attack"]
        out.append(_claim("defense_helps", "the defense mode reduces the output spread during "
                          "the attack (mean spread, with against without defense)",
                          during["mean"] < nd["mean"],
                          {"with_defense_mean": during["mean"], "without_defense_mean": nd["mean"],
                           "with_defense_max": during["max"], "without_defense_max": nd["max"]}))
    zeno = {a.id: {"min_inter_event_s": a.min_inter_event_s, "miet_bound_s": miet.get(a.id)}
            for a in agents}
    out.append(_claim("miet", "the measured minimum inter-event time is at least the MIET bound "
                      "tau of (MIET_thm) (with the measured sigma); events fire on ticks only, "
                      "so there is no Zeno behaviour",
                      all(v["min_inter_event_s"] is None or v["miet_bound_s"] is None
                          or v["min_inter_event_s"] >= v["miet_bound_s"] for v in zeno.values()),
                      zeno))
    if rates.get("during_attack") is not None and rates.get("after_attack") is not None:
        out.append(_claim("event_density", "events are denser during the attack than after it",
                          rates["during_attack"] > rates["after_attack"], rates))
    est = {a.id: {"max_error": a.max_estimation_error, "bound_psi_td": bound_estimate.get(a.id)}
           for a in attacked if a.max_estimation_error is not None and a.id in bound_estimate}
    if est:
        out.append(_claim("estimate_bound", "||u^a - uahat|| <= psi t_d in defense mode "
                          "(Remark attack_estimate_error_bound)",
                          all(v["max_error"] <= v["bound_psi_td"] for v in est.values()), est))
    for i in sorted(decaying):
        a = next(x for x in agents if x.id == i)
        out.append(_claim(f"undetectable_{i}", f"the decaying attack on agent {i} keeps passivity "
                          "and is never flagged", a.alarms == [],
                          {"alarms": a.alarms, "armed_at_s": a.armed_at_s}))
    return out
