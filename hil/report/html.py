"""report.html: one self-contained page (inline CSS, figures as inline SVG).

The page references nothing outside itself: no scripts, fonts, style sheets or links, so it
can be mailed, archived and opened offline. Every text is escaped. Figures are vector (the
browser zooms them without blur; hil.report.canvas keeps them small); the PNGs next to the
page are the same drawings, for pasting. The page fits a window 800 px wide: a table wider
than the page scrolls sideways inside its own box, the page itself never does.
"""

from __future__ import annotations

from html import escape
from pathlib import Path

from hil import __version__
from hil.report import tables
from hil.report.analysis import Analysis
from hil.report.document import num
from hil.report.figures import Rendered
from hil.report.tables import TEXT_COLUMNS, TableData
from hil.report.timing import timing_line

CSS = """
:root { --ink:#1b1f24; --mute:#5b6470; --line:#d8dde3; --bg:#ffffff; --band:#f5f7f9;
        --ok:#1a7f37; --bad:#b42318; --na:#8a6d00; }
* { box-sizing:border-box; }
body { margin:0; background:var(--bg); color:var(--ink);
       font:14px/1.45 "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; }
main { max-width:1120px; margin:0 auto; padding:28px 32px 48px; }
h1 { font-size:24px; margin:0 0 4px; }
h2 { font-size:18px; margin:34px 0 10px; padding-bottom:4px; border-bottom:2px solid var(--ink); }
h3 { font-size:15px; margin:22px 0 6px; }
p.sub { color:var(--mute); margin:0 0 14px; }
dl.facts { display:grid; grid-template-columns:repeat(auto-fill, minmax(190px, 1fr));
           gap:4px 18px; margin:12px 0;
           padding:10px 14px; background:var(--band); border:1px solid var(--line); }
dl.facts div { display:flex; gap:6px; } dl.facts dt { color:var(--mute); white-space:nowrap; }
dl.facts dd { margin:0; overflow-wrap:anywhere; }
.note { border-left:4px solid var(--na); background:#fff8e1; padding:8px 12px; margin:10px 0; }
.keys { display:flex; flex-wrap:wrap; gap:10px; margin:14px 0; }
.key { flex:1 1 160px; border:1px solid var(--line); padding:8px 12px; }
.key b { display:block; font-size:20px; } .key span { color:var(--mute); font-size:12px; }
.scroll { overflow-x:auto; max-width:100%; margin:6px 0; }
table { border-collapse:collapse; width:100%; font-size:12.5px; }
th, td { border-bottom:1px solid var(--line); padding:4px 7px; text-align:right;
         vertical-align:top; }
th { background:var(--band); font-weight:600; border-bottom:2px solid var(--ink); }
th.group { text-align:center; border-bottom:1px solid var(--line); }
td.sep, th.sep { border-left:1px solid var(--line); }
td:first-child, th:first-child, .text { text-align:left; }
tr:nth-child(even) td { background:#fbfcfd; }
td.ok { color:var(--ok); font-weight:600; } td.bad { color:var(--bad); font-weight:600; }
td.na { color:var(--na); } td.ok, td.bad, td.na { white-space:nowrap; }
p.tnote, figcaption { color:var(--mute); font-size:12.5px; margin:4px 0 0; }
figure { margin:18px 0 26px; } figure svg { width:100%; height:auto; display:block;
         border:1px solid var(--line); }
p, figcaption, .note, h1, h3 { overflow-wrap:break-word; }
figcaption b { color:var(--ink); }
nav { font-size:13px; margin:8px 0; } nav a { color:var(--ink); margin-right:14px; }
footer { margin-top:40px; color:var(--mute); font-size:12px; border-top:1px solid var(--line);
         padding-top:8px; }
@media (max-width:900px) { main { padding:18px 14px 32px; } table { font-size:12px; }
                           th, td { padding:3px 4px; } }
@media print { main { max-width:none; padding:0; } h2 { break-after:avoid; }
               figure, table { break-inside:avoid; } }
"""

SECTIONS = (("detection", "Detection"), ("authentication", "Authentication"),
            ("claims", "Claims"), ("figures", "Figures"), ("latency", "Latency"),
            ("jitter", "Jitter"), ("comparison", "Comparison"))

