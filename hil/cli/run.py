"""``hil run SCENARIO -o DIR``: the networked emulation, one OS process per node over Zenoh."""

from __future__ import annotations

import json
import secrets
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from hil.cli.console import console
from hil.errors import UserError
from hil.net.address import DEFAULT_ADDRESS, check_bindable, parse_address, url
from hil.net.keyexpr import check_run_id
from hil.runtime.forkserver import ForkServer, launch_fork_server

if TYPE_CHECKING:
    from rich.console import Console

    from hil.runtime.supervisor import RunConfig, RunOutcome


def _mode(mode: str | None, secure: bool, tls: bool) -> str:
    """peer by default; client for --secure/--tls, where the router must see every
    message (a direct peer link would bypass its access control and its TLS)."""
    if not (secure or tls):
        return mode or "peer"
    if mode == "peer":
        raise click.BadParameter("--secure and --tls need every message to cross the router: "
                                 "use --mode client (the default with them)",
                                 param_hint="--mode")
    return "client"


def _live_address(address: str | None, kinds: tuple[str, ...]) -> str | None:
    """The URL of ``--foxglove HOST:PORT`` once it is known to be free (None: no live view).
    Checked here so that a port in use is one line now, not a dead recorder later."""
    if address is None:
        return None
    if "recorder" not in kinds:
        raise UserError("--foxglove: the live view is served by the recorder, which this "
                        "host does not run (--only)")
    try:
        host, port = parse_address(address)
        check_bindable(host, port)
    except ValueError as exc:
        raise UserError(f"--foxglove: {exc}") from None
    except OSError as exc:
        raise UserError(f"--foxglove {address}: cannot listen there "
                        f"({exc.strerror or exc})") from None
    return url(host, port)


def default_run_id() -> str:
    return f"r{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Directory for run.mcap, summary.json and logs/.")
@click.option("--duration", type=float, default=None, help="Seconds to run (default: scenario).")
@click.option("--no-attack", is_flag=True, help="Run without the scenario's attacks "
              "(attacks can still be started with hil attack).")
@click.option("--no-defense", is_flag=True, help="Never switch to defense mode.")
@click.option("--run-id", default=None, help="Run id (default: r<date>-<time>-<random>).")
@click.option("--listen", default=None, metavar="EP",
              help="Endpoint of the run's router (default: a free port on 127.0.0.1).")
@click.option("--connect", multiple=True, metavar="EP",
              help="Join an existing router instead of starting one.")
@click.option("--only", default=None, metavar="KINDS",
              help="Start only these node kinds, e.g. plants,gateways (multi-host runs).")
@click.option("--keys", default=None, type=click.Path(file_okay=False),
              help="Key directory (default: keys/ if complete, else per-run keys).")
@click.option("--lead", type=float, default=1.0, show_default=True,
              help="Seconds between the start message and t0.")
@click.option("--tick-hz", type=float, default=None,
              help="Run at this tick rate instead of the scenario's tick_hz.")
@click.option("--spin-us", type=float, default=None,
              help="Plants busy-wait this long before each tick (default 60).")
@click.option("--realtime/--no-realtime", default=True, show_default=True,
              help="Plants and controllers pace under SCHED_FIFO so that they keep time on a "
                   "busy machine (needs CAP_SYS_NICE; without it a node says so in its log "
                   "and paces as a normal process, plants spinning before each tick).")
@click.option("--mode", type=click.Choice(["peer", "client"]), default=None,
              help="Nodes as Zenoh peers (direct links) or clients (every message via the "
                   "router). Default: peer; client with --secure or --tls.")
@click.option("--secure", is_flag=True,
              help="Per-process users and passwords, and the router's access control: only "
                   "gateways put measurements, only controllers u/yhat/status, only the "
                   "attacker hop uc and the true injection, only the recorder reads the "
                   "truth. Implies --mode client.")
@click.option("--tls", "tls_dir", default=None, type=click.Path(file_okay=False),
              metavar="DIR", help="TLS to the router with the CA in DIR (made if absent). "
                                  "Implies --mode client.")
@click.option("--lowlatency", is_flag=True,
              help="Zenoh's lowlatency transport: lower latency, no batching, more CPU.")
@click.option("--foxglove", is_flag=False, flag_value=DEFAULT_ADDRESS, default=None,
              metavar="[HOST:PORT]",
              help=f"Serve the run live to the Foxglove app over its WebSocket protocol "
                   f"(default {DEFAULT_ADDRESS}): the recording's channels, as they arrive.")
