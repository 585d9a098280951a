"""The drawn family's sweep (``hil bench drawn``): the claims of the mitigation issue on
scenarios nobody tuned for, judged by seeds.

For each drawn scenario (hil.scenario.drawn) and tick: ``hil sim --seeds`` (per seed the
attacked run with and without defense and an attack-free run), aggregated into one row:
attack windows flagged, missed after arming, false alarms, detection delays, which test
flagged, agents with defense available (of those attacked), the spread with over without
defense (median over the seeds, and in how many seeds it was lower), the longest return
to normal after an attack's end, and whether defense stayed bounded. No baseline and no
ratio: this is a sweep of verdicts, not a speed benchmark.
"""

from __future__ import annotations

import statistics
import tempfile
from collections.abc import Callable
from pathlib import Path

from hil.scenario.drawn import draw
from hil.scenario.load import Scenario


def sweep_one(seed: int, seeds: list[int], tick_hz: float, workdir: Path) -> dict:
    """One drawn scenario at one tick: the row of the module docstring."""
    from hil.scenario.tick import load_for_run
    from hil.sim.sweep import aggregate, run_sweep

    path = workdir / f"drawn_{seed}.toml"
    path.write_text(draw(seed), encoding="utf-8")
    doc = aggregate(run_sweep(str(path), seeds, tick_hz))
    sc = load_for_run(str(path), tick_hz)
    attacked = sorted({a.agent for a in sc.attacks})
    agents = doc["agents"]
    per_seed = [s for s in doc["seeds_detail"] if s["spread_mean_no_defense"]]
    ratios = [s["spread_mean_defense"] / s["spread_mean_no_defense"] for s in per_seed]
    by = {k: sum(a["flagged_by"][k] for a in agents) for k in ("passivity", "drift", "both")}
    backs = [a["returned_after_max_s"] for a in agents if a["returned_after_max_s"] is not None]
    v = doc["verdict"]
    return {
        "scenario": seed, "tick_hz": tick_hz, "n": sc.n, "p": sc.p,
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
        "ramp_delays_s": _ramp_delays(doc, sc),
    }


def _ramp_delays(doc: dict, sc: Scenario) -> list[float]:
    """The longest detection delay of each agent under a ramp attack (over the seeds)."""
    ramps = {a.agent + 1 for a in sc.attacks if a.kind == "ramp"}
    return [a["delay_max_s"] for a in doc["agents"] if a["agent"] in ramps
            and a["delay_max_s"] is not None]


def sweep_drawn(scenarios: list[int], seeds: list[int], ticks: list[float],
                progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Every drawn scenario at every tick (rows in that order)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="hil-drawn-") as tmp:
        for s in scenarios:
            for hz in ticks:
                row = sweep_one(s, seeds, hz, Path(tmp))
                rows.append(row)
                if progress:
                    progress(row)
    return rows
