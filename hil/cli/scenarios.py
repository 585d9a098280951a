"""``hil scenarios``: the scenarios that ship with the package, by name."""

from __future__ import annotations

import json

import click
from rich.table import Table

from hil.cli.console import console


@click.group(invoke_without_command=True)
@click.option("--json", "as_json", is_flag=True, help="Name, file and summary as JSON.")
@click.pass_context
def scenarios(ctx: click.Context, as_json: bool) -> None:
    """List the shipped scenarios: any command takes a name in place of a path
    (``hil scenarios gen`` draws new ones)."""
    if ctx.invoked_subcommand is not None:
        return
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


@scenarios.command("gen")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Which scenario of the drawn family (hil.scenario.drawn).")
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="Write the scenario here (default: print it).")
def gen(seed: int, out: str | None) -> None:
    """Draw a scenario where the paper's assumptions hold: strictly passive agents (B = C',
    A + A' < 0, 2-4 states, 1-2 inputs) on a strongly connected digraph, balanced for even
    seeds, with step, ramp, sine and random attacks; every other constant at its default."""
    from pathlib import Path

    from hil.files import write_atomic
    from hil.scenario.drawn import draw

    text = draw(seed)
    if out is None:
        click.echo(text, nl=False)
        return
    try:
        write_atomic(Path(out), text.encode())
    except OSError as exc:
        raise click.ClickException(f"{out}: cannot be written ({exc.strerror})") from None
    click.echo(f"wrote {out} (drawn scenario {seed})")
