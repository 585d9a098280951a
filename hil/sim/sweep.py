"""``hil sim SCENARIO --seeds 0-9``: every seed of a scenario, judged together.

Per seed, three simulations: the attacked run with defense, its twin without defense (the
spread defense is judged against) and an attack-free run (false alarms). The rows are
aggregated per agent over the seeds; one seed is never evidence (the developers' guide).
Seeds run in parallel processes, one per core.
"""

from __future__ import annotations

import os
import statistics
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from hil.core.detector import TESTS
from hil.scenario.load import Scenario
from hil.scenario.tick import load_for_run
from hil.sim.run import simulate


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``1,3,5`` or ``2``; a bad list is a ValueError naming the culprit."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"{part!r} is not a seed or a range like 0-9") from None
        if b < a:
            raise ValueError(f"{part!r} is an empty range")
        out.extend(range(a, b + 1))
    if not out:
        raise ValueError("no seed given")
    return sorted(set(out))


@dataclass(frozen=True)
class SeedRun:
    seed: int
    attacked: dict
    attack_free: dict


def run_seed(path: str, seed: int, tick_hz: float | None, duration: float | None,
             force: bool) -> SeedRun:
    """The three simulations of one seed (summaries only: no MCAP file)."""
    sc = load_for_run(path, tick_hz, seed)
    if not force:
        from hil.scenario.verdict import refuse_failing

        refuse_failing(sc, False)
    attacked = simulate(sc, None, duration, attacks=True, defense=True, twin=True).summary
    free = simulate(sc, None, duration, attacks=False, defense=True, twin=False).summary
    return SeedRun(seed, attacked, free)


def _worker(args: tuple) -> SeedRun:
    return run_seed(*args)


def run_sweep(path: str, seeds: list[int], tick_hz: float | None = None,
              duration: float | None = None, force: bool = False, jobs: int | None = None,
              progress: Callable[[int], None] | None = None) -> list[SeedRun]:
    """Every seed, in parallel where the machine has cores (results in seed order)."""
    sc = load_for_run(path, tick_hz)
    sc.designs  # noqa: B018 - design once (and fill the disk cache) before the workers fork
    jobs = max(1, min(len(seeds), jobs or os.cpu_count() or 1))
    args = [(path, s, tick_hz, duration, force) for s in seeds]
    if jobs == 1:
        out = []
        for a in args:
            out.append(run_seed(*a))
            if progress:
                progress(1)
        return out
    results: dict[int, SeedRun] = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for r in pool.map(_worker, args):
            results[r.seed] = r
            if progress:
                progress(1)
    return [results[s] for s in seeds]


def _q(values: Iterable[float | None], q: float) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.percentile(v, q, method="inverted_cdf")) if v else None


