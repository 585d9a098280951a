"""``hil node KIND ...``: one process of a networked run (normally started by ``hil run``).

    hil node plant --scenario S --run-id R --agent 3 --connect tcp/127.0.0.1:7447
    hil node gateway|controller ... --agent I --keys keys/
    hil node attacker ... [--no-attack]
    hil node recorder ... --out run.mcap

The supervisor starts nodes as ``python -m hil.cli.node KIND ...`` (same options): that
entry imports only what a node needs, not every verb of ``hil`` (about 1 s less per process,
and a run starts 17 of them on two cores).
"""

from __future__ import annotations

import sys

import click

from hil.errors import UserError
from hil.nodes.options import NodeArgs, click_options


@click.command("node")
@click_options
def node(kind: str, **params: object) -> None:
    """Run one node process of a networked run until the run's end or SIGTERM."""
    from hil.net.keyexpr import check_run_id
    from hil.nodes import node_class
    from hil.nodes.base import NodeError
    from hil.scenario.tick import load_for_run

    args = NodeArgs.from_params(kind, params)
    try:
        check_run_id(args.run_id)
    except ValueError as exc:
        raise NodeError(str(exc)) from None
    sc = load_for_run(args.scenario, args.tick_hz)
    sc.designs  # noqa: B018 - design (from the disk cache) before the session opens
    sys.exit(node_class(kind)(args, sc).run())


def main(argv: list[str] | None = None) -> None:
    """``python -m hil.cli.node``: the node verb alone, with hil's one-line errors."""
    try:
        node.main(args=argv, prog_name="hil node", standalone_mode=False)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except UserError as exc:
        click.echo(f"hil node: error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        sys.exit(130)


if __name__ == "__main__":
    main()
