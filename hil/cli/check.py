"""``hil check SCENARIO [--json]``: the paper's assumptions and every derived constant."""

from __future__ import annotations

import json
import sys

import click
from rich.table import Table

from hil.cli.console import console
from hil.core.checks import Finding, design_constants
from hil.nodes.control_loop import network_constants
from hil.report.terminal import compact_table
from hil.scenario.tick import load_for_run
from hil.scenario.verdict import describe, findings

STYLE = {"ok": "green", "warn": "yellow", "fail": "bold red"}


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the findings and constants as JSON.")
@click.option("--tick-hz", type=float, default=None,
              help="Check the scenario at this tick rate (what hil run/sim --tick-hz use).")
def check(scenario: str, as_json: bool, tick_hz: float | None) -> None:
    """Check SCENARIO against the paper's assumptions; exit 1 if one the run relies on fails."""
    sc = load_for_run(scenario, tick_hz)
    found = findings(sc)
    failed = [f for f in found if f.level == "fail"]
    consts = {str(i + 1): design_constants(d) for i, d in enumerate(sc.designs)}
    net = network_constants(sc)
    if as_json:
        click.echo(json.dumps({"scenario": sc.name, "ok": not failed,
                               "findings": [f.__dict__ for f in found],
                               "constants": consts, "network": net}, indent=2))
    else:
        _print(sc, found, consts)
        _print_network(net)
    sys.exit(1 if failed else 0)


def _print_network(net: dict) -> None:
    """The networked controller's constants, each with its derivation (note 16)."""
    con = console()
    con.print(f"networked controller: history {net['horizon_ticks']} ticks ({net['horizon']}); "
              f"command hold {net['command_hold_ticks']} ticks ({net['command_hold']}); "
              f"heartbeat every {net['heartbeat_ticks']} ticks ({net['heartbeat']}); tests "
              f"wait at most {net['deadline_ticks']} ticks for data (settle_s) before the "
              f"detector says degraded; {net['timing_alarm']}", highlight=False)


def _print(sc, findings: list[Finding], consts: dict) -> None:
    con = console()
    con.print(f"[bold]{sc.name}[/]: {sc.n} agents, p = {sc.p}, tick {sc.cfg.tick_hz:g} Hz")
    t = Table(show_header=True, header_style="bold")
    for col in ("agent", "check", "level", "finding"):
        t.add_column(col)
    for f in findings:
        t.add_row("-" if f.agent is None else str(f.agent), f.check,
                  f"[{STYLE[f.level]}]{f.level}[/]", f.message)
    con.print(t)
    c = compact_table("derived constants (exact sampled loop at this tick)")
    for col in ("agent", "||H||", "rho F", "estimator", "rho est", "rho def", "e_max",
                "noise", "arm s", "drift tau ms", "ramp s", "release"):
        c.add_column(col, justify="right", overflow="fold")
    for i, k in consts.items():
        est = k["estimator"] if k["defense_available"] else f"{k['estimator']} (none)"
        if k["estimator"] == "eso" and k["defense_available"]:
            est = f"eso {k['eso']['omega']:.3g} rad/s"
        dr = k["drift"] or {"tau_s": float("nan"), "ramp_delay_s": float("nan")}
        c.add_row(i, f"{k['H_norm']:.4g}", f"{k['observer_radius']:.5f}", est,
                  f"{k['estimation_radius']:.5f}", f"{k['defense_radius']:.5f}",
                  f"{k['e_max']:.3g}", f"{k['noise_bound']:.3g}", f"{k['arm_s']:.3f}",
                  f"{dr['tau_s'] * 1e3:.3g}", f"{dr['ramp_delay_s']:.3g}",
                  f"{k['release_level']:.3g}")
    con.print(c)
    failed = [f for f in findings if f.level == "fail"]
    if failed:
        con.print(f"[bold red]FAIL[/]: {len(failed)} assumption(s) the run relies on do not "
                  "hold: " + describe(failed))
    else:
        warns = sum(f.level == "warn" for f in findings)
        con.print(f"[green]OK[/]: the run's assumptions hold ({warns} warning(s))")