@click.option("--fork-server/--no-fork-server", default=True, show_default=True,
              help="Fork the nodes from one interpreter that imported their code once "
                   "(Linux; a start-up of seconds instead of 17 interpreters importing at "
                   "once), or start each as a fresh interpreter.")
def run(scenario: str, out_dir: str, duration: float | None, no_attack: bool,
        no_defense: bool, run_id: str | None, listen: str | None, connect: tuple[str, ...],
        only: str | None, keys: str | None, lead: float, tick_hz: float | None,
        spin_us: float | None, realtime: bool, mode: str | None, secure: bool,
        tls_dir: str | None, lowlatency: bool, foxglove: str | None,
        fork_server: bool) -> None:
    """Run SCENARIO as separate processes over Zenoh; write DIR/run.mcap and summary.json."""
    from hil.runtime.plan import parse_only

    if duration is not None and duration <= 0:
        raise click.BadParameter(f"must be positive, got {duration}", param_hint="--duration")
    if listen and connect:
        raise click.BadParameter("give --listen (start a router) or --connect (join one)",
                                 param_hint="--listen/--connect")
    rid = run_id or default_run_id()
    try:
        check_run_id(rid)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    mode = _mode(mode, secure, tls_dir is not None)
    kinds = parse_only(only)
    live = _live_address(foxglove, kinds)
    out = Path(out_dir)
    # First, before our own imports: the fork server's overlap them.
    forker = _fork_server(scenario, tick_hz, out, fork_server)
    try:
        from hil.runtime.supervisor import RunConfig, Supervisor
        from hil.scenario.tick import load_for_run

        sc = load_for_run(scenario, tick_hz)
        out.mkdir(parents=True, exist_ok=True)
        cfg = RunConfig(sc, out, duration or sc.duration, rid, kinds, attack=not no_attack,
                        defense=not no_defense, listen=listen, connect=connect, keys=keys,
                        lead_s=lead, tick_hz=tick_hz, spin_us=spin_us, realtime=realtime,
                        lowlatency=lowlatency, mode=mode, secure=secure, tls=tls_dir,
                        foxglove=foxglove)
        con = console()
        _say_plan(con, cfg, scenario, live)
        outcome = Supervisor(cfg, con, forker).run()
    finally:
        if forker is not None:  # the Supervisor closed it, unless it never ran
            forker.close()
    if outcome.message:
        click.echo(f"hil run: {outcome.message}", err=True)
    if outcome.recording is not None and outcome.recording.exists() and outcome.start:
        _say_results(con, cfg, outcome)
    if outcome.exit_code:
        sys.exit(outcome.exit_code)


def _say_plan(con: Console, cfg: RunConfig, scenario: str, live: str | None) -> None:
    sc = cfg.sc
    con.print(f"[bold]{sc.name}[/]: run {cfg.run_id}, {sc.n} agents, {cfg.duration:g} s at "
              f"{sc.cfg.tick_hz:g} Hz, nodes: {', '.join(cfg.kinds)}")
    guards = [g for g, on in (("secure (per-process users, router ACL)", cfg.secure),
                              (f"TLS (CA in {cfg.tls})", cfg.tls)) if on]
    if guards:
        con.print(" and ".join(guards) + ": nodes are Zenoh clients of the router "
                  "(--mode client), so that every message crosses it", highlight=False)
    if live:
        con.print(f"live view: {live} (in Foxglove: Open connection -> Foxglove WebSocket -> "
                  f"{live}; a layout for it: hil layout {scenario} -o layout.json)",
                  highlight=False)


def _say_results(con: Console, cfg: RunConfig, outcome: RunOutcome) -> None:
    from hil.cli.tables import detection_table, tests_table
    from hil.report.timing import detector_health_lines, timing_line
    from hil.runtime.results import link_table, summarise, timing_table

    summary = summarise(cfg, outcome)
    (cfg.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    con.print(detection_table(summary))
    if (tt := tests_table(summary)) is not None:
        con.print(tt)
    con.print(timing_table(summary))
    con.print(link_table(summary))
    con.print(timing_line(summary["timing"]), highlight=False)
    for line in detector_health_lines(summary.get("detector_health") or {}):
        con.print(line, highlight=False)
    con.print(f"endpoint {outcome.endpoint}; wrote {outcome.recording} "
              f"({summary['messages']} messages) and {cfg.out_dir / 'summary.json'}")


def _fork_server(scenario: str, tick_hz: float | None, out: Path,
                 wanted: bool) -> ForkServer | None:
    """Launch the fork server before anything else: its imports overlap ours."""
    if not wanted:
        return None
    out.mkdir(parents=True, exist_ok=True)
    return launch_fork_server(scenario, tick_hz, out / "logs")
