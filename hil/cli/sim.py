"""``hil sim SCENARIO -o DIR``: the deterministic reference simulation."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from hil.cli.console import console
from hil.cli.tables import detection_table
from hil.nodes.protocol import load_for_run
from hil.sim.run import simulate


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Directory for run.mcap and summary.json.")
@click.option("--seed", type=int, default=None, help="Override the scenario's seed.")
@click.option("--duration", type=float, default=None, help="Seconds to simulate.")
@click.option("--no-attack", is_flag=True, help="Run without the scenario's attacks.")
@click.option("--no-defense", is_flag=True, help="Never switch to defense mode.")
@click.option("--tick-hz", type=float, default=None,
              help="Simulate at this tick rate instead of the scenario's tick_hz (as hil run "
                   "--tick-hz: gains and trigger constants re-derived), e.g. to compare "
                   "with a networked run at that tick.")
@click.option("--no-twin", is_flag=True,
              help="Skip the no-defense twin run used for the 'defense_helps' claim.")
def sim(scenario: str, out_dir: str, seed: int | None, duration: float | None,
        no_attack: bool, no_defense: bool, tick_hz: float | None, no_twin: bool) -> None:
    """Simulate SCENARIO on a virtual clock; write DIR/run.mcap and DIR/summary.json."""
    if duration is not None and duration <= 0:
        raise click.BadParameter(f"must be positive, got {duration}", param_hint="--duration")
    sc = load_for_run(scenario, tick_hz, seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    con = console()
    t0 = time.perf_counter()
    with con.status(f"simulating {sc.name} ({sc.n} agents, "
                    f"{duration or sc.duration:g} s at {sc.cfg.tick_hz:g} Hz)"):
        result = simulate(sc, out / "run.mcap", duration, attacks=not no_attack,
                          defense=not no_defense, twin=not no_twin)
    summary = result.summary
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    con.print(detection_table(summary))
    con.print(f"wrote {out / 'run.mcap'} ({result.messages} messages) and "
              f"{out / 'summary.json'} in {time.perf_counter() - t0:.1f} s "
              f"(simulation {result.sim_seconds:.2f} s, "
              f"{summary['duration_s'] / max(result.sim_seconds, 1e-9):.0f}x real time)")
