"""``hil sim SCENARIO -o DIR``: the deterministic reference simulation (one seed, or a sweep)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from hil.cli.console import console
from hil.cli.tables import (
    detection_table,
    detector_table,
    overview_table,
    sweep_tables,
    tests_table,
)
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
@click.option("--sensor-latency-ms", "latencies", default=None, metavar="LIST",
              help="With --seeds: sweep these sensor-link latencies (e.g. 0,5,20,50,100), "
                   "the scenario with each on every agent's sensor link, simulated with its "
                   "links (hil.sim.network); writes latency.json and latency.md.")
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
        latencies: str | None, duration: float | None, no_attack: bool, no_defense: bool,
        tick_hz: float | None, no_twin: bool, force: bool, jobs: int | None,
        epoch_ns: int | None) -> None:
    """Simulate SCENARIO on a virtual clock; write DIR/run.mcap and DIR/summary.json."""
    if duration is not None and duration <= 0:
        raise click.BadParameter(f"must be positive, got {duration}", param_hint="--duration")
    if latencies is not None:
        if seeds is None:
            raise click.BadParameter("needs --seeds (a sweep is judged over seeds)",
                                     param_hint="--sensor-latency-ms")
        _latency_sweep(scenario, out_dir, seeds, latencies, duration, tick_hz, force, jobs)
        return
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
    if (tt := tests_table(summary)) is not None:
        con.print(tt)
    con.print(f"wrote {out / 'run.mcap'} ({result.messages} messages) and "
              f"{out / 'summary.json'} in {time.perf_counter() - t0:.1f} s "
              f"(simulation {result.sim_seconds:.2f} s, "
              f"{summary['duration_s'] / max(result.sim_seconds, 1e-9):.0f}x real time)")


def _seeds(text: str) -> list[int]:
    from hil.sim.sweep import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--seeds") from None


def _seed_sweep(scenario: str, seeds: list[int], duration: float | None,
                tick_hz: float | None, force: bool, jobs: int | None) -> dict:
    """The aggregated seed sweep of one scenario file, with a progress bar."""
    from rich.progress import Progress

    from hil.sim.sweep import aggregate, overview, run_sweep

    sc = load_for_run(scenario, tick_hz)
    con = console()
    for line in refuse_failing(sc, force):
        con.print(f"[yellow]warning[/]: forced past a failed check: {line}")
    with Progress(console=con, transient=True) as bar:
        task = bar.add_task(f"{Path(scenario).stem} at {sc.cfg.tick_hz:g} Hz, "
                            f"{len(seeds)} seeds", total=len(seeds))
        runs = run_sweep(scenario, seeds, tick_hz, duration, force, jobs,
                         lambda k: bar.advance(task, k))
    doc = aggregate(runs)
    doc["overview"] = overview(doc, sc)
    return doc


def _latency_sweep(scenario: str, out_dir: str, seeds_text: str, latencies_text: str,
                   duration: float | None, tick_hz: float | None, force: bool,
                   jobs: int | None) -> None:
    from hil.scenario.tick import with_sensor_latency
    from hil.sim.sweep import latency_markdown, latency_row

    seeds = _seeds(seeds_text)
    try:
        latencies = [float(x) for x in latencies_text.split(",") if x.strip()]
        if not latencies or any(not 0 <= x < 1e4 for x in latencies):
            raise ValueError
    except ValueError:
        raise click.BadParameter(f"{latencies_text!r} is not a list of latencies in ms such "
                                 "as 0,5,20,50", param_hint="--sensor-latency-ms") from None
    base = Path(load_for_run(scenario, tick_hz).path).read_text()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    con, t0, rows, doc = console(), time.perf_counter(), [], {}
    for lat in latencies:
        path = out / f"sensor-{lat:g}ms.toml"
        path.write_text(with_sensor_latency(base, lat))
        doc = _seed_sweep(str(path), seeds, duration, tick_hz, force, jobs)
        rows.append(latency_row(lat, doc))
        con.print(f"sensor latency {lat:g} ms: {rows[-1]['flagged']}/{rows[-1]['windows']} "
                  f"flagged, {rows[-1]['false_alarms']} false alarms", highlight=False)
    result = {"scenario": doc["scenario"], "tick_hz": doc["tick_hz"], "seeds": seeds_text,
              "rows": rows}
    (out / "latency.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "latency.md").write_text(latency_markdown(result))
    con.print(latency_markdown(result), highlight=False)
    con.print(f"wrote {out / 'latency.json'} and {out / 'latency.md'} in "
              f"{time.perf_counter() - t0:.1f} s")


def _sweep(scenario: str, out_dir: str, seeds_text: str, duration: float | None,
           tick_hz: float | None, force: bool, jobs: int | None) -> None:
    from hil.sim.sweep import markdown

    seeds = _seeds(seeds_text)
    con = console()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    doc = _seed_sweep(scenario, seeds, duration, tick_hz, force, jobs)
    (out / "sweep.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "sweep.md").write_text(markdown(doc))
    for t in sweep_tables(doc):
        con.print(t)
    con.print(detector_table(doc))
    con.print(overview_table([doc["overview"]], "overview"))
    con.print(f"wrote {out / 'sweep.json'} and {out / 'sweep.md'} in "
              f"{time.perf_counter() - t0:.1f} s")
