"""``hil bench [sim|bus|crypto|record|capacity|all] [--json FILE] [--markdown FILE] [--quick]``,
and ``hil bench soak [--minutes N] [-o DIR]`` (a long run under faults; never part of all).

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
from hil.errors import UserError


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
                type=click.Choice(["all", "sim", "crypto", "record", "bus", "capacity", "soak",
                                   "drawn"]))
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None,
              help="Also write every row, with the machine and the date, to FILE.")
@click.option("--markdown", "md_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the tables as a Markdown section (for README.md) to FILE.")
@click.option("--quick", is_flag=True,
              help="Small sizes and short loops (well under a minute): a smoke test.")
@click.option("--minutes", type=click.FloatRange(min=0.5), default=1.0, show_default=True,
              help="soak: how long the run lasts.")
@click.option("--tick-hz", type=click.FloatRange(min=10, max=2000), default=100.0,
              show_default=True, help="soak: the run's tick.")
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default="out/soak",
              show_default=True, help="soak: where the run and soak.json go.")
def bench(suite: str, json_path: str | None, md_path: str | None, quick: bool,
          minutes: float, tick_hz: float, out_dir: str) -> None:
    """Benchmarks, each figure a ratio against a baseline measured in the same run."""
    from hil.bench.common import SUITES, load_average, machine, run_suite, to_markdown

    con = console()
    if suite == "soak":
        _soak(minutes, tick_hz, Path(out_dir))
        return
    if suite == "drawn":
        _drawn(quick, json_path, md_path)
        return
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


def _drawn(quick: bool, json_path: str | None, md_path: str | None) -> None:
    """20 drawn scenarios x 10 seeds at 1 kHz and 200 Hz (--quick: 4 x 3 at 1 kHz)."""
    from hil.bench.common import machine
    from hil.bench.drawn import sweep_drawn
    from hil.cli.tables import overview_table
    from hil.sim.sweep import overview_markdown

    con = console()
    scen, seeds = (list(range(4)), list(range(3))) if quick else (list(range(20)),
                                                                  list(range(10)))
    ticks = [1000.0] if quick else [1000.0, 200.0]
    info = machine()
    con.print(f"hil bench drawn: {len(scen)} drawn scenarios x {len(seeds)} seeds at "
              f"{', '.join(f'{t:g}' for t in ticks)} Hz on {info['nproc']} x {info['cpu']}")
    rows: list[dict] = []
    t0 = time.perf_counter()
    with con.status("sweeping ...") as status:
        def progress(r: dict) -> None:
            rows.append(r)
            status.update(f"swept drawn {r['scenario']} at {r['tick_hz']:g} Hz "
                          f"({len(rows)}/{len(scen) * len(ticks)}, "
                          f"{time.perf_counter() - t0:.0f} s)")
            if json_path:  # a long sweep interrupted keeps what it did
                Path(json_path).write_text(json.dumps({"machine": info, "rows": rows},
                                                      indent=2, default=str) + "\n")
        sweep_drawn(scen, seeds, ticks, progress)
    con.print(overview_table(rows, "drawn scenarios (hil scenarios gen --seed N), "
                                   "hil sim --seeds"))
    if md_path:
        Path(md_path).write_text(overview_markdown(rows), encoding="utf-8")
    for path in (p for p in (json_path, md_path) if p):
        con.print(f"wrote {path}")


def _soak(minutes: float, tick_hz: float, out: Path) -> None:
    from hil.bench.soak import SoakPlan, report, rss_rows, run_soak
    from hil.scenario.shipped import find

    con = console()
    scenario = find("paper_case_a")
    if scenario is None:
        raise UserError("the shipped scenario paper_case_a is missing from this install")
    t0 = time.perf_counter()
    ev, summary, rec = run_soak(SoakPlan(minutes, tick_hz), out, scenario, say=con.print)
    doc = report(ev, summary, rec, out)
    con.print(_table("soak: memory", rss_rows(ev), time.perf_counter() - t0, 0.0))
    t = Table(title="soak: links (sent by the nodes' health, recorded in the file)",
              header_style="bold", title_justify="left")
    cols = ("key", "sent", "recorded", "accepted", "missing", "lost")
    for col in cols:
        t.add_column(col, justify="left" if col == "key" else "right")
    for r in doc["links"]:
        t.add_row(*(str(r.get(c, "-") if r.get(c) is not None else "-") for c in cols))
    con.print(t)
    a = doc["attacks"]
    con.print(f"attacks: {a['commanded']} commanded ({a['accepted']} accepted), "
              f"{a['windows']} windows, {a['detected']} detected, {a['missed']} missed")
    con.print(f"kills: {len(doc['kills'])}; restarts: {doc['restarts']}; fuzzed payloads: "
              f"{doc['fuzzed']}; recording truncated: {doc['recording_truncated']}")
    con.print("real time per minute (worst node, share of its deadlines missed): " + ", ".join(
        f"{m['minute']}: {m['worst']} {100 * m['miss_ratio']:.2f}%" for m in doc["minutes"]))
    con.print(f"wrote {out / 'soak.json'}")
