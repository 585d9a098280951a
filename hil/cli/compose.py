"""``hil compose SCENARIO -o FILE``: a docker compose file running SCENARIO, one container
per node process plus the router (hil.deploy.compose says what each service does)."""

from __future__ import annotations

import re
from pathlib import Path

import click

from hil.errors import UserError


def default_run_id(name: str) -> str:
    """A valid run id from the scenario's name (run ids allow A-Z a-z 0-9 _ -)."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", name)[:64] or "run"


def _positive(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise click.BadParameter(f"must be positive, got {value}", param_hint=name)


@click.command("compose")
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_file", required=True, type=click.Path(dir_okay=False),
              help="Compose file to write (paths in it are relative to its folder).")
@click.option("--run-id", default=None,
              help="Default run id (overridable with HIL_RUN_ID; default: the scenario's name).")
@click.option("--image", default=None, help="Image of every service (default: hil:latest).")
@click.option("--keys", "keys_dir", default="keys", show_default=True,
              type=click.Path(file_okay=False), help="Key directory on the docker host.")
@click.option("--tick-hz", type=float, default=None,
              help="Run at this tick rate instead of the scenario's tick_hz.")
@click.option("--duration", type=float, default=None, help="Seconds to run (default: scenario).")
@click.option("--context", type=click.Path(file_okay=False, exists=True), default=None,
              help="Build context: the repository root holding docker/Dockerfile (default: "
                   "the checkout around the working directory).")
def compose(scenario: str, out_file: str, run_id: str | None, image: str | None,
            keys_dir: str, tick_hz: float | None, duration: float | None,
            context: str | None) -> None:
    """Write a docker compose file that runs SCENARIO in containers."""
    from hil.deploy.compose import DEFAULT_IMAGE, DOCKERFILE, find_context, generate
    from hil.net.keyexpr import check_run_id
    from hil.scenario import load_scenario

    _positive("--tick-hz", tick_hz)
    _positive("--duration", duration)
    sc = load_scenario(scenario)
    rid = run_id or default_run_id(sc.name)
    try:
        check_run_id(rid)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if context is not None and not (Path(context) / DOCKERFILE).is_file():
        raise UserError(f"--context {context}: no {DOCKERFILE} there (give the repository root)")
    text = generate(sc.path, out_file, rid, image or DEFAULT_IMAGE, keys_dir, tick_hz, duration,
                    context)
    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    click.echo(f"wrote {out}: {sc.n} agents, run id {rid}")
    if context is None and find_context() is None:
        click.echo(f"warning: no {DOCKERFILE} in the working directory or above it, so the "
                   f"file has no build: section; build the image {image or DEFAULT_IMAGE} "
                   f"yourself, or pass --context with the repository root", err=True)
    missing = _unusable_keys(Path(keys_dir), sc.n)
    if missing:
        click.echo(f"warning: {keys_dir} has no usable key for agent(s) {missing}: the "
                   f"gateways and controllers of those agents will not start; run `hil keys "
                   f"gen --agents {sc.n} --dir {keys_dir}` first", err=True)


def _unusable_keys(keys_dir: Path, n: int) -> str:
    """The agents (1..n) whose key file in ``keys_dir`` is missing or unusable, as text."""
    import warnings

    from hil.net.keys import KeyFileError, load_key

    bad = []
    for agent in range(1, n + 1):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a loose file is usable: said at run time
                load_key(keys_dir, agent)
        except (KeyFileError, OSError):
            bad.append(agent)
    if len(bad) == n and n > 2:
        return f"1..{n}"
    return ", ".join(map(str, bad))
