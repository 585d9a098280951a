"""``hil nodes``, ``hil echo KEY`` and ``hil hz KEY``: look at a live run's bus (read only).

With one live run on this host no option is needed; otherwise ``--run ID`` and/or
``--connect EP`` (a compose run or another host), as for ``hil attack``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import click
from rich.table import Table

from hil.cli.console import console
from hil.cli.security import given_security, security_options
from hil.errors import UserError


def _target(f: Callable[..., None]) -> Callable[..., None]:
    f = click.option("--run", "run_id", default=None, help="Run id (default: the live run).")(f)
    f = click.option("--connect", multiple=True, metavar="EP",
                     help="Endpoint of the run (default: from the live run's file).")(f)
    f = security_options(f)
    return click.option("--json", "as_json", is_flag=True, help="JSON instead of text.")(f)


def _session(run_id: str | None, connect: tuple[str, ...]) -> tuple[str, object]:
    from hil.runtime.control import locate, open_client, run_security

    rid, endpoint = locate(run_id, connect)
    if rid is None:
        raise UserError(f"which run at {endpoint}? give --run ID")
    return rid, open_client(endpoint, given_security() or run_security(rid, "observer"))


@click.command()
@_target
@click.option("--wait", "wait_s", type=float, default=1.2, show_default=True,
              help="Seconds to listen for health documents (nodes send one a second).")
def nodes(run_id: str | None, connect: tuple[str, ...], as_json: bool, wait_s: float) -> None:
    """List the run's nodes: alive (liveliness token), kind, agent, pid, scenario time."""
    from hil.net.healthauth import HealthKeyError
    from hil.runtime.inspect import health_verifier, list_nodes
    from hil.runtime.runfile import secrets_dir

    rid, session = _session(run_id, connect)
    try:
        verifier = health_verifier(rid, secrets_dir(rid))
        found = list_nodes(session, rid, wait_s, verifier)
    except HealthKeyError as exc:
        raise UserError(str(exc)) from None
    finally:
        session.close()  # type: ignore[attr-defined]
    if as_json:
        click.echo(json.dumps([n.row() for n in found], indent=2))
        return
    signed = "health verified" if verifier else "health NOT verified: no health key here"
    t = Table(title=f"nodes of run {rid} ({signed})", header_style="bold")
    for col in ("node", "alive", "kind", "agent", "pid", "t s", "cpu s", "forged"):
        t.add_column(col, justify="left" if col in ("node", "kind") else "right")
    for n in found:
        t.add_row(n.name, "yes" if n.alive else "NO", n.kind or "-", str(n.agent or "-"),
                  str(n.pid or "-"), "-" if n.t is None else f"{n.t:.1f}",
                  "-" if n.cpu_s is None else f"{n.cpu_s:.2f}",
                  "-" if n.forged is None else str(n.forged))
    console().print(t)
    if not found:
        console().print(f"no node of run {rid} answered")


def _key_dir(keys: str | None) -> Callable[[int], bytes | None]:
    from hil.net.keys import DEFAULT_DIR, KeyFileError, load_key

    def get(agent: int) -> bytes | None:
        d = Path(keys) if keys else DEFAULT_DIR
        try:
            return load_key(d, agent)
        except (KeyFileError, OSError):
            return None

    return get


@click.command()
@click.argument("key")
@_target
@click.option("-n", "count", type=click.IntRange(min=1), default=None,
              help="Stop after N messages (default: until Ctrl-C or --timeout).")
@click.option("--timeout", type=float, default=None,
              help="Stop after this many seconds.")
@click.option("--keys", type=click.Path(file_okay=False), default=None,
              help="Key directory to verify measurements' tags (default: keys/).")
def echo(key: str, run_id: str | None, connect: tuple[str, ...], as_json: bool,
         count: int | None, timeout: float | None, keys: str | None) -> None:
    """Print a key's messages decoded (KEY: agent/1/meas, agent/*/y, truth/2/x, ...)."""
    from hil.runtime.inspect import describe, full_key, line, verifier_from

    rid, session = _session(run_id, connect)
    verify = verifier_from(_key_dir(keys), rid)
    seen, done = [0], threading.Event()
    lock = threading.Lock()

    def on_sample(sample: object) -> None:
        k = str(sample.key_expr)  # type: ignore[attr-defined]
        with lock:
            for d in describe(k, sample.payload.to_bytes(), verify):  # type: ignore[attr-defined]
                if done.is_set():
                    return
                click.echo(json.dumps(d) if as_json else f"{k}: {line(d)}")
                seen[0] += 1
                if count is not None and seen[0] >= count:
                    done.set()

    sub = session.declare_subscriber(full_key(rid, key), on_sample)  # type: ignore[attr-defined]
    try:
        done.wait(timeout)
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()  # type: ignore[attr-defined]
    if not seen[0]:
        raise UserError(f"no message on {full_key(rid, key)} within {timeout:g} s"
                        if timeout else f"no message on {full_key(rid, key)}")


@click.command()
@click.argument("key")
@_target
@click.option("--window", "window_s", type=click.FloatRange(min=0.1), default=2.0,
              show_default=True, help="Seconds to measure.")
def hz(key: str, run_id: str | None, connect: tuple[str, ...], as_json: bool,
       window_s: float) -> None:
    """Measure a key's message rate, period jitter and sequence gaps over a window."""
    from hil.runtime.inspect import RateMeter, full_key

    rid, session = _session(run_id, connect)
    meter = RateMeter()
    sub = session.declare_subscriber(  # type: ignore[attr-defined]
        full_key(rid, key), lambda s: meter.add(s.payload.to_bytes(), time.time_ns()))
    try:
        time.sleep(window_s)
    finally:
        sub.undeclare()
        session.close()  # type: ignore[attr-defined]
    out = meter.summary(window_s)
    if as_json:
        click.echo(json.dumps(out))
        return
    if not out["messages"]:
        raise UserError(f"no message on {full_key(rid, key)} in {window_s:g} s")
    click.echo(f"{full_key(rid, key)}: {out['messages']} messages in {window_s:g} s, "
               f"{out['rate_hz']:.1f} Hz, period {out.get('period_ms', 0):.2f} ms "
               f"(jitter {out.get('jitter_ms', 0):.2f} ms, longest {out.get('max_gap_ms', 0):.1f}"
               f" ms), {out.get('seq_gaps', 0)} sequence gaps, {out['malformed']} malformed")
