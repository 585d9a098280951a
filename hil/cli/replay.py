"""``hil replay RUN.mcap``: put a recording back onto a Zenoh bus, at its recorded times,
byte for byte (hil.recording.replay)."""

from __future__ import annotations

import click

from hil.errors import UserError


def _endpoint(run_id: str | None, connect: tuple[str, ...]) -> str:
    """--connect, else the endpoint of the live run on this host (as hil nodes/echo/hz)."""
    from hil.runtime.control import locate

    return locate(run_id, connect)[1]


@click.command()
@click.argument("recording", type=click.Path(dir_okay=False))
@click.option("--speed", type=float, default=1.0, show_default=True,
              help="Time scale: 2 replays twice as fast, 0.5 at half speed.")
@click.option("--only", "only", default=None, metavar="KEYS",
              help="Channels to replay: comma-separated globs on the recorded topics "
                   "(agent/*/meas,agent/1/yhat).")
@click.option("--connect", multiple=True, metavar="EP",
              help="Endpoint of the bus (default: the live run's on this host).")
@click.option("--run-id", "run_id", default=None,
              help="Run id of the keys put on (default: the recorded run's).")
def replay(recording: str, speed: float, only: str | None, connect: tuple[str, ...],
           run_id: str | None) -> None:
    """Replay RECORDING onto a Zenoh bus: the recorded bytes at their recorded times."""
    from hil.net import keyexpr as kx
    from hil.recording.raw import read_raw
    from hil.recording.replay import Publish, messages_per_channel, plan, select
    from hil.runtime.control import open_client, run_security

    if not speed > 0:
        raise UserError(f"--speed must be positive, got {speed:g}")
    rec = read_raw(recording)
    puts = plan(rec, select(rec.channels, only))
    rid = run_id or rec.run_id
    if rid is None:
        raise UserError(f"{recording}: the recording names no run id: give --run-id ID")
    try:
        kx.check_run_id(rid)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    endpoint = _endpoint(run_id, connect)
    session = open_client(endpoint, run_security(rid))
    publish = Publish(session, rid)
    total = sum(p.messages for p in puts)
    cut = " (truncated: what it holds)" if rec.truncated else ""
    click.echo(f"replaying {total} messages of {recording}{cut} onto hil/{rid} at "
               f"{endpoint}, speed {speed:g}", err=True)
    try:
        took = _with_progress(puts, publish, speed, total)
    finally:
        publish.close()
        session.close()  # type: ignore[attr-defined]
    counts = messages_per_channel(puts)
    click.echo(f"published {total} messages ({len(puts)} puts) on {len(counts)} channels in "
               f"{took:.3f} s: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))


def _with_progress(puts: list, publish: object, speed: float, total: int) -> float:
    """The replay under a progress bar (on a terminal; nothing otherwise)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from hil.cli.console import console
    from hil.recording.replay import replay as run_replay

    out = console(stderr=True)
    with Progress("replay", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=out, disable=not out.is_terminal, transient=True) as bar:
        task = bar.add_task("replay", total=total)
        return run_replay(puts, publish, speed,  # type: ignore[arg-type]
                          progress=lambda p: bar.advance(task, p.messages))