def _agent_row(i: int, runs: list[SeedRun]) -> dict:
    """One agent over every seed."""
    rows = [next(a for a in r.attacked["agents"] if a["id"] == i) for r in runs]
    free = [next(a for a in r.attack_free["agents"] if a["id"] == i) for r in runs]
    windows = [(r.seed, w, a) for r, a in zip(runs, rows, strict=True) for w in a["detections"]]
    armed_first = [(s, w, a) for s, w, a in windows
                   if a["armed_at_s"] is not None and a["armed_at_s"] <= w["onset"]]
    missed = [(s, w) for s, w, _a in windows if w["flagged_at"] is None and not w["covered"]]
    missed_armed = [(s, w) for s, w, _a in armed_first
                    if w["flagged_at"] is None and not w["covered"]]
    delays = [w["delay_s"] for _s, w, _a in windows if w["delay_s"] is not None]
    rate_after = []
    for a, f in zip(rows, free, strict=True):
        ra, rf = a.get("event_rate_after_hz"), f.get("event_rate_after_hz")
        if ra is not None and rf is not None:
            rate_after.append((ra, rf))
    return {
        "agent": i,
        "attacked_seeds": sum(bool(a["detections"]) for a in rows),
        "windows": len(windows),
        "flagged": sum(1 for _s, w, _a in windows if w["flagged_at"] is not None),
        "covered": sum(1 for _s, w, _a in windows if w["covered"]),
        "missed": [{"seed": s, "onset": w["onset"]} for s, w in missed],
        "missed_after_arming": [{"seed": s, "onset": w["onset"]} for s, w in missed_armed],
        "delay_p50_s": _q(delays, 50),
        "delay_max_s": max(delays) if delays else None,
        "ua_at_flag_p50": _q([w["ua_at_flag"] for _s, w, _a in windows], 50),
        "false_alarms_attacked": sum(a["false_alarms"] for a in rows),
        "false_alarms_attack_free": sum(len(f["alarms"]) for f in free),
        "armed_at_max_s": max((a["armed_at_s"] for a in free if a["armed_at_s"] is not None),
                              default=None),
        "rms_ratio_max": max((a["estimate_rms_ratio"] for a in rows
                              if a["estimate_rms_ratio"] is not None), default=None),
        "returned_after_max_s": max((w["returned_after_s"] for _s, w, _a in windows
                                     if w["returned_after_s"] is not None), default=None),
        "never_returned": sum(1 for _s, w, _a in windows
                              if w["flagged_at"] is not None and w["returned_after_s"] is None),
        "event_rate_after_hz_max": max((ra for ra, _ in rate_after), default=None),
        #: which tests raised the alarms of the flagged windows (hil.core.detector)
        "flagged_by": _flagged_by([w for _s, w, _a in windows]),
        "event_rate_attack_free_hz_max": max((rf for _, rf in rate_after), default=None),
        #: every test side by side (hil.report.metrics AgentMetrics.detectors)
        "detectors": _detectors(rows, free),
    }


def _detectors(rows: list[dict], free: list[dict]) -> dict[str, dict]:
    """Per test over the seeds: the delay of each attack window (None: not flagged) and
    the false alarms in the attacked and the attack-free runs."""
    def of(a: dict, n: str) -> dict:  # a summary without STATUS tests has none
        return (a.get("detectors") or {}).get(n, {})

    return {n: {"delays_s": [d for a in rows for d in of(a, n).get("delays_s", [])],
                "false_attacked": sum(of(a, n).get("false_alarms", 0) for a in rows),
                "false_free": sum(of(f, n).get("false_alarms", 0) for f in free)}
            for n, _ in TESTS}


#: The columns of a ``detector_rows`` row, as ``detector_cells`` fills them.
DETECTOR_COLUMNS = ("test", "flagged", "delay p50 ms", "max ms", "false alarms")


def detector_cells(r: dict) -> list[str]:
    """A ``detector_rows`` row as the text of DETECTOR_COLUMNS."""
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f}"  # noqa: E731
    return [r["test"], f"{r['flagged']}/{r['windows']}", ms(r["delay_p50_s"]),
            ms(r["delay_max_s"]), str(r["false_alarms"])]


def detector_rows(doc: dict) -> list[dict]:
    """Every test over the whole sweep, the switching ones and the baselines: windows
    flagged (of all attack windows), delays, false alarms (attacked + attack-free runs)."""
    rows = []
    for n, _ in TESTS:
        delays = [d for a in doc["agents"] for d in a["detectors"][n]["delays_s"]]
        got = [d for d in delays if d is not None]
        rows.append({"test": n, "windows": len(delays), "flagged": len(got),
                     "delay_p50_s": _q(got, 50), "delay_max_s": max(got) if got else None,
                     "false_alarms": sum(a["detectors"][n]["false_attacked"]
                                         + a["detectors"][n]["false_free"]
                                         for a in doc["agents"])})
    return rows


def _flagged_by(windows: list[dict]) -> dict[str, int]:
    out = {"passivity": 0, "drift": 0, "both": 0}
    for w in windows:
        t = set(w.get("tests") or []) & {"passivity", "drift"}  # a switched-on baseline aside
        if t == {"passivity", "drift"}:
            out["both"] += 1
        elif t:
            out[t.pop()] += 1
    return out


