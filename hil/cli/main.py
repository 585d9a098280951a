"""Entry point of the ``hil`` command: one click group, one module per verb.

Verb modules register themselves by defining a click command named after the module; a
verb whose module is absent is simply not offered. User errors (hil.errors.UserError and
friends) are printed as one line with exit status 2, never a traceback.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import sys

import click

from hil import __version__
from hil.errors import UserError

#: (module under hil.cli, attribute) of every verb, in help order.
VERBS = [("check", "check"), ("sim", "sim"), ("run", "run"), ("attack", "attack"),
         ("report", "report"), ("bench", "bench"), ("keys", "keys"), ("compose", "compose"),
         ("node", "node"), ("inspect", "nodes"), ("inspect", "echo"), ("inspect", "hz"),
         ("scenarios", "scenarios")]


class _Verbs(click.Group):
    """Imports a verb's module only when that verb is used: ``hil attack`` in a live run
    must not wait a second for the report's plotting stack and the checker's scipy."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [attr for mod, attr in VERBS if importlib.util.find_spec(f"hil.cli.{mod}")]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        for mod, attr in VERBS:
            if attr == cmd_name and importlib.util.find_spec(f"hil.cli.{mod}"):
                return getattr(importlib.import_module(f"hil.cli.{mod}"), attr)
        return None

    def resolve_command(self, ctx: click.Context, args: list[str]
                        ) -> tuple[str | None, click.Command | None, list[str]]:
        name = args[0] if args else ""
        if args and self.get_command(ctx, name) is None and not name.startswith("-"):
            near = difflib.get_close_matches(name, self.list_commands(ctx), n=2, cutoff=0.6)
            hint = f" Did you mean {' or '.join(repr(v) for v in near)}?" if near else ""
            raise click.UsageError(f"No such command {name!r}.{hint}", ctx)
        return super().resolve_command(ctx, args)


@click.group(cls=_Verbs, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hil")
def cli() -> None:
    """Passivity-based FDI attack detection on a networked HIL emulator (Zenoh + MCAP)."""


def main(argv: list[str] | None = None) -> None:
    try:
        cli.main(args=argv, prog_name="hil", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("hil: interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except UserError as exc:
        click.echo(f"hil: error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
