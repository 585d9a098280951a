"""Terminal tables shared by ``hil sim``, ``hil run`` and ``hil report``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rich.table import Table

from hil.report.terminal import compact_table

if TYPE_CHECKING:
    from hil.report.tables import TableData

#: Headers of at most 8 characters a line, so that the detection table fits 80 columns with
#: every number whole.
DETECTION_HEADERS = ("agent", "attacked", "armed\nat s", "onset\ns", "flagged\nat s",
                     "delay\ns", "false\nalarms", "events", "min\nIET ms", "MIET\nbound\nms",
                     "max est\nerror")


def _s(v: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def detection_table(summary: dict) -> Table:
    """Who was attacked, who was flagged and when, events, then the spread and the claims."""
    t = compact_table(f"{summary['scenario']} ({summary['mode']}, seed {summary['seed']}, "
                      f"{summary['duration_s']:g} s, detector {summary['detector']['form']})")
    for col in DETECTION_HEADERS:
        t.add_column(col, justify="right", overflow="fold")
    for a in summary["agents"]:
        t.add_row(str(a["id"]), "yes" if a["attacked"] else "no", _s(a["armed_at_s"]),
                  _s(a["attack_onset_s"]),
                  _s(a["detected_at_s"]) if a["attacked"] else (
                      _s(a["alarms"][0][0]) if a["alarms"] else "-"),
                  _s(a["detection_delay_s"]),
                  str(a["false_alarms"]), str(a["events"]),
                  _s(a["min_inter_event_s"] and a["min_inter_event_s"] * 1e3, "{:.1f}"),
                  _s(a["miet_bound_s"] and a["miet_bound_s"] * 1e3, "{:.3f}"),
                  _s(a["max_estimation_error"], "{:.2f}"))
    sp = summary["output_spread"]
    parts = [f"{k.replace('_attack', '')} {v['max']:.3g}" for k, v in sp.items()
             if v and k not in ("initial", "final")]
    t.caption = ("max est error: max |u^a - uahat|; output spread max: " + ", ".join(parts)
                 + "\nclaims: " + ", ".join(
        f"{c['id']} {'yes' if c['holds'] else 'NO'}" for c in summary["claims"]))
    return t


def sweep_tables(doc: dict) -> list[Table]:
    """The per-agent and per-seed tables of a seed sweep (hil.sim.sweep)."""
    ms = lambda v: "-" if v is None else f"{v * 1e3:.0f}"  # noqa: E731
    f = lambda v, fmt="{:.3g}": "-" if v is None else fmt.format(v)  # noqa: E731
    seeds = doc["seeds"]
    a = compact_table(f"{doc['scenario']} at {doc['tick_hz']:g} Hz, {len(seeds)} seeds "
                      f"({seeds[0]}-{seeds[-1]})")
    for col in ("agent", "flagged", "missed", "delay\np50 ms", "max\nms", "|ua| at\nflag",
                "false\nalarms", "rms err\nratio", "back s"):
        a.add_column(col, justify="right", overflow="fold")
    for r in doc["agents"]:
        flagged = f"{r['flagged']}/{r['windows']}" + (f" +{r['covered']}c" if r["covered"]
                                                        else "")
        a.add_row(str(r["agent"]), flagged if r["windows"] else "-",
                  f"{len(r['missed'])} ({len(r['missed_after_arming'])} armed)",
                  ms(r["delay_p50_s"]), ms(r["delay_max_s"]), f(r["ua_at_flag_p50"]),
                  f"{r['false_alarms_attacked']}+{r['false_alarms_attack_free']}",
                  f(r["rms_ratio_max"], "{:.2f}"),
                  f(r["returned_after_max_s"], "{:.2f}")
                  + (f" ({r['never_returned']} never)" if r["never_returned"] else ""))
    v = doc["verdict"]
    a.caption = (f"flagged: windows with a new alarm (+Nc: started while an earlier attack's "
                 f"alarm was up, covered); false alarms: in attacked + attack-free runs; "
                 f"rms err ratio: max over seeds "
                 f"of rms(ua - uahat) / rms(ua); back s: max time from an attack's end to "
                 f"normal mode\nmissed after arming {v['missed_after_arming']}, false alarms "
                 f"{v['false_alarms']}, delay p50 {ms(v['delay_p50_s'])} ms max "
                 f"{ms(v['delay_max_s'])} ms, defense bounded "
                 f"{'yes' if v['defense_bounded'] else 'NO'}, lower spread every seed "
                 f"{'yes' if v['defense_lower_spread_every_seed'] else 'NO'}")
    s = compact_table("spread during the attack, with / without defense")
    for col in ("seed", "mean", "max", "claims not holding"):
        s.add_column(col, justify="right")
    for r in doc["seeds_detail"]:
        s.add_row(str(r["seed"]), f"{f(r['spread_mean_defense'])} / "
                  f"{f(r['spread_mean_no_defense'])}", f"{f(r['spread_max_defense'])} / "
                  f"{f(r['spread_max_no_defense'])}",
                  ", ".join(r["claims_failed"] + [f"free:{c}" for c in
                                                  r["attack_free_claims_failed"]]) or "-")
    return [a, s]


def overview_table(rows: list[dict], title: str) -> Table:
    """Sweeps' overview rows (hil.sim.sweep.overview), one per scenario and tick."""
    from hil.sim.sweep import OVERVIEW_COLUMNS, overview_cells

    t = compact_table(title)
    for c in OVERVIEW_COLUMNS:
        t.add_column(c, justify="right", overflow="fold")
    for r in rows:
        t.add_row(*overview_cells(r))
    t.caption = ("flagged: windows with a new alarm, of those not covered by an earlier one; "
                 "by p/d/both: flagged by the passivity test, the drift test, both; defense: "
                 "attacked agents with an estimator for defense mode; spread def/none: "
                 "median over the seeds (seeds lower); back: longest from an attack's end to "
                 "normal mode")
    return t


def detector_table(doc: dict) -> Table:
    """Every test of a seed sweep side by side (hil.sim.sweep.detector_rows)."""
    from hil.sim.sweep import DETECTOR_COLUMNS, detector_cells, detector_rows

    t = compact_table("every test side by side (the switching ones and the baselines)")
    for c in DETECTOR_COLUMNS:
        t.add_column(c, justify="right")
    for r in detector_rows(doc):
        t.add_row(*detector_cells(r))
    t.caption = ("flagged: attack windows with a violation of that test inside them (from "
                 "the arming tick on); false alarms: violation episodes outside every "
                 "window, attacked and attack-free runs; only the switching tests raise the "
                 "alarm ([detector] switch_on)")
    return t


def tests_table(summary: dict) -> Table | None:
    """Per agent, every test side by side (hil.report.tables.every_test), for a terminal."""
    from hil.report.tables import every_test

    t = every_test(summary)
    return None if t is None else rich_table(t)


_STATUS_STYLE = {"ok": "green", "bad": "bold red", "na": "yellow"}


def rich_table(t: TableData) -> Table:
    """A report table (hil.report.tables) for a terminal."""
    from rich.markup import escape

    from hil.report.tables import TEXT_COLUMNS

    out = Table(title=escape(t.title), header_style="bold",
                caption=escape(t.note) if t.note else None, caption_justify="left")
    for h in t.flat_headers():
        out.add_column(escape(h), justify="left" if h in TEXT_COLUMNS else "right",
                       overflow="fold")
    for k, r in enumerate(t.rows):
        style = _STATUS_STYLE.get(t.status.get(k, ""), "")
        out.add_row(*(escape(c) for c in r), style=style or None)
    return out