def _seed_row(r: SeedRun) -> dict:
    s = r.attacked
    during = (s["output_spread"].get("during_attack") or {})
    nodef = next((c["measured"] for c in s["claims"] if c["id"] == "defense_helps"), {})
    return {
        "seed": r.seed,
        "spread_mean_defense": during.get("mean"),
        "spread_mean_no_defense": nodef.get("without_defense_mean"),
        "spread_max_defense": during.get("max"),
        "spread_max_no_defense": nodef.get("without_defense_max"),
        "final_spread": (s["output_spread"].get("final") or {}).get("end"),
        "initial_spread": (s["output_spread"].get("initial") or {}).get("max"),
        "claims_failed": [c["id"] for c in s["claims"] if c["holds"] is False],
        "attack_free_claims_failed": [c["id"] for c in r.attack_free["claims"]
                                      if c["holds"] is False],
    }


def aggregate(runs: list[SeedRun]) -> dict:
    """The sweep document (sweep.json): per agent over the seeds, and per seed."""
    first = runs[0].attacked
    agents = [a["id"] for a in first["agents"]]
    per_agent = [_agent_row(i, runs) for i in agents]
    per_seed = [_seed_row(r) for r in runs]
    bounded = all(np.isfinite(x["spread_max_defense"]) for x in per_seed
                  if x["spread_max_defense"] is not None)
    helps = [x for x in per_seed if x["spread_mean_no_defense"] is not None]
    return {
        "scenario": first["scenario"], "tick_hz": first["tick_hz"],
        "seeds": [r.seed for r in runs], "duration_s": first["duration_s"],
        "agents": per_agent, "seeds_detail": per_seed,
        "verdict": {
            "missed_after_arming": sum(len(a["missed_after_arming"]) for a in per_agent),
            "false_alarms": sum(a["false_alarms_attacked"] + a["false_alarms_attack_free"]
                                for a in per_agent),
            "delay_p50_s": _q([d for a in per_agent for d in
                               _delays_of(runs, a["agent"])], 50),
            "delay_max_s": max((a["delay_max_s"] for a in per_agent
                                if a["delay_max_s"] is not None), default=None),
            **_detector_health(runs),
            "defense_bounded": bounded,
            "defense_lower_spread_every_seed": bool(helps) and all(
                x["spread_mean_defense"] < x["spread_mean_no_defense"] for x in helps),
        },
    }


def _detector_health(runs: list[SeedRun]) -> dict:
    """The networked controllers' view over every run (scenarios with links,
    hil.sim.network): the longest degraded time of an agent, and the runs x agents whose
    timing alarm rose (attacked runs, attack-free runs)."""
    docs = [(r.attacked.get("detector_health") or {}, r.attack_free.get("detector_health")
             or {}) for r in runs]
    every = [h for a, f in docs for h in (*a.values(), *f.values())]
    return {"degraded_s_max": max((h["degraded_s"] for h in every), default=None),
            "timing_alarms_attacked": sum(h["timing_alarm"] for a, _ in docs for h in a.values()),
            "timing_alarms_attack_free": sum(h["timing_alarm"] for _, f in docs
                                             for h in f.values())}


def _delays_of(runs: list[SeedRun], i: int) -> list[float]:
    out = []
    for r in runs:
        a = next(x for x in r.attacked["agents"] if x["id"] == i)
        out += [w["delay_s"] for w in a["detections"] if w["delay_s"] is not None]
    return out


