"""``hil report RUN.mcap``: detection, latency, jitter, the paper's figures and claims.

Everything is recomputed from the recording (its scenario included), so a report can be
made on another machine, long after the run, from the one file.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console

from hil.cli.console import console
from hil.cli.tables import detection_table, rich_table, tests_table
from hil.report import tables
from hil.report.analysis import Analysis, analyse
from hil.report.compare import compare
from hil.report.document import document, num
from hil.report.figures import Rendered, render
from hil.report.html import page
from hil.report.timing import timing_line


def default_out_dir(recording: str) -> Path:
    """``<stem>_report/`` next to the recording."""
    p = Path(recording)
    return p.with_name(f"{p.stem}_report")


def _pair(a: Analysis, b: Analysis) -> None:
    """Give the run with defense the other's spread, for the 'defense_helps' claim."""
    if a.summary["defense"] and not b.summary["defense"]:
        a.with_reference(b.summary["output_spread"])
    elif b.summary["defense"] and not a.summary["defense"]:
        b.with_reference(a.summary["output_spread"])


def write(out: Path, doc: dict, html: str, figures: list[Rendered]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for f in figures:
        (out / f.filename).write_bytes(f.png)
    (out / "report.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "report.html").write_text(html, encoding="utf-8")


def print_summary(con: Console, a: Analysis, cmp: dict | None) -> None:
    for n in a.notes:
        con.print(f"[yellow]note:[/] {n}")
    con.print(detection_table(a.summary))
    if (tt := tests_table(a.summary)) is not None:
        con.print(tt)
    con.print(rich_table(tables.claims(a)))
    if a.auth.get("agents"):
        con.print(rich_table(tables.authentication(a)))
    if a.latency["zero_by_construction"]:
        n = sum(r["count"] for r in a.latency["links"])
        e2e = a.latency["end_to_end"]["ticks"].get("max_ticks")
        con.print(f"latency: zero by construction (simulated run: all {n:,} link messages have "
                  f"log_time = publish_time); end to end at most {num(e2e)} ticks")
    else:
        con.print(rich_table(tables.latency(a)))
        impaired = tables.impairments(a)
        if impaired is not None:
            con.print(rich_table(impaired))
        con.print(rich_table(tables.end_to_end(a)))
        offset = tables.clock_offset(a)
        if offset is not None:
            con.print(rich_table(offset))
    if a.jitter["nodes"]:
        con.print(rich_table(tables.jitter(a)))
    if a.jitter.get("real_time"):
        con.print(timing_line(a.jitter["real_time"]), highlight=False)
    plant = tables.plant_lateness(a)
    if plant is not None:
        con.print(rich_table(plant))
    if cmp is not None:
        con.print(f"this run: {cmp['this']}\nother run: {cmp['other']}")
        for n in cmp["notes"]:
            con.print(f"[yellow]note:[/] {n}")
        for t in tables.comparison(cmp):
            con.print(rich_table(t) if t.rows else f"{t.title}: {t.note}")


@click.command()
@click.argument("recording", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Directory for report.html, report.json and the PNG figures "
                   "[default: <stem>_report/ next to the recording].")
@click.option("--json", "as_json", is_flag=True,
              help="Print report.json to stdout instead of the terminal summary.")
@click.option("--against", type=click.Path(dir_okay=False), default=None,
              help="A second recording to compare with (e.g. the simulation of the same "
                   "scenario and seed, or the same run without defense).")
def report(recording: str, out_dir: str | None, as_json: bool, against: str | None) -> None:
    """Report on RECORDING (an MCAP file of hil sim or hil run): HTML, JSON, PNG, terminal."""
    con = console(stderr=as_json)
    with con.status(f"reading {recording}"):
        a = analyse(recording)
        b = analyse(against) if against else None
    cmp = None
    if b is not None:
        _pair(a, b)
        cmp = compare(a, b)
    with con.status("drawing figures"):
        figures = render(a, b)
    doc = document(a, figures, cmp)
    out = Path(out_dir) if out_dir else default_out_dir(recording)
    write(out, doc, page(a, figures, cmp), figures)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    print_summary(con, a, cmp)
    r = a.recording
    con.print(f"read {r['messages']:,} messages ({r['recovered_span_s']:.3f} s"
              + (", truncated" if r["truncated"] else "") + f"); wrote {out / 'report.html'}, "
              f"{out / 'report.json'} and {len(figures)} figures")
