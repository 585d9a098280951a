"""``hil keys``: make the per-agent HMAC key files (format: hil.net.keys, keys/README.md)."""

from __future__ import annotations

from pathlib import Path

import click

from hil.net import keys as keyfiles

EXIT_USAGE = 2


def _fail(message: str) -> None:
    """One line on stderr and exit code 2: no traceback for an expected failure."""
    click.echo(f"error: {message}", err=True)
    raise click.exceptions.Exit(EXIT_USAGE)


@click.group("keys")
def keys() -> None:
    """Manage the per-agent HMAC keys that sign sensor measurements."""


@keys.command("gen")
@click.option("--agents", "n", type=int, required=True, help="Number of agents (keys 1..N).")
@click.option("--dir", "directory", type=click.Path(file_okay=False, path_type=Path),
              default=keyfiles.DEFAULT_DIR, show_default=True, help="Key directory.")
@click.option("--force", is_flag=True, help="Overwrite existing key files.")
def gen(n: int, directory: Path, force: bool) -> None:
    """Write agent-1.key .. agent-N.key (32 random bytes as hex, mode 0600)."""
    if n < 1:
        _fail(f"--agents must be at least 1, got {n}")
    try:
        paths = keyfiles.generate(directory, n, overwrite=force)
    except keyfiles.KeyFileExistsError as e:
        _fail(f"{e}; use --force to replace them")
    except keyfiles.KeyFileError as e:
        _fail(str(e))
    for p in paths:
        click.echo(f"wrote {p} (mode 0600)")


@keys.command("health")
@click.option("--dir", "directory", type=click.Path(file_okay=False, path_type=Path),
              default=keyfiles.DEFAULT_DIR, show_default=True, help="Key directory.")
def health(directory: Path) -> None:
    """Write a fresh health.key (replacing it): the run health key that a compose run or a
    run split across hosts shares (HIL_HEALTH_KEY_FILE names it; hil.net.healthauth)."""
    from hil.net.healthauth import make_key

    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        path = make_key(directory)
    except OSError as e:
        _fail(f"{e.filename or directory}: cannot write the health key: {e.strerror}")
    click.echo(f"wrote {path} (mode 0600)")