def markdown(doc: dict) -> str:
    """The sweep as two Markdown tables (agents, seeds) and its verdict lines."""
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f}"  # noqa: E731
    f = lambda v, fmt="{:.3g}": "-" if v is None else fmt.format(v)  # noqa: E731
    lines = [f"### {doc['scenario']} at {doc['tick_hz']:g} Hz, seeds "
             f"{doc['seeds'][0]}-{doc['seeds'][-1]} ({len(doc['seeds'])})", "",
             "| agent | flagged | missed (after arming) | delay p50 / max ms | abs(ua) at flag "
             "p50 | false alarms (attacked + free) | rms(ua-uahat)/rms(ua) max | back to normal "
             "max s | armed by s |", "|---|---|---|---|---|---|---|---|---|"]
    for a in doc["agents"]:
        flagged = (f"{a['flagged']}/{a['windows']}" + (f" (+{a['covered']} covered)"
                                                        if a["covered"] else "")
                   if a["windows"] else "not attacked")
        back = f(a["returned_after_max_s"], "{:.2f}") + (
            f" ({a['never_returned']} never)" if a["never_returned"] else "")
        lines.append(f"| {a['agent']} | {flagged} | {len(a['missed'])} "
                     f"({len(a['missed_after_arming'])}) | {ms(a['delay_p50_s'])} / "
                     f"{ms(a['delay_max_s'])} | {f(a['ua_at_flag_p50'])} | "
                     f"{a['false_alarms_attacked']} + {a['false_alarms_attack_free']} | "
                     f"{f(a['rms_ratio_max'], '{:.2f}')} | {back} | "
                     f"{f(a['armed_at_max_s'], '{:.2f}')} |")
    lines += ["", "| seed | spread mean, defense / none | spread max, defense / none | "
              "claims not holding |", "|---|---|---|---|"]
    for s in doc["seeds_detail"]:
        bad = ", ".join(s["claims_failed"] + [f"free:{c}" for c in
                                              s["attack_free_claims_failed"]]) or "-"
        lines.append(f"| {s['seed']} | {f(s['spread_mean_defense'])} / "
                     f"{f(s['spread_mean_no_defense'])} | {f(s['spread_max_defense'])} / "
                     f"{f(s['spread_max_no_defense'])} | {bad} |")
    if "overview" in doc:
        lines += ["", overview_markdown([doc["overview"]]).rstrip()]
    lines += ["", "| " + " | ".join(DETECTOR_COLUMNS) + " |",
              "|" + "---|" * len(DETECTOR_COLUMNS)]
    lines += ["| " + " | ".join(detector_cells(r)) + " |" for r in detector_rows(doc)]
    v = doc["verdict"]
    lines += ["", f"missed after arming: {v['missed_after_arming']}; false alarms: "
              f"{v['false_alarms']}; delay p50 {ms(v['delay_p50_s'])} ms, max "
              f"{ms(v['delay_max_s'])} ms; defense bounded: "
              f"{'yes' if v['defense_bounded'] else 'NO'}; defense lowers the spread in "
              f"every seed: {'yes' if v['defense_lower_spread_every_seed'] else 'NO'}"]
    if v.get("degraded_s_max") is not None:
        lines.append(f"links simulated: an agent degraded at most {v['degraded_s_max']:.2f} s; "
                     f"timing alarms {v['timing_alarms_attacked']} (attacked runs) + "
                     f"{v['timing_alarms_attack_free']} (attack-free)")
    return "\n".join(lines) + "\n"


def latency_row(latency_ms: float, doc: dict) -> dict:
    """One line of the sensor-latency sweep (``hil sim --sensor-latency-ms``) from the
    seed sweep of the scenario with that latency on every sensor link."""
    v, agents = doc["verdict"], doc["agents"]
    return {"latency_ms": latency_ms,
            "windows": sum(a["windows"] for a in agents),
            "flagged": sum(a["flagged"] for a in agents),
            "covered": sum(a["covered"] for a in agents),
            "missed_after_arming": v["missed_after_arming"],
            "delay_p50_s": v["delay_p50_s"], "delay_max_s": v["delay_max_s"],
            "false_alarms": v["false_alarms"],
            "degraded_s_max": v.get("degraded_s_max"),
            "timing_alarms": (v.get("timing_alarms_attacked") or 0)
            + (v.get("timing_alarms_attack_free") or 0)}


def latency_markdown(doc: dict) -> str:
    """The sensor-latency sweep as one Markdown table."""
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f}"  # noqa: E731
    lines = [f"### {doc['scenario']} at {doc['tick_hz']:g} Hz, seeds {doc['seeds']}, sensor "
             "latency on every agent", "",
             "| sensor latency ms | flagged | missed after arming | delay p50 / max ms | "
             "false alarms | degraded s max | timing alarms |", "|--:|--:|--:|--:|--:|--:|--:|"]
    for r in doc["rows"]:
        deg = "-" if r["degraded_s_max"] is None else f"{r['degraded_s_max']:.2f}"
        lines.append(f"| {r['latency_ms']:g} | {r['flagged']}/{r['windows']} | "
                     f"{r['missed_after_arming']} | {ms(r['delay_p50_s'])} / "
                     f"{ms(r['delay_max_s'])} | {r['false_alarms']} | {deg} | "
                     f"{r['timing_alarms']} |")
    return "\n".join(lines) + "\n"


