"""The report's tables as plain rows of strings: one definition for HTML and terminal."""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.report.analysis import Analysis
from hil.report.document import compact, num
from hil.report.impairments import report as impairments_report
from hil.report.latency import QUANTILES

#: Columns of prose or names, left-aligned wherever a table is drawn.
TEXT_COLUMNS = frozenset({
    "claim", "statement", "verdict", "measured", "link", "key", "metric", "node", "kind",
    "stage", "measure", "phase", "false alarm at [s]"})


@dataclass
class TableData:
    title: str
    headers: list[str]
    rows: list[list[str]]
    note: str | None = None
    #: Row index -> CSS-like status ("ok", "bad") for the verdict of a claim row.
    status: dict[int, str] = field(default_factory=dict)
    #: A header row above ``headers``: (label, number of columns it spans).
    groups: list[tuple[str, int]] | None = None

    def group_starts(self) -> set[int]:
        """Column indices that open a header group."""
        starts, col = set(), 0
        for _label, span in self.groups or []:
            starts.add(col)
            col += span
        return starts

    def flat_headers(self) -> list[str]:
        """Headers with their group label in front (for a one-row header, the terminal)."""
        if not self.groups:
            return list(self.headers)
        labels = [g for g, span in self.groups for _ in range(span)]
        firsts = self.group_starts()
        return [f"{g}\n{h}" if g and c in firsts else h
                for c, (g, h) in enumerate(zip(labels, self.headers, strict=True))]


def _s(v: object) -> str:
    return num(v, "{:.3f}")


def _ms(v: object) -> str:
    return num(v, "{:.1f}", 1e3)


def _times(ts: list[float], most: int = 5) -> str:
    if not ts:
        return "-"
    return ", ".join(f"{t:.3f}" for t in ts[:most]) + (" ..." if len(ts) > most else "")


def _back_to_normal(r: dict) -> str:
    if not r["defense_intervals"]:
        return "-"
    return "no" if r["returned_to_normal_s"] is None else _s(r["returned_to_normal_s"])


def detection(a: Analysis) -> TableData:
    """Per agent: onset, detection and delay, false alarms, return to normal, misses."""
    rows = []
    for r in a.summary["agents"]:
        rows.append([
            str(r["id"]), num(r["attacked"]), _s(r["armed_at_s"]), _s(r["attack_onset_s"]),
            _s(r["detected_at_s"]),
            _ms(r["detection_delay_s"]), str(r["false_alarms"]), _times(r["false_alarm_times_s"]),
            _back_to_normal(r),
            str(len(r["missed_windows"])) if r["attacked"] else "-",
            str(r["events"]), _ms(r["min_inter_event_s"]),
            num(r.get("miet_bound_s"), "{:.3f}", 1e3), num(r["max_estimation_error"], "{:.2f}")])
    return TableData(
        "Detection per agent",
        ["agent", "attacked", "armed at [s]", "onset [s]", "detected at [s]", "delay [ms]",
         "false alarms",
         "false alarm at [s]", "back to normal [s]", "missed windows", "events",
         "min IET [ms]", "MIET bound [ms]", "max |ua - uahat|"], rows,
        "Armed: the detector starts checking (observer converged, Assumption assum_obs). "
        "Onset: first non-zero true injection (truth/<i>/ua). Detected: first alarm inside an "
        "attack window; delay from that window's start. Back to normal: the end of the defense "
        "mode the detection opened ('no': still in defense mode at the end; '-': never "
        "entered).")


def every_test(summary: dict) -> TableData | None:
    """Per agent, every test side by side (the switching ones and the baselines of
    hil.core.baseline): its delay in each attack window and its false alarms; None for a
    summary without them."""
    agents = [r for r in summary["agents"] if r.get("detectors")]
    if not agents:
        return None
    names = list(agents[0]["detectors"])
    rows = []
    for r in agents:
        cells = []
        for n in names:
            d = r["detectors"][n]
            delays = " ".join("-" if v is None else f"{v * 1e3:.0f}" for v in d["delays_s"])
            cells.append(f"{delays or 'not attacked'} / {d['false_alarms']}")
        rows.append([str(r["id"]), *cells])
    return TableData(
        "Every test side by side: delay in each attack window [ms] / false alarms",
        ["agent", *names], rows,
        "passivity and drift raise the alarm ([detector] switch_on); residual (the passivity "
        "test's bound on ||r||) and chi2 (a white-noise model's threshold) are baselines on "
        "the same innovation and arming. '-': that window had no violation of the test.")


