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
from hil.nodes.protocol import KINDS


@click.command("node")
@click.argument("kind", type=click.Choice(KINDS))
@click.option("--scenario", "scenario", required=True, type=click.Path(dir_okay=False),
              help="Scenario file (the same file on every host of the run).")
@click.option("--run-id", required=True, help="Run id: the key prefix hil/<run-id>/.")
@click.option("--agent", type=int, default=None, help="1-based agent (plant, gateway, controller).")
@click.option("--connect", multiple=True, required=True, metavar="EP",
              help="Zenoh endpoint of the run's router, e.g. tcp/127.0.0.1:7447 (repeatable).")
@click.option("--listen", multiple=True, metavar="EP",
              help="Endpoint for direct peer links (default: tcp/127.0.0.1:0 on loopback).")
@click.option("--keys", "keys", type=click.Path(file_okay=False), default=None,
              help="Key directory (gateway, controller).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Recording file (recorder).")
@click.option("--no-attack", is_flag=True, help="Attacker: ignore the scenario's attacks.")
@click.option("--no-defense", is_flag=True, help="Controller: never switch to defense mode.")
@click.option("--start-timeout", type=float, default=120.0, show_default=True,
              help="Seconds to wait for the start message.")
@click.option("--tick-hz", type=float, default=None,
              help="Run the scenario at this tick rate instead of its own tick_hz.")
@click.option("--mode", type=click.Choice(["peer", "client"]), default="peer", show_default=True,
              help="Zenoh mode: peer (direct links between nodes) or client (all via the router).")
@click.option("--lowlatency", is_flag=True,
              help="Zenoh's lowlatency transport (no batching); must match the router.")
@click.option("--spin-us", type=float, default=None,
              help="Paced nodes: busy-wait this long before each deadline (default: plant "
                   "60, controller 0).")
@click.option("--realtime", is_flag=True,
              help="Paced nodes: pace under SCHED_FIFO (needs CAP_SYS_NICE) instead of spinning.")
@click.option("--credentials", type=click.Path(dir_okay=False), default=None,
              help="user:password file of this node (secure runs; the router's ACL).")
@click.option("--tls-ca", type=click.Path(dir_okay=False), default=None,
              help="CA certificate of the run's TLS router.")
def node(kind: str, scenario: str, run_id: str, agent: int | None, connect: tuple[str, ...],
         listen: tuple[str, ...], keys: str | None, out: str | None, no_attack: bool,
         no_defense: bool, start_timeout: float, tick_hz: float | None,
         mode: str, lowlatency: bool, spin_us: float | None, realtime: bool,
         credentials: str | None, tls_ca: str | None) -> None:
    """Run one node process of a networked run until the run's end or SIGTERM."""
    from hil.net.keyexpr import check_run_id
    from hil.nodes import node_class
    from hil.nodes.base import NodeArgs, NodeError
    from hil.scenario.tick import load_for_run

    try:
        check_run_id(run_id)
    except ValueError as exc:
        raise NodeError(str(exc)) from None
    sc = load_for_run(scenario, tick_hz)
    sc.designs  # noqa: B018 - design (from the disk cache) before the session opens
    args = NodeArgs(kind, scenario, run_id, agent, connect, listen, keys, out,
                    attack=not no_attack, defense=not no_defense, start_timeout_s=start_timeout,
                    spin_us=spin_us, realtime=realtime, lowlatency=lowlatency, mode=mode,
                    credentials=credentials, tls_ca=tls_ca)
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
