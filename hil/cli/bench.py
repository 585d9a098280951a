"""``hil bench [sim|bus|crypto|record|capacity|all] [--json FILE] [--markdown FILE] [--quick]``.

Prints one table per suite as it completes (a full run takes minutes, so results show up as
they come) and, with --json, writes every row with the machine it ran on. The exit status
says whether the benchmark ran, not whether targets were met: the targets are reported, and
CI only checks that the command works (tests/bench). Each suite's title carries the load
average after it ran: on a shared machine, that is what explains a bad run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click
from rich.table import Table

from hil.cli.console import console


def _table(suite: str, rows: list, seconds: float, load: float) -> Table:
    from hil.bench.common import fmt

    t = Table(title=f"hil bench {suite} ({seconds:.0f} s, load average {load:.1f})",
              header_style="bold", title_justify="left")
    for col, just in (("case", "left"), ("unit", "left"), ("ours", "right"),
                      ("baseline", "right"), ("ratio", "right"), ("target", "left"),
                      ("meets?", "center"), ("baseline is / note", "left")):
        t.add_column(col, justify=just, overflow="fold")  # type: ignore[arg-type]
    for r in rows:
        meets = {True: "[green]yes[/]", False: "[red]NO[/]", None: "-"}[r.meets]
        tgt = r.target.label(r.unit) if r.target else "-"
        note = "; ".join(x for x in (r.baseline_name, r.note) if x)
        t.add_row(r.case, f"{r.unit} ({'↑' if r.better == 'higher' else '↓'})", fmt(r.ours),
                  fmt(r.baseline), fmt(r.ratio), tgt, meets, note)
    return t


@click.command()
@click.argument("suite", default="all",
                type=click.Choice(["all", "sim", "crypto", "record", "bus", "capacity"]))
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None,
              help="Also write every row, with the machine and the date, to FILE.")
@click.option("--markdown", "md_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the tables as a Markdown section (for README.md) to FILE.")
@click.option("--quick", is_flag=True,
              help="Small sizes and short loops (well under a minute): a smoke test.")
def bench(suite: str, json_path: str | None, md_path: str | None, quick: bool) -> None:
    """Benchmarks, each figure a ratio against a baseline measured in the same run."""
    from hil.bench.common import SUITES, load_average, machine, run_suite, to_markdown

    con = console()
    info = machine()
    con.print(f"hil bench {suite}{' --quick' if quick else ''} on {info['nproc']} x "
              f"{info['cpu']}, Python {info['python']}, {info['date']}")
    names = list(SUITES) if suite == "all" else [suite]
    out: dict[str, object] = {"machine": info, "quick": quick, "suites": {}, "rows": []}
    rows_json: list[dict[str, object]] = []
    for name in names:
        t0 = time.perf_counter()
        with con.status(f"running {name} ..."):
            rows = run_suite(name, quick)
        seconds = time.perf_counter() - t0
        load = load_average()
        con.print(_table(name, rows, seconds, load))
        out["suites"][name] = {  # type: ignore[index]
            "seconds": seconds, "rows": len(rows), "loadavg_1min": load}
        rows_json += [r.to_json() for r in rows]
        out["rows"] = rows_json
        if json_path:  # rewrite after each suite: a long run interrupted keeps what it did
            Path(json_path).write_text(json.dumps(out, indent=2, default=str) + "\n")
    if md_path:
        Path(md_path).write_text(to_markdown(out), encoding="utf-8")
    for path in (p for p in (json_path, md_path) if p):
        con.print(f"wrote {path}")