#: The columns of the overview (one row per scenario and tick), as ``overview_cells`` fills them.
OVERVIEW_COLUMNS = ("scenario", "Hz", "n/p", "graph", "flagged", "missed", "false",
                    "delay p50/max ms", "by p/d/both", "defense", "spread def/none",
                    "ramp max s", "back max s")


def overview(doc: dict, sc: Scenario) -> dict:
    """One row for a whole sweep (``doc`` from ``aggregate``, ``sc`` the scenario at the
    sweep's tick): attack windows flagged (of those not covered by an earlier alarm),
    missed after arming, false alarms, delays, which test flagged, attacked agents whose
    defense is available, the spread with over without defense (median over the seeds,
    and in how many it was lower), the longest ramp detection, the longest return to
    normal, and whether defense stayed bounded."""
    attacked = sorted({a.agent for a in sc.attacks})
    agents = doc["agents"]
    per_seed = [s for s in doc["seeds_detail"] if s["spread_mean_no_defense"]]
    ratios = [s["spread_mean_defense"] / s["spread_mean_no_defense"] for s in per_seed]
    by = {k: sum(a["flagged_by"][k] for a in agents) for k in ("passivity", "drift", "both")}
    backs = [a["returned_after_max_s"] for a in agents if a["returned_after_max_s"] is not None]
    ramps = {a.agent + 1 for a in sc.attacks if a.kind == "ramp"}
    v = doc["verdict"]
    return {
        "scenario": doc["scenario"], "tick_hz": doc["tick_hz"], "n": sc.n, "p": sc.p,
        "balanced": bool(sc.graph.balanced()),
        "kinds": sorted({a.kind for a in sc.attacks}),
        "windows": sum(a["windows"] for a in agents),
        "flagged": sum(a["flagged"] for a in agents),
        "covered": sum(a["covered"] for a in agents),
        "missed_after_arming": v["missed_after_arming"], "false_alarms": v["false_alarms"],
        "delay_p50_s": v["delay_p50_s"], "delay_max_s": v["delay_max_s"], "flagged_by": by,
        "defense_available": sum(sc.designs[i].defense_available for i in attacked),
        "attacked": len(attacked),
        "spread_ratio_median": statistics.median(ratios) if ratios else None,
        "seeds_lower": sum(r < 1 for r in ratios), "seeds": len(ratios),
        "back_max_s": max(backs) if backs else None,
        "never_returned": sum(a["never_returned"] for a in agents),
        "bounded": v["defense_bounded"],
        #: the longest detection delay of each agent under a ramp attack (over the seeds)
        "ramp_delays_s": [a["delay_max_s"] for a in agents if a["agent"] in ramps
                          and a["delay_max_s"] is not None],
    }


def overview_cells(r: dict) -> list[str]:
    """An ``overview`` row as the text of OVERVIEW_COLUMNS."""
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f}"  # noqa: E731
    sp = "-" if r["spread_ratio_median"] is None else \
        f"{r['spread_ratio_median']:.2f} ({r['seeds_lower']}/{r['seeds']})"
    by = r["flagged_by"]
    back = "-" if r["back_max_s"] is None else f"{r['back_max_s']:.2f}"
    if r["never_returned"]:
        back += f" ({r['never_returned']} never)"
    ramp = "-" if not r["ramp_delays_s"] else f"{max(r['ramp_delays_s']):.2f}"
    return [str(r["scenario"]), f"{r['tick_hz']:g}", f"{r['n']}/{r['p']}",
            "balanced" if r["balanced"] else "directed",
            f"{r['flagged']}/{r['windows'] - r['covered']}", str(r["missed_after_arming"]),
            str(r["false_alarms"]), f"{ms(r['delay_p50_s'])}/{ms(r['delay_max_s'])}",
            f"{by['passivity']}/{by['drift']}/{by['both']}",
            f"{r['defense_available']}/{r['attacked']}", sp, ramp, back]


def overview_markdown(rows: list[dict]) -> str:
    """Overview rows as one Markdown table."""
    lines = ["| " + " | ".join(OVERVIEW_COLUMNS) + " |", "|" + "---|" * len(OVERVIEW_COLUMNS)]
    lines += ["| " + " | ".join(overview_cells(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"
