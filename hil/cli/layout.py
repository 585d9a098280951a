"""``hil layout [SCENARIO] -o FILE``: a Foxglove layout for a run's recording or live view
(hil.deploy.foxglove says what each panel shows)."""

from __future__ import annotations

from pathlib import Path

import click

from hil.errors import UserError


@click.command("layout")
@click.argument("scenario", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_file", required=True, type=click.Path(dir_okay=False),
              help="Layout file to write (JSON; Foxglove: Layout -> Import from file).")
@click.option("--agents", type=click.IntRange(1, 1000), default=None,
              help="Without SCENARIO: this many agents, each plotted against every other.")
def layout(scenario: str | None, out_file: str, agents: int | None) -> None:
    """Write a Foxglove layout for SCENARIO's run: one tab per agent."""
    from hil.deploy.foxglove import Agents, agents_of, layout_text

    if (scenario is None) == (agents is None):
        raise UserError("give SCENARIO (its agents and graph) or --agents N, one of them")
    if scenario is not None:
        from hil.scenario import load_scenario
        who = agents_of(load_scenario(scenario))
    else:
        who = Agents.complete(agents or 0)
    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_text(who))
    click.echo(f"wrote {out} ({len(who.ids)} agents; Foxglove: Layout -> Import from file)")
