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

#: (module under hil.cli, attribute, short help) of every verb, in help order. The short
#: help is written here so that ``hil --help`` imports no verb (1.5 s -> 0.1 s); a test
#: checks that each equals its command's own.
VERBS = [
    ("check", "check",
     "Check SCENARIO against the paper's assumptions; exit 1 if one the run relies on fails."),
    ("sim", "sim",
     "Simulate SCENARIO on a virtual clock; write DIR/run.mcap and DIR/summary.json."),
    ("run", "run",
     "Run SCENARIO as separate processes over Zenoh; write DIR/run.mcap and summary.json."),
    ("attack", "attack", "Inject, stop and list attacks on the actuator hop of a live run."),
    ("report", "report", "Report on RECORDING (an MCAP file of hil sim or hil run): HTML, "
                         "JSON, PNG, terminal."),
    ("bench", "bench",
     "Benchmarks, each figure a ratio against a baseline measured in the same run."),
    ("keys", "keys", "Manage the per-agent HMAC keys that sign sensor measurements."),
    ("compose", "compose", "Write a docker compose file that runs SCENARIO in containers."),
    ("layout", "layout", "Write a Foxglove layout for SCENARIO's run: one tab per agent."),
    ("node", "node", "Run one node process of a networked run until the run's end or SIGTERM."),
    ("inspect", "nodes",
     "List the run's nodes: alive (liveliness token), kind, agent, pid, scenario time."),
    ("inspect", "echo",
     "Print a key's messages decoded (KEY: agent/1/meas, agent/*/y, truth/2/x, ...)."),
    ("inspect", "hz",
     "Measure a key's message rate, period jitter and sequence gaps over a window."),
    ("replay", "replay",
     "Replay RECORDING onto a Zenoh bus: the recorded bytes at their recorded times."),
    ("rerun", "rerun",
     "Rerun RECORDING's controllers offline on its inputs; alarms and modes vs recorded."),
    ("scenarios", "scenarios",
     "List the shipped scenarios: any command takes a name in place of a path "
     "(``hil scenarios gen`` draws new ones)."),
]


class _Verbs(click.Group):
    """Imports a verb's module only when that verb is used: ``hil attack`` in a live run
    must not wait a second for the report's plotting stack and the checker's scipy."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [attr for mod, attr, _ in VERBS if importlib.util.find_spec(f"hil.cli.{mod}")]

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The verbs and their short help, from VERBS: listing them imports none."""
        names = set(self.list_commands(ctx))
        rows = [(attr, short) for _, attr, short in VERBS if attr in names]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        for mod, attr, _ in VERBS:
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
