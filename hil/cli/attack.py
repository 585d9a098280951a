"""``hil attack start|stop|list|forge|jam``: inject, end and list attacks in a live run,
forge sensor measurements (hil.nodes.forgery) to show that the controllers refuse them, and
jam a sensor link (hil.net.jam: drop, delay or replay its measurements for a window).

The command is a Zenoh query on ``hil/<run>/attacker/cmd`` whose JSON payload and reply
are documented in hil.nodes.commands (and README "Inject an attack"). With one live run on
this host, no option is needed; otherwise ``--run ID`` and/or ``--connect EP``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import click
from rich.table import Table

from hil.cli.console import console
from hil.cli.security import given_security, security_options
from hil.errors import UserError


class AttackRefusedError(UserError):
    """The attacker answered with an error (printed as one line, exit 2)."""


def _target(f: Callable[..., None]) -> Callable[..., None]:
    """The options every subcommand shares: which run, and how to print the answer."""
    f = click.option("--run", "run_id", default=None, help="Run id (default: the live run).")(f)
    f = click.option("--connect", multiple=True, metavar="EP",
                     help="Endpoint of the run (default: from the live run's file).")(f)
    f = click.option("--timeout", type=float, default=5.0, show_default=True,
                     help="Seconds to wait for the attacker's answer.")(f)
    f = security_options(f)
    return click.option("--json", "as_json", is_flag=True, help="Print the raw JSON reply.")(f)


def _send(cmd: dict, run_id: str | None, connect: tuple[str, ...], timeout: float,
          as_json: bool) -> dict:
    from hil.runtime.control import command, locate, run_security

    rid, endpoint = locate(run_id, connect)
    rid, reply = command(rid, endpoint, cmd, timeout, given_security() or run_security(rid))
    if as_json:
        click.echo(json.dumps(reply, indent=2))
    if not reply.get("ok"):
        raise AttackRefusedError(f"attacker of run {rid} refused: {reply.get('error')}")
    return reply


def _window(a: dict) -> str:
    stop = a.get("stop_s")
    return f"{a.get('start_s', 0):.3f} s .. " + ("until stopped" if stop is None
                                                  else f"{stop:.3f} s")


@click.group("attack")
def attack() -> None:
    """Inject, stop and list attacks on the actuator hop of a live run."""


@attack.command("start")
@click.option("--agent", type=int, required=True, help="1-based agent to attack.")
@click.option("--kind", type=click.Choice(["sine", "step", "ramp", "random", "decaying"]),
              default="sine", show_default=True)
@click.option("--amplitude", type=float, default=10.0, show_default=True)
@click.option("--frequency", type=float, default=None, help="Hz (sine, decaying).")
@click.option("--omega", type=float, default=None, help="rad/s, instead of --frequency.")
@click.option("--phase", type=float, default=None, help="rad.")
@click.option("--offset", type=float, default=None)
@click.option("--slope", type=float, default=None, help="Ramp slope per second.")
@click.option("--rate", type=float, default=None, help="Decay rate (decaying), 1/s.")
@click.option("--hold", type=float, default=None, help="Hold time of a random attack, s.")
@click.option("--seed", type=int, default=None, help="Seed of a random attack.")
@click.option("--at", "at", type=float, default=None,
              help="Scenario time of the onset, s (default: now).")
@click.option("--duration", type=float, default=None, help="Seconds (default: until stopped).")
@_target
def start(agent: int, kind: str, amplitude: float, frequency: float | None,
          omega: float | None, phase: float | None, offset: float | None, slope: float | None,
          rate: float | None, hold: float | None, seed: int | None, at: float | None,
          duration: float | None, run_id: str | None, connect: tuple[str, ...], timeout: float,
          as_json: bool) -> None:
    """Start an attack now (or --at a scenario time) on one agent's actuator."""
    cmd: dict[str, object] = {"op": "start", "agent": agent, "kind": kind,
                              "amplitude": amplitude}
    optional = {"frequency": frequency, "omega": omega, "phase": phase, "offset": offset,
                "slope": slope, "rate": rate, "hold": hold, "seed": seed, "at": at,
                "duration": duration}
    cmd.update({k: v for k, v in optional.items() if v is not None})
    reply = _send(cmd, run_id, connect, timeout, as_json)
    if not as_json:
        a = reply["attack"]
        console().print(f"started {reply['id']}: {a['kind']} on agent {a['agent']}, amplitude "
                        f"{a['amplitude']:g}, {a['frequency']:g} Hz, {_window(a)} "
                        f"(now t = {reply['t']:.3f} s)")