def authentication(a: Analysis) -> TableData:
    """Per agent: measurements the controller accepted and rejected, by reason."""
    reasons = list(a.auth.get("by_reason", {}))
    rows = [[str(r["id"]), str(r["accepted"]), *(str(r[k]) for k in reasons),
             str(r["rejected"])] for r in a.auth.get("agents", [])]
    sim = a.summary.get("mode") == "sim"
    return TableData(
        "Measurement authentication per agent (controller status)",
        ["agent", "accepted", *reasons, "rejected"], rows,
        ("A simulated run: its measurements are not signed (flag UNSIGNED) and no controller "
         "verifies them, so every count is 0; the networked run (hil run) signs and "
         "verifies each one. " if sim else "")
        + "From the controllers' cumulative counters on agent/<i>/status. tag: forged, "
        "tampered or wrong key; agent: signed for or naming another agent; replay: sequence "
        "number not above the last accepted; stale: send time outside the freshness window; "
        "malformed: not a measurement. A rejected measurement never reaches the observer.")


def claims(a: Analysis) -> TableData:
    rows, status = [], {}
    for k, c in enumerate(a.summary["claims"]):
        rows.append([c["id"], c["text"], "holds" if c["holds"] else (
            "n/a" if c["holds"] is None else "does not hold"), compact(c["measured"])])
        status[k] = "ok" if c["holds"] else ("na" if c["holds"] is None else "bad")
    return TableData("The paper's claims on this run", ["claim", "statement", "verdict",
                                                        "measured"], rows, status=status)


def _quantile_cells(d: dict, unit: str = "ms", fmt: str = "{:.3f}",
                    scale: float = 1.0) -> list[str]:
    keys = [*(f"p{q}_{unit}" for q in QUANTILES), f"max_{unit}"]
    return [num(d.get(k), fmt, scale) for k in keys]


def latency(a: Analysis) -> TableData:
    rows = []
    for r in a.latency["links"]:
        rows.append([r["link"], r["key"], str(r["count"]), str(r.get("lost", 0)),
                     num(r.get("loss_ratio"), "{:.2%}"), str(r.get("duplicates", 0)),
                     str(r.get("reordered", 0)), *_quantile_cells(r)])
    note = ("Latency = recorder receive time - sender send time (percentiles: nearest "
            "rank); loss = sequence gaps between the first and last message received from "
            "each sender.")
    return TableData("Latency and loss per link (all agents)",
                     ["link", "key", "received", "lost", "loss", "duplicates", "reordered",
                      "p50 [ms]", "p90 [ms]", "p99 [ms]", "max [ms]"], rows, note)


def impairments(a: Analysis) -> TableData | None:
    """Configured against measured, per impaired link class (hil.report.impairments)."""
    rows = impairments_report(a)["links"]
    if not rows:
        return None
    out = [[r["link"], str(r["links"]), r["jitter"], num(r["configured_median_ms"], "{:.3f}"),
            num(r["measured_median_ms"], "{:.3f}"), num(r["configured_loss"], "{:.2%}"),
            num(r["measured_loss"], "{:.2%}"), f"{r['duplicated']}/{r['reordered']}",
            f"{r['jam_dropped']}/{r['jam_delayed']}", num(r["lateness_p99_ms"], "{:.2f}"),
            f"{num(r['callback_p50_us'], '{:.0f}')} / {num(r['callback_max_us'], '{:.0f}')}",
            f"{num(r['recorder_p50_ms'], '{:.2f}')} -> {num(r['receiver_p50_ms'], '{:.2f}')}"]
           for r in rows]
    return TableData(
        "Link impairments: configured against measured", [
            "link", "links", "jitter", "median ms", "median ms", "loss", "loss",
            "dup/reord", "jam drop/delay", "line late p99 ms", "callback p50/max us",
            "bus -> after p50 ms"], out,
        note="measured at each link's receiving end (release minus arrival; drops over "
             "arrivals), median over the links of each one's p50; the recorder sees messages "
             "as sent (bus), the receiver after the impairment (hil.report.impairments).",
        groups=[("", 3), ("configured / measured", 4), ("", 5)])


def latency_per_agent(a: Analysis) -> TableData | None:
    """Per agent and link: p50 and p99 latency, so that one slow agent stands out (the
    pooled table above hides it). None for a simulated run (every latency is zero)."""
    links = [r for r in a.latency["links"] if r["count"]]
    if a.latency["zero_by_construction"] or not links:
        return None
    rows = [[str(i), *(num(r["per_agent"].get(str(i), {}).get(f"p{q}_ms"), "{:.2f}")
                       for r in links for q in (50, 99))] for i in a.agents]
    return TableData(
        "Latency per agent and link [ms]", ["agent", *(["p50", "p99"] * len(links))], rows,
        "Nearest-rank percentiles of each agent's messages on each link ('-': none "
        "received); report.json holds p90, max and the loss per agent too.",
        groups=[("", 1), *((r["link"], 2) for r in links)])


