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

import tempfile
from collections.abc import Callable
from pathlib import Path

from hil.scenario.drawn import draw


def sweep_one(seed: int, seeds: list[int], tick_hz: float, workdir: Path) -> dict:
    """One drawn scenario at one tick: its overview row (hil.sim.sweep.overview), named by
    the drawn scenario's seed."""
    from hil.scenario.tick import load_for_run
    from hil.sim.sweep import aggregate, overview, run_sweep

    path = workdir / f"drawn_{seed}.toml"
    path.write_text(draw(seed), encoding="utf-8")
    doc = aggregate(run_sweep(str(path), seeds, tick_hz))
    return {**overview(doc, load_for_run(str(path), tick_hz)), "scenario": seed}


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