@attack.command("stop")
@click.option("--id", "attack_id", default=None, help="Attack id (see: hil attack list).")
@click.option("--agent", type=int, default=None, help="Every attack on this agent.")
@click.option("--all", "every", is_flag=True, help="Every attack.")
@_target
def stop(attack_id: str | None, agent: int | None, every: bool, run_id: str | None,
         connect: tuple[str, ...], timeout: float, as_json: bool) -> None:
    """End attacks now (commanded or the scenario's own)."""
    if sum(x is not None and x is not False for x in (attack_id, agent, every)) != 1:
        raise click.UsageError("give exactly one of --id, --agent, --all")
    cmd: dict[str, object] = {"op": "stop"}
    if attack_id is not None:
        cmd["id"] = attack_id
    elif agent is not None:
        cmd["agent"] = agent
    else:
        cmd["all"] = True
    reply = _send(cmd, run_id, connect, timeout, as_json)
    if not as_json:
        ids = reply.get("stopped") or []
        console().print(f"stopped {', '.join(ids) if ids else 'nothing (none active)'} "
                        f"at t = {reply['t']:.3f} s")


@attack.command("forge")
@click.option("--agent", type=int, required=True, help="1-based agent whose sensor link to forge.")
@click.option("--mode", type=click.Choice(["forge", "tamper", "replay", "misroute"]),
              default="forge", show_default=True,
              help="forge: random-key tag; tamper: a captured one with a bit flipped; replay: "
                   "a captured one again; misroute: another agent's on this agent's key.")
@click.option("--duration", type=float, default=1.0, show_default=True, help="Seconds (<= 60).")
@click.option("--rate", type=float, default=20.0, show_default=True,
              help="Messages per second (<= 1000).")
@_target
def forge(agent: int, mode: str, duration: float, rate: float, run_id: str | None,
          connect: tuple[str, ...], timeout: float, as_json: bool) -> None:
    """Put bad measurements on one agent's sensor link: the controller must refuse them all
    (see its rejected_* counters in hil report)."""
    reply = _send({"op": "forge", "agent": agent, "mode": mode, "duration": duration,
                   "rate": rate}, run_id, connect, timeout, as_json)
    if not as_json:
        f = reply["forge"]
        console().print(f"started {reply['id']}: {f['mode']} on agent {f['agent']}'s "
                        f"measurements, {f['rate']:g}/s for {f['duration']:g} s "
                        f"(now t = {reply['t']:.3f} s)")


@attack.command("jam")
@click.option("--agent", type=int, required=True, help="1-based agent whose sensor link to jam.")
@click.option("--mode", type=click.Choice(["drop", "delay", "replay"]), default="drop",
              show_default=True,
              help="drop: every measurement lost; delay: held --delay-ms more; replay: the "
                   "fresh ones lost and old ones replayed (the controller refuses them).")
@click.option("--delay-ms", type=float, default=None, help="Added delay of mode delay, ms.")
@click.option("--duration", type=float, default=1.0, show_default=True, help="Seconds (<= 60).")
@_target
def jam(agent: int, mode: str, delay_ms: float | None, duration: float, run_id: str | None,
        connect: tuple[str, ...], timeout: float, as_json: bool) -> None:
    """Jam one agent's sensor link (gateway -> controller) for a window, from now."""
    if (mode == "delay") != (delay_ms is not None):
        raise click.UsageError("--delay-ms goes with --mode delay, and it needs one")
    cmd: dict[str, object] = {"op": "jam", "agent": agent, "mode": mode, "duration": duration}
    if delay_ms is not None:
        cmd["delay_ms"] = delay_ms
    reply = _send(cmd, run_id, connect, timeout, as_json)
    if not as_json:
        w = reply["jam"]
        extra = f" +{w['delay_ms']:g} ms" if w["mode"] == "delay" else ""
        console().print(f"started {reply['id']}: {w['mode']}{extra} on agent {w['agent']}'s "
                        f"sensor link, {w['start_s']:.3f} s .. {w['stop_s']:.3f} s "
                        f"(now t = {reply['t']:.3f} s)")


@attack.command("list")
@_target
def list_(run_id: str | None, connect: tuple[str, ...], timeout: float, as_json: bool) -> None:
    """List the run's attacks: scenario (s1, ...) and commanded (c1, ...)."""
    reply = _send({"op": "list"}, run_id, connect, timeout, as_json)
    if as_json:
        return
    t = Table(title=f"attacks at t = {reply['t']:.3f} s", header_style="bold")
    for col in ("id", "source", "agent", "kind", "amplitude", "Hz", "window", "active"):
        t.add_column(col)
    for a in reply.get("attacks", []):
        f = a.get("frequency")
        t.add_row(a["id"], a["source"], str(a["agent"]), a["kind"], f"{a['amplitude']:g}",
                  f"{f:g}" if isinstance(f, float) and math.isfinite(f) else "-",
                  _window(a), "[red]yes[/]" if a.get("active") else "no")
    console().print(t)