def clock_offset(a: Analysis) -> TableData | None:
    """The NTP-style offset estimate of hil.report.clock, None without the receivers' minima."""
    c = a.latency.get("clock") or {}
    if not c.get("available"):
        return None
    rows = [[str(r["agent"]), num(r["forward_min_us"], "{:.1f}"),
             num(r["backward_min_us"], "{:.1f}"), num(r["offset_us"], "{:.1f}"),
             num(r["round_trip_floor_us"], "{:.1f}")] for r in c["agents"]]
    return TableData(
        f"Clock offset, control side - plant side: {num(c['offset_us'], '{:.1f}')} us "
        f"(spread over agents {num(c['offset_spread_us'], '{:.1f}')} us)",
        ["agent", "min gateway->controller [us]", "min attacker->plant [us]", "offset [us]",
         "round-trip floor [us]"], rows,
        f"{c['method']}. On one host the true offset is 0: the figure is then the path "
        "asymmetry, the resolution of the estimate. Latencies above are not corrected.")


def end_to_end(a: Analysis) -> TableData:
    e = a.latency["end_to_end"]
    t, w = e["ticks"], e["wall"]
    res = e["resolution_ms"]
    rows = [["plant ticks", str(e["events"]), str(e["unmatched_events"]),
             *_quantile_cells(t, "ticks", "{:.0f}")],
            ["the same in ms", "", "", *_quantile_cells(t, "ticks", "{:.3f}", res)],
            ["wall clock [ms]", "", "", *_quantile_cells(w)]]
    return TableData(
        "End to end: event tick to the tick that applied the response",
        ["measure", "events", "unmatched", "p50", "p90", "p99", "max"], rows,
        f"Resolution one plant tick ({res:g} ms): t_sim(applying tick) - t_sim(event tick). "
        "The chain meas -> u -> uc -> plant tick is followed on recorder receive times; "
        "'wall clock' is the time between the two ticks' publications. Unmatched: events "
        "whose response the recording does not hold (end of run, lost messages).")


def stages(a: Analysis) -> TableData:
    rows = [[name, num(v, "{:.3f}")] for name, v in
            a.latency["end_to_end"]["stages_p50_ms"].items()]
    return TableData("Where the end-to-end time goes (median per stage)",
                     ["stage", "p50 [ms]"], rows)


def jitter(a: Analysis) -> TableData:
    rows = [[n["node"], n["kind"], str(n["health_messages"]), num(n["lateness_p50_ms"], "{:.3f}"),
             num(n["lateness_p99_ms"], "{:.3f}"), num(n["lateness_max_ms"], "{:.3f}"),
             num(n["ticks"], "{:.0f}"), num(n["deadline_misses"], "{:.0f}"),
             num(n["deadline_miss_ratio"], "{:.3%}"), num(n["messages_in"], "{:.0f}"),
             num(n["messages_out"], "{:.0f}"), num(n["rejections"], "{:.0f}")]
            for n in a.jitter["nodes"]]
    return TableData("Tick lateness and deadline misses per process (health messages)",
                     ["node", "kind", "health msgs", "lateness p50 [ms]", "p99 [ms]",
                      "max [ms]", "ticks", "deadline misses", "miss ratio", "msgs in",
                      "msgs out", "rejections"], rows,
                     "p50: median of the health windows' p50; p99, max: worst window. "
                     "Counters are totals over the run (restarts added up).")


def plant_lateness(a: Analysis) -> TableData | None:
    p = a.jitter["plant_tick_lateness"]
    if not p:
        return None
    rows = [[f"plant {i}", str(d["count"]), *_quantile_cells(d), str(d["late_over_one_tick"])]
            for i, d in p["per_plant"].items()]
    rows.append(["all", str(p["count"]), *_quantile_cells(p), str(p["late_over_one_tick"])])
    return TableData("Plant tick lateness (every tick, from agent/<i>/y)",
                     ["plant", "ticks", "p50 [ms]", "p90 [ms]", "p99 [ms]", "max [ms]",
                      "> 1 tick late"], rows,
                     "publish_time - (t0 + t_sim): how late each tick's output left the "
                     "plant against its absolute deadline.")


def comparison(cmp: dict) -> list[TableData]:
    """One table per comparison section: per metric, this run, the other and the delta."""
    out = []
    for sec in cmp["sections"]:
        rows = []
        for r in sec["rows"]:
            key = str(r["key"])
            cells = [key.replace("_attack", "").replace("_", " ") if sec["key"] == "phase"
                     else key]
            for m in sec["metrics"]:
                v = r["values"][m]
                d = v["delta"]
                cells += [num(v["this"]), num(v["other"]),
                          d if isinstance(d, str) else num(d, "{:+.4g}")]
            rows.append(cells)
        headers = [sec["key"]] + ["this", "other", "delta"] * len(sec["metrics"])
        out.append(TableData(sec["title"], headers, rows, sec["note"],
                             groups=[("", 1)] + [(m, 3) for m in sec["metrics"]]))
    return out
