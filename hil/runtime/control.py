"""Talking to a live run from outside: find it, and query its attacker (``hil attack``).

A command is one Zenoh query on ``hil/<run>/attacker/cmd`` with a JSON payload; the
attacker answers with one JSON reply (hil.nodes.commands documents both). Any Zenoh client
can do the same; this module is what the CLI uses.
"""

from __future__ import annotations

import json

import zenoh

from hil.errors import UserError
from hil.net import keyexpr as kx
from hil.net.session import Security, make_config
from hil.runtime import runfile

DEFAULT_TIMEOUT_S = 5.0


class ControlError(UserError):
    """No run to talk to, or no answer: one line."""


def zenoh_reason(exc: Exception) -> str:
    """A Zenoh error without the Rust source location it carries."""
    return str(exc).split(" at /")[0].strip()


def open_client(endpoint: str, security: Security | None = None) -> zenoh.Session:
    """A client session; ``security``: the credentials and CA of a secure or TLS run."""
    try:
        return zenoh.open(make_config("client", connect=[endpoint], lowlatency=False,
                                      security=security))
    except (zenoh.ZError, ValueError) as exc:
        raise ControlError(f"cannot connect to {endpoint}: {zenoh_reason(exc)}") from None


def locate(run_id: str | None, connect: tuple[str, ...]) -> tuple[str | None, str]:
    """(run id or None, endpoint) from the options, else from the one live run file."""
    if connect:
        if run_id is None:
            known = [r for r in runfile.live_runs() if r.endpoint in connect]
            if len(known) == 1:
                return known[0].run_id, connect[0]
        return run_id, connect[0]
    runs = runfile.live_runs()
    if run_id is not None:
        runs = [r for r in runs if r.run_id == run_id]
    if not runs:
        what = f"run {run_id}" if run_id else "live run"
        raise ControlError(f"no {what} found on this host (runs announce themselves in "
                           f"{runfile.runtime_dir()}); give --connect EP [--run ID]")
    if len(runs) > 1:
        raise ControlError("several live runs: choose one with --run ("
                           + ", ".join(f"{r.run_id} at {r.endpoint}" for r in runs) + ")")
    return runs[0].run_id, runs[0].endpoint


def _replies(session: zenoh.Session, key: str, payload: bytes,
             timeout: float) -> list[tuple[str, dict]]:
    out = []
    for r in session.get(key, payload=payload, timeout=timeout):
        if r.ok is None:
            continue
        try:
            doc = json.loads(r.ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(doc, dict):
            out.append((str(r.ok.key_expr), doc))
    return out


def command(run_id: str | None, endpoint: str, cmd: dict,
            timeout: float = DEFAULT_TIMEOUT_S,
            security: Security | None = None) -> tuple[str, dict]:
    """Send one command; returns (run id, the attacker's reply)."""
    session = open_client(endpoint, security)
    try:
        key = kx.attacker_cmd(run_id) if run_id else f"{kx.ROOT}/*/attacker/cmd"
        if run_id is None:  # find the run whose attacker answers, without side effects
            found = _replies(session, key, json.dumps({"op": "list"}).encode(), timeout)
            runs = sorted({kx.parse(k).run_id for k, _ in found})
            if len(runs) != 1:
                raise ControlError(f"{'no' if not runs else len(runs)} attacker(s) answered "
                                   f"at {endpoint}" + (": choose one with --run ("
                                                       + ", ".join(runs) + ")" if runs else ""))
            run_id, key = runs[0], kx.attacker_cmd(runs[0])
        replies = _replies(session, key, json.dumps(cmd).encode(), timeout)
    finally:
        session.close()
    if not replies:
        raise ControlError(f"no attacker answered on {key} at {endpoint} within {timeout:g} s")
    return run_id, replies[0][1]


def run_security(run_id: str | None, user: str = "cli") -> Security | None:
    """A secure run's ``user`` (``cli``: the only one its router lets query the attacker;
    ``observer``: reads the bus, for hil nodes/echo/hz) and a TLS run's CA, from the run's
    secrets directory on this host (None: a plain run)."""
    from hil.net.acl import CredentialsError, RunSecrets
    from hil.runtime.runfile import secrets_dir

    if run_id is None:
        return None
    try:
        return RunSecrets(secrets_dir(run_id)).security(user)
    except CredentialsError as exc:
        raise UserError(str(exc)) from None
