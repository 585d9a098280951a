"""``hil sim SCENARIO -o DIR``: the deterministic reference simulation (one seed, or a sweep)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from hil.cli.console import console
from hil.cli.tables import detection_table, sweep_tables
from hil.scenario.tick import load_for_run
from hil.scenario.verdict import refuse_failing
from hil.sim.run import simulate


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Directory for run.mcap and summary.json (sweep.json and sweep.md with "
                   "--seeds).")
@click.option("--seed", type=int, default=None, help="Override the scenario's seed.")
@click.option("--seeds", default=None, metavar="LIST",
              help="Sweep these seeds (e.g. 0-9 or 1,3,5): per seed the attacked run with "
                   "and without defense and an attack-free run, in parallel; writes one "
                   "table per agent (sweep.json, sweep.md).")
@click.option("--duration", type=float, default=None, help="Seconds to simulate.")
@click.option("--no-attack", is_flag=True, help="Run without the scenario's attacks.")
@click.option("--no-defense", is_flag=True, help="Never switch to defense mode.")
@click.option("--tick-hz", type=float, default=None,
              help="Simulate at this tick rate instead of the scenario's tick_hz (as hil run "
                   "--tick-hz: gains and constants designed again at that tick).")
@click.option("--no-twin", is_flag=True,
              help="Skip the no-defense twin run used for the 'defense_helps' claim.")
@click.option("--force", is_flag=True,
              help="Run a scenario whose hil check fails (the failures are recorded in "
                   "summary.json).")
@click.option("--jobs", type=int, default=None, help="Parallel seeds (default: one per core).")
@click.option("--epoch-ns", type=click.IntRange(min=0, max=2**63 - 1), default=None,
              help="Wall-clock time (ns since 1970) of the recording's t0 (default: now); "
                   "set it to write the same bytes twice.")
def sim(scenario: str, out_dir: str, seed: int | None, seeds: str | None,
        duration: float | None, no_attack: bool, no_defense: bool, tick_hz: float | None,
        no_twin: bool, force: bool, jobs: int | None, epoch_ns: int | None) -> None:
    """Simulate SCENARIO on a virtual clock; write DIR/run.mcap and DIR/summary.json."""
    if duration is not None and duration <= 0:
        raise click.BadParameter(f"must be positive, got {duration}", param_hint="--duration")
    if seeds is not None:
        _sweep(scenario, out_dir, seeds, duration, tick_hz, force, jobs)
        return
    sc = load_for_run(scenario, tick_hz, seed)
    con = console()
    forced = refuse_failing(sc, force)
    for line in forced:
        con.print(f"[yellow]warning[/]: forced past a failed check: {line}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with con.status(f"simulating {sc.name} ({sc.n} agents, "
                    f"{duration or sc.duration:g} s at {sc.cfg.tick_hz:g} Hz)"):
        result = simulate(sc, out / "run.mcap", duration, attacks=not no_attack,
                          defense=not no_defense, twin=not no_twin, epoch_ns=epoch_ns)
    summary = result.summary
    if forced:
        summary["forced_past_checks"] = forced
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    con.print(detection_table(summary))
    con.print(f"wrote {out / 'run.mcap'} ({result.messages} messages) and "
              f"{out / 'summary.json'} in {time.perf_counter() - t0:.1f} s "
              f"(simulation {result.sim_seconds:.2f} s, "
              f"{summary['duration_s'] / max(result.sim_seconds, 1e-9):.0f}x real time)")


def _sweep(scenario: str, out_dir: str, seeds_text: str, duration: float | None,
           tick_hz: float | None, force: bool, jobs: int | None) -> None:
    from rich.progress import Progress

    from hil.sim.sweep import aggregate, markdown, parse_seeds, run_sweep

    try:
        seeds = parse_seeds(seeds_text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--seeds") from None
    sc = load_for_run(scenario, tick_hz)
    con = console()
    for line in refuse_failing(sc, force):
        con.print(f"[yellow]warning[/]: forced past a failed check: {line}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with Progress(console=con, transient=True) as bar:
        task = bar.add_task(f"{sc.name} at {sc.cfg.tick_hz:g} Hz, {len(seeds)} seeds",
                            total=len(seeds))
        runs = run_sweep(scenario, seeds, tick_hz, duration, force, jobs,
                         lambda k: bar.advance(task, k))
    doc = aggregate(runs)
    (out / "sweep.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "sweep.md").write_text(markdown(doc))
    for t in sweep_tables(doc):
        con.print(t)
    con.print(f"wrote {out / 'sweep.json'} and {out / 'sweep.md'} in "
              f"{time.perf_counter() - t0:.1f} s")
