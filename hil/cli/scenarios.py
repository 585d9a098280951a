"""``hil scenarios``: the scenarios that ship with the package, by name."""

from __future__ import annotations

import json

import click
from rich.table import Table

from hil.cli.console import console


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Name, file and summary as JSON.")
def scenarios(as_json: bool) -> None:
    """List the shipped scenarios: any command takes a name in place of a path."""
    from hil.scenario import shipped

    rows = [(n, shipped.find(n)) for n in shipped.names()]
    if as_json:
        click.echo(json.dumps([{"name": n, "path": str(p), "summary": shipped.summary(p)}
                               for n, p in rows if p is not None], indent=2))
        return
    t = Table(title="shipped scenarios (hil sim NAME, hil run NAME, hil check NAME)",
              header_style="bold")
    t.add_column("name", no_wrap=True)
    t.add_column("what", overflow="fold")
    for n, p in rows:
        if p is not None:
            t.add_row(n, shipped.summary(p))
    console().print(t)
