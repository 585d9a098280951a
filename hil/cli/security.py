"""``--credentials`` and ``--tls-ca``: how a command reaches a secure or TLS run on another
host (on this host the run's secrets directory is found by run id; hil.runtime.control)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import click

from hil.errors import UserError
from hil.net.session import Security


def security_options(f: Callable[..., None]) -> Callable[..., None]:
    """Add --credentials and --tls-ca to a command (read back with ``given_security``)."""
    f = click.option("--credentials", type=click.Path(dir_okay=False), default=None,
                     expose_value=False, callback=_remember,
                     help="user:password file of the run's cli user (a secure run on "
                          "another host; default: the run's secrets on this host).")(f)
    return click.option("--tls-ca", type=click.Path(dir_okay=False), default=None,
                        expose_value=False, callback=_remember,
                        help="CA certificate of a TLS run's router (another host).")(f)


def _remember(ctx: click.Context, param: click.Parameter, value: str | None) -> None:
    """Keep the options for ``given_security``, without a parameter in every command."""
    ctx.meta[f"hil.security.{param.name}"] = value


def given_security() -> Security | None:
    """The client side from --credentials / --tls-ca, None when neither was given."""
    from hil.net.acl import CredentialsError, client_security

    meta = click.get_current_context().meta
    cred, ca = meta.get("hil.security.credentials"), meta.get("hil.security.tls_ca")
    try:
        security = client_security(cred, ca)
    except CredentialsError as exc:
        raise UserError(str(exc)) from None
    if ca is not None and not Path(ca).is_file():
        raise UserError(f"--tls-ca {ca}: no such file")
    return security
