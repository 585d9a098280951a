"""``hil check SCENARIO [--json]``: the paper's assumptions and every derived constant."""

from __future__ import annotations

import json
import sys

import click
import numpy as np
from rich.table import Table

from hil.cli.console import console
from hil.core.checks import Finding, agent_findings, design_constants, network_findings
from hil.nodes.protocol import load_for_run

STYLE = {"ok": "green", "warn": "yellow", "fail": "bold red"}


def findings_of(sc) -> list[Finding]:
    out = network_findings(sc.models, sc.graph, sc.cfg.control.K)
    for i, (m, d) in enumerate(zip(sc.models, sc.designs, strict=True)):
        out += agent_findings(i + 1, m, d)
    return out


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the findings and constants as JSON.")
@click.option("--tick-hz", type=float, default=None,
              help="Check the scenario at this tick rate (what hil run/sim --tick-hz use).")
def check(scenario: str, as_json: bool, tick_hz: float | None) -> None:
    """Check SCENARIO against the paper's assumptions; exit 1 if one the run relies on fails."""
    sc = load_for_run(scenario, tick_hz)
    findings = findings_of(sc)
    failed = [f for f in findings if f.level == "fail"]
    consts = {str(i + 1): design_constants(d) for i, d in enumerate(sc.designs)}
    if as_json:
        click.echo(json.dumps({"scenario": sc.name, "ok": not failed,
                               "findings": [f.__dict__ for f in findings],
                               "constants": consts}, indent=2))
    else:
        _print(sc, findings, consts)
    sys.exit(1 if failed else 0)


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
    c = Table(title="derived constants", show_header=True, header_style="bold")
    for col in ("agent", "method", "||H||", "alpha", "beta", "gamma", "Phi", "Omega",
                "|e| at event", "tau*sigma", "est. abscissa", "est. radius"):
        c.add_column(col, justify="right")
    for i, k in consts.items():
        c.add_row(i, k["method"], f"{np.linalg.norm(k['H']):.4g}", f"{k['alpha']:.4g}",
                  f"{k['beta']:.4g}", f"{k['gamma']:.4g}", f"{k['Phi']:.4g}",
                  f"{k['Omega']:.4g}", f"{k['e_threshold']:.4g}", f"{k['tau_times_sigma']:.4g}",
                  f"{k['estimator_abscissa']:.4g}", f"{k['estimator_discrete_radius']:.6f}")
    con.print(c)
    failed = [f for f in findings if f.level == "fail"]
    if failed:
        con.print(f"[bold red]FAIL[/]: {len(failed)} assumption(s) the run relies on do not "
                  "hold: " + "; ".join(f"{'agent ' + str(f.agent) + ' ' if f.agent else ''}"
                                       f"{f.check}" for f in failed[:8]))
    else:
        warns = sum(f.level == "warn" for f in findings)
        con.print(f"[green]OK[/]: the run's assumptions hold ({warns} warning(s))")