def table_html(t: TableData) -> str:
    if not t.rows:
        note = f'<p class="tnote">{escape(t.note)}</p>' if t.note else "<p>Nothing to show.</p>"
        return f"<h3>{escape(t.title)}</h3>{note}"
    text = [h in TEXT_COLUMNS for h in t.headers]
    head = "".join(f'<th{" class=text" if x else ""}>{escape(h)}</th>'
                   for h, x in zip(t.headers, text, strict=True))
    if t.groups:
        head = "".join(f'<th colspan="{span}" class="group">{escape(g)}</th>'
                       for g, span in t.groups) + "</tr><tr>" + head
    seps = t.group_starts() - {0}
    body = []
    for k, r in enumerate(t.rows):
        cells = []
        for c, v in enumerate(r):
            cls = [t.status[k]] if t.headers[c] == "verdict" and k in t.status else []
            if text[c]:
                cls.append("text")
            if c in seps:
                cls.append("sep")
            attr = f' class="{" ".join(cls)}"' if cls else ""
            cells.append(f"<td{attr}>{escape(v)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f'<p class="tnote">{escape(t.note)}</p>' if t.note else ""
    return (f'<h3>{escape(t.title)}</h3><div class="scroll"><table><thead><tr>{head}</tr>'
            f"</thead><tbody>{''.join(body)}</tbody></table></div>{note}")


def figure_html(f: Rendered, number: int) -> str:
    svg = f.svg.replace("<svg", f'<svg role="img" aria-label="{escape(f.title)}"', 1)
    return (f'<figure id="fig-{escape(f.name)}">{svg}<figcaption><b>Figure {number}. '
            f"{escape(f.title)}.</b> {escape(f.caption)}</figcaption></figure>")


def _facts(a: Analysis) -> str:
    s, r = a.summary, a.recording
    span = f"{r['recovered_span_s']:.3f} s"
    if r["expected_duration_s"]:
        span += f" of {r['expected_duration_s']:g} s"
    items = [("mode", s["mode"]), ("seed", num(s["seed"])), ("tick", f"{s['tick_hz']:g} Hz"),
             ("defense", num(s["defense"])), ("detector", s["detector"]["form"]),
             ("agents", str(len(s["agents"]))), ("recorded", span),
             ("messages", f"{r['messages']:,}"), ("truncated", num(r["truncated"])),
             ("undecodable", str(r["undecodable"])), ("file", Path(a.path).name),
             ("size", f"{r['bytes'] / 1e6:.1f} MB")]
    if s.get("run_id"):
        items.append(("run id", str(s["run_id"])))
    cells = "".join(f"<div><dt>{escape(k)}</dt><dd>{escape(v)}</dd></div>" for k, v in items)
    return f'<dl class="facts">{cells}</dl>'


def _key_figures(a: Analysis) -> str:
    """The handful of numbers a reader looks for first."""
    rows = a.summary["agents"]
    attacked = [r for r in rows if r["attacked"]]
    delays = [r["detection_delay_s"] for r in attacked if r["detection_delay_s"] is not None]
    held = [c for c in a.summary["claims"] if c["holds"]]
    spread = a.summary["output_spread"].get("during_attack") or {}
    e2e = a.latency["end_to_end"]["ticks"]
    items = [
        (f"{len(delays)} / {len(attacked)}", "attacked agents detected"),
        (num(max(delays) * 1e3 if delays else None, "{:.0f}") + " ms", "worst detection delay"),
        (str(sum(r["false_alarms"] for r in rows)), "false alarms"),
        (f"{len(held)} / {len(a.summary['claims'])}", "claims hold"),
        (num(spread.get("max"), "{:.3g}"), "max output spread under attack"),
        ("zero (sim)" if a.latency["zero_by_construction"] else
         num(e2e.get("p50_ticks"), "{:.0f}") + " ticks", "end-to-end delay p50"),
    ]
    return '<div class="keys">' + "".join(
        f"<div class=\"key\"><b>{escape(v)}</b><span>{escape(k)}</span></div>"
        for v, k in items) + "</div>"


def _section(anchor: str, title: str, body: str) -> str:
    return f'<section id="{anchor}"><h2>{escape(title)}</h2>{body}</section>'


def _tables(*ts: TableData | None) -> str:
    return "".join(table_html(t) for t in ts if t is not None)


def _latency_body(a: Analysis, figs: dict[str, str]) -> str:
    parts = [table_html(tables.latency(a))]
    if a.latency["zero_by_construction"]:
        n = sum(r["count"] for r in a.latency["links"])
        parts.append(f'<p class="note">No latency figures: all {n:,} link messages have '
                     "log_time = publish_time (a simulated run on a virtual clock that starts at "
                     "the run's t0: zero by "
                     "construction, not a measurement).</p>")
        return "".join([*parts, table_html(tables.end_to_end(a))])
    parts += [_tables(tables.impairments(a), tables.latency_per_agent(a)),
              figs.get("latency_cdf", ""),
              figs.get("latency_time", ""),
              _tables(tables.end_to_end(a), tables.stages(a)), figs.get("latency", ""),
              _tables(tables.clock_offset(a))]
    return "".join(parts)


def _jitter_body(a: Analysis, figs: dict[str, str]) -> str:
    plant = tables.plant_lateness(a)
    if not a.jitter["nodes"] and plant is None:
        return ('<p class="note">No jitter data: the recording holds no node/&lt;name&gt;/health '
                "messages and no run t0 (a simulated run has neither: its clock is virtual)."
                "</p>")
    parts = [table_html(tables.jitter(a))] if a.jitter["nodes"] else []
    if a.jitter.get("real_time"):
        parts.insert(0, f'<p class="note">{escape(timing_line(a.jitter["real_time"]))}</p>')
    parts += [_tables(plant), figs.get("jitter", "")]
    return "".join(parts)


def _comparison_body(cmp: dict, figs: dict[str, str]) -> str:
    head = (f"<p>This run: <b>{escape(cmp['this'])}</b><br>Other run: "
            f"<b>{escape(cmp['other'])}</b><br>Delta = this - other.</p>")
    notes = "".join(f'<p class="note">{escape(n)}</p>' for n in cmp["notes"])
    return head + notes + "".join(table_html(t) for t in tables.comparison(cmp)) + figs.get(
        "compare_spread", "")


def page(a: Analysis, figures: list[Rendered], cmp: dict | None = None) -> str:
    """The whole report as one HTML string."""
    html_figs = {f.name: figure_html(f, k + 1) for k, f in enumerate(figures)}
    paper = [html_figs[n] for n in ("outputs", "passivity", "attack_estimate", "events",
                                    "inter_event", "modes") if n in html_figs]
    notes = "".join(f'<p class="note">{escape(n)}</p>' for n in a.notes)
    body = [
        _section("detection", "Detection", table_html(tables.detection(a)) + (
            table_html(t) if (t := tables.every_test(a.summary)) is not None else "")),
        _section("authentication", "Measurement authentication",
                 table_html(tables.authentication(a))),
        _section("claims", "Claims of the paper", table_html(tables.claims(a))),
        _section("figures", "Figures", "".join(paper) or "<p>No figure: the recording holds "
                 "no agent channel.</p>"),
        _section("latency", "Latency", _latency_body(a, html_figs)),
        _section("jitter", "Jitter", _jitter_body(a, html_figs)),
    ]
    if cmp is not None:
        body.append(_section("comparison", "Comparison", _comparison_body(cmp, html_figs)))
    nav = "".join(f'<a href="#{k}">{escape(t)}</a>' for k, t in SECTIONS
                  if k != "comparison" or cmp is not None)
    title = f"hil report: {a.summary['scenario']}"
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{escape(title)}</title><style>{CSS}</style></head><body><main>"
        f"<h1>{escape(title)}</h1><p class=\"sub\">Passivity-based FDI attack detection "
        "(Purohit and Jain), recomputed from the recording alone.</p>"
        f"{_facts(a)}{notes}{_key_figures(a)}<nav>{nav}</nav>{''.join(body)}"
        f"<footer>hil {escape(__version__)} - {escape(Path(a.path).name)}; report.json holds "
        "every figure of this page.</footer></main></body></html>\n")
