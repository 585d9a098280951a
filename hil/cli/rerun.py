"""``hil rerun RUN.mcap -o DIR``: the recorded measurements and neighbour estimates fed to
fresh controllers offline, their alarms and modes against the recorded ones
(hil.sim.rerun)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from hil.errors import UserError


def _scenario(rec: object, path: str | None, tick_hz: float | None, seed: int | None):
    """The recorded scenario, or another file at the run's tick (its detector on this run)."""
    from hil.report.analysis import scenario_of
    from hil.scenario.tick import load_for_run
    from hil.sim.rerun import scenario_recording

    if path is not None:
        return load_for_run(path, tick_hz, seed)
    sc, why = scenario_of(scenario_recording(rec), seed)  # type: ignore[arg-type]
    if sc is None:
        raise UserError(f"{rec.path}: {why}; give --scenario FILE")  # type: ignore[attr-defined]
    return sc


def _key_of(keys: str | None):
    from hil.net.keys import KeyFileError, load_key

    def get(agent: int) -> bytes | None:
        if keys is None:
            return None
        try:
            return load_key(Path(keys), agent)
        except (KeyFileError, OSError) as exc:
            raise UserError(str(exc)) from None

    return get


@click.command()
@click.argument("recording", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out", required=True, type=click.Path(file_okay=False),
              help="Directory for rerun.json and rerun.csv.")
@click.option("--scenario", "scenario", default=None,
              help="Another scenario (file or shipped name), run at the recorded tick "
                   "(default: the one in the recording).")
@click.option("--reading", type=click.Choice(["recorded", "nominal"]), default="recorded",
              show_default=True,
              help="Which input a tick uses: as received by the controller's tick in the "
                   "run, or each at its own tick (as if nothing had been late).")
@click.option("--keys", type=click.Path(file_okay=False), default=None,
              help="The run's key directory: verify measurements as the node did.")
def rerun(recording: str, out: str, scenario: str | None, reading: str,
          keys: str | None) -> None:
    """Rerun RECORDING's controllers offline on its inputs; alarms and modes vs recorded."""
    from hil.recording.raw import read_raw
    from hil.sim.rerun import rerun as run_rerun
    from hil.sim.rerun import run_facts, write_csv

    rec = read_raw(recording)
    _t0, _duration, tick_hz, _defense, seed = run_facts(rec)
    sc = _scenario(rec, scenario, tick_hz, seed)
    doc = run_rerun(rec, sc, reading, _key_of(keys))
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    summary = {**doc, "agents": [{k: v for k, v in a.items() if k != "rows"}
                                 for a in doc["agents"]]}  # type: ignore[attr-defined]
    (d / "rerun.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_csv(doc, d / "rerun.csv")
    _print(summary)
    click.echo(f"wrote {d / 'rerun.json'} and {d / 'rerun.csv'}")


def _print(summary: dict) -> None:
    from rich.table import Table

    from hil.cli.console import console

    fmt = lambda v, spec="": "-" if v is None else format(v, spec)  # noqa: E731
    t = Table(title=f"rerun of {summary['recording']} ({summary['reading']} inputs, "
                    f"{summary['ticks']} ticks at {summary['tick_hz']:g} Hz)",
              header_style="bold")
    for col in ("agent", "meas used", "first alarm s recorded", "rerun", "mode switches recorded",
                "rerun", "mode agrees", "alarm agrees", "u same"):
        t.add_column(col, justify="right")
    for a in summary["agents"]:
        t.add_row(str(a["agent"]), str(a["measurements"]), fmt(a["recorded_first_alarm_t"], ".3f"),
                  fmt(a["rerun_first_alarm_t"], ".3f"), str(a["recorded_mode_switches"]),
                  str(a["rerun_mode_switches"]), fmt(a["mode_agreement"], ".1%"),
                  fmt(a["alarm_agreement"], ".1%"), fmt(a.get("u_reproduced"), ".1%"))
    console().print(t)
