"""The report's figures, drawn from the recording (hil.report.canvas: PNG and inline SVG).

Each is built by one small function that returns None when the recording lacks what it
needs, so that a partial recording still gives the figures it can. The paper's per-agent
figures (Fig. 2a, 2b) are small multiples: one panel per agent, one shared time axis, each
panel shaded with that agent's own attack windows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from hil.net import keyexpr as kx
from hil.net.codec import STATUS_FIELDS
from hil.recording.reader import Series
from hil.report.analysis import Analysis
from hil.report.canvas import (
    COLUMNS_PER_IN,
    STYLE,
    WIDTH_IN,
    finish,
    grid,
    new_figure,
    small_multiples,
    title_pt,
)
from hil.report.impairments import jam_windows
from hil.report.marks import (
    ALARM_COLOR,
    ATTACK,
    DEFENSE_COLOR,
    DENSE_EVENTS,
    agent_colors,
    agent_row,
    attack_windows,
    legend,
    shade,
)
from hil.report.metrics import F, spread_series
from hil.report.timing_figures import fig_jitter, fig_latency, fig_latency_cdf, fig_latency_time

#: The span where a networked controller said its detector was degraded (note 16).
DEGRADED_COLOR = "0.35"
#: The sensor-link jam's hatching in the mode timeline.
JAM_COLOR = "#6a3d9a"

Array = np.ndarray


@dataclass
class Rendered:
    """One figure as written: its file name, caption, PNG bytes (the file) and the SVG
    element that the HTML page inlines."""

    name: str
    title: str
    caption: str
    png: bytes
    svg: str

    @property
    def filename(self) -> str:
        return f"{self.name}.png"


def _in_view(t: Array, lo: float, hi: float, margin: float) -> Array:
    """Samples inside [lo, hi] and within margin of it, so that a line reaches the edges."""
    return (t >= lo - margin) & (t <= hi + margin)


def _column_s(lo: float, hi: float, panels_a_row: int) -> float:
    """Time covered by one decimation column of a panel (hil.report.canvas)."""
    return (hi - lo) / (WIDTH_IN / panels_a_row * COLUMNS_PER_IN)


def _mask_intervals(t: Array, mask: Array, merge_s: float) -> list[tuple[float, float]]:
    """Where mask holds, as (start, end) intervals that end one sample period past their
    last sample; gaps shorter than merge_s are closed: a 1 kHz flag that flickers is one
    band a column wide, not hundreds of slivers nobody can see."""
    o = np.argsort(t, kind="stable")
    t, m = t[o], np.asarray(mask, dtype=bool)[o]
    if not m.any():
        return []
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    edges = np.diff(np.r_[0, m.astype(np.int8), 0])
    starts = t[np.flatnonzero(edges == 1)]
    ends = t[np.flatnonzero(edges == -1) - 1] + dt
    apart = starts[1:] - ends[:-1] >= merge_s
    return list(zip(starts[np.r_[True, apart]].tolist(), ends[np.r_[apart, True]].tolist(),
                    strict=True))


def _bands(ax, intervals: list, end: float, label: str | None = None, **kw: object) -> None:
    """Full-height bands over (start, end-or-None) intervals; an open one runs to end."""
    _bars(ax, intervals, 0.5, 1.0, end, transform=ax.get_xaxis_transform(), lw=0, label=label,
          **kw)


def _mark_agent(ax, row: dict) -> None:
    """An agent panel's attack windows and its detection."""
    shade(ax, row["windows"], "attack (this agent)")
    if row["detected_at_s"] is not None:
        ax.axvline(row["detected_at_s"], color="k", ls="--", lw=0.7, label="detected")


def _agent_panel(ax, i: int, n: int) -> None:
    """Title agent i's panel, and name it in the SVG (``<g id="...-agent-i">``), so that a
    reader (or a test) can find each agent's panel in the page."""
    # On the right: the top left of a panel is where matplotlib puts a y scale (1e-6).
    ax.set_title(f"agent {i}", loc="right", fontsize=title_pt(n), pad=2)
    ax.set_gid(f"agent-{i}")


def fig_outputs(a: Analysis) -> Figure | None:
    """Fig. 3a: every agent's output, the whole run and a zoom on the attack."""
    ys = [(i, a.ch.get(kx.agent_channel(i, "y"))) for i in a.agents]
    ys = [(i, y) for i, y in ys if y is not None and len(y)]
    if not ys:
        return None
    windows = attack_windows(a)
    zoom = _zoom_range(a, windows)
    fig, ax = new_figure(2.6, 1, 2 if zoom else 1, width_ratios=[1, 1] if zoom else None)
    colors = agent_colors(len(a.agents))
    for col, panel in enumerate(ax[0]):
        for k, (i, y) in enumerate(ys):
            m = slice(None) if col == 0 else (y.t_sim >= zoom[0]) & (y.t_sim <= zoom[1])
            panel.plot(y.t_sim[m], y.values[m, 0], color=colors[k], lw=0.9,
                       label=f"$y_{{{i}}}$" if col == 0 and len(ys) <= 10 else None)
        shade(panel, windows, "attack" if col == 0 else None)
        panel.set_xlabel("time $t$ [s]")
    ax[0, 0].set_ylabel("output $y_i$")
    ax[0, 0].set_title("(a) whole run", loc="left")
    if zoom:
        ax[0, 1].set_xlim(*zoom)
        ax[0, 1].set_title(f"(b) attack, t in [{zoom[0]:g}, {zoom[1]:g}] s", loc="left")
    legend(fig)
    return fig


def _zoom_range(a: Analysis, windows: list[tuple[float, float]]) -> tuple[float, float] | None:
    """From 0.5 s before the first attack to 1 s after the last one, inside the run."""
    if not windows:
        return None
    return max(0.0, windows[0][0] - 0.5), min(a.duration_s, windows[-1][1] + 1.0)


def _status_span(a: Analysis) -> tuple[float, float]:
    """The shared time axis of the status figures, to 2 s after the last attack: from 1 s
    before the first attack, or from the arming of the last detector if that is later (the
    start-up transient is outside the detectors' scope, Assumption assum_obs, and would
    dwarf the rest), yet always from before the first attack's onset."""
    armed = [r["armed_at_s"] for r in a.summary["agents"] if r["armed_at_s"] is not None]
    start = max(armed, default=0.0)
    windows = attack_windows(a)
    if not windows:
        return start, a.duration_s
    onset = windows[0][0]
    return (min(max(start, onset - 1.0), max(0.0, onset - 0.25)),
            min(a.duration_s, windows[-1][1] + 2.0))


def _status_series(a: Analysis) -> list[tuple[int, Series]]:
    return [(i, s) for i in a.agents
            if (s := a.ch.get(kx.agent_channel(i, "status"))) is not None and len(s)]


def fig_passivity(a: Analysis) -> Figure | None:
    """Fig. 2a for every agent: storage S, its rate dS/dt and the supply u^T yhat, whose
    inequality u^T yhat >= dS/dt (passivity_inequality) the detector tests. One panel per
    agent: S on top, the two terms of the inequality below."""
    series = _status_series(a)
    if not series:
        return None
    n = len(series)
    lo, hi = _status_span(a)
    merge = _column_s(lo, hi, grid(n)[1])
    fig, cells = small_multiples(n, (1.0, 1.6))
    for k, ((i, s), (top, bot)) in enumerate(zip(series, cells, strict=True)):
        m = _in_view(s.t_sim, lo, hi, a.tick_s)
        t, v = s.t_sim[m], s.values[m]
        top.plot(t, v[:, F["S"]], color="k", lw=0.8, label=r"$S=\frac{1}{2}\hat{x}^T\hat{x}$")
        bot.plot(t, v[:, F["dS"]], color="#9467bd", lw=0.7, label=r"$\dot S$")
        bot.plot(t, v[:, F["supply"]], color="#2ca02c", lw=0.9, label=r"$u^T\hat{y}$")
        _bands(bot, _mask_intervals(t, v[:, F["violation"]] > 0.5, merge), hi,
               r"inequality violated ($u^T\hat y < \dot S$)", color=ALARM_COLOR, alpha=0.2)
        row = agent_row(a, i)
        for panel in (top, bot):
            _mark_agent(panel, row)
        _agent_panel(top, i, n)
        if k % grid(n)[1] == 0:
            top.set_ylabel("$S$")
            bot.set_ylabel(r"$\dot S$, $u^T\hat y$")
    cells[0][0].set_xlim(lo, hi)
    _time_label(fig)
    legend(fig, 6)
    return fig


def _time_label(fig: Figure) -> None:
    """One time label under a grid of panels, not one per column."""
    fig.supxlabel("time $t$ [s]", fontsize=STYLE["axes.labelsize"])


def fig_attack_estimate(a: Analysis) -> Figure | None:
    """Fig. 2b for every agent: the true injection u^a against the estimate uahat of
    (attack_estimate), one panel per agent, defense mode shaded."""
    got = [(i, ua, s) for i, s in _status_series(a)
           if (ua := a.ch.get(kx.truth_channel(i, "ua"))) is not None and len(ua)]
    if not got:
        return None
    n, nf = len(got), len(STATUS_FIELDS)
    zoom = _zoom_range(a, attack_windows(a))
    lo, hi = (zoom[0], min(a.duration_s, zoom[1] + 1.0)) if zoom else (0.0, a.duration_s)
    # One y scale: a silent estimator reads as silent next to an attacked agent's.
    fig, cells = small_multiples(n, (1.0,), cell_aspect=0.5, sharey=True)
    for k, ((i, ua, s), (panel,)) in enumerate(zip(got, cells, strict=True)):
        p = min(ua.values.shape[1], s.values.shape[1] - nf)
        ms, mu = _in_view(s.t_sim, lo, hi, a.tick_s), _in_view(ua.t_sim, lo, hi, a.tick_s)
        for c in range(p):
            ls = ("-", "--", ":")[c % 3]
            part = "" if p == 1 else f" (output {c + 1})"
            panel.plot(s.t_sim[ms], s.values[ms, nf + c], color="#1f77b4", lw=0.7, ls=ls,
                       alpha=0.9, label=rf"$\hat u^a_i$ estimate{part}")
            panel.plot(ua.t_sim[mu], ua.values[mu, c], color="#d62728", lw=1.1, ls=ls,
                       zorder=3, label=f"$u^a_i$ true{part}")
        row = agent_row(a, i)
        _bands(panel, row["defense_intervals"], a.duration_s, "defense mode",
               color=DEFENSE_COLOR, alpha=0.10)
        _mark_agent(panel, row)
        _agent_panel(panel, i, n)
        if k % grid(n)[1] == 0:
            panel.set_ylabel("injection")
    cells[0][0].set_xlim(lo, hi)
    _time_label(fig)
    legend(fig, 6)
    return fig


def _event_times(a: Analysis) -> list[tuple[int, Array]]:
    out = []
    for i in a.agents:
        m = a.ch.get(kx.agent_channel(i, "meas"))
        out.append((i, np.sort(m.t_sim) if m is not None else np.zeros(0)))
    return out


def fig_events(a: Analysis) -> Figure | None:
    """Fig. 3b: the event raster, one row of authenticated measurements per agent."""
    ev = _event_times(a)
    if not any(len(t) for _i, t in ev):
        return None
    fig, ax = new_figure(0.9 + 0.22 * len(ev))
    panel = ax[0, 0]
    colors = agent_colors(len(ev))
    dense = sum(len(t) for _i, t in ev) > DENSE_EVENTS
    panel.eventplot([t for _i, t in ev], lineoffsets=[i for i, _t in ev], linelengths=0.7,
                    linewidths=0.5, colors=colors, rasterized=dense)
    shade(panel, attack_windows(a))
    panel.set_yticks([i for i, _t in ev], [f"{i} ({len(t)})" for i, t in ev])
    panel.set_ylim(len(ev) + 0.6, 0.4)
    panel.set_ylabel("agent (events)")
    panel.set_xlabel("time $t$ [s]")
    panel.set_xlim(0, a.duration_s)
    panel.grid(axis="y", visible=False)
    legend(fig)
    return fig


def fig_inter_event(a: Analysis) -> Figure | None:
    """Inter-event times per agent on a log axis, with each agent's MIET bound tau."""
    iets = [(i, np.diff(t) * 1e3) for i, t in _event_times(a) if len(t) > 1]
    if not iets:
        return None
    bounds = {r["id"]: r["miet_bound_s"] * 1e3 for r in a.summary["agents"]
              if r.get("miet_bound_s")}
    allv = np.concatenate([v for _i, v in iets])
    lo = min([allv.min(), *bounds.values()]) / 1.6
    bins = np.geomspace(max(lo, 1e-6), allv.max() * 1.6, 50)
    fig, ax = new_figure(2.6)
    panel = ax[0, 0]
    colors = dict(zip(a.agents, agent_colors(len(a.agents)), strict=True))
    per_agent = len(iets) <= 8
    if per_agent:
        for i, v in iets:
            panel.hist(v, bins=bins, histtype="step", color=colors[i], lw=1.1,
                       label=f"agent {i}")
    else:
        panel.hist(allv, bins=bins, color="0.5", histtype="stepfilled", label="all agents")
    for i, b in sorted(bounds.items()):
        panel.axvline(b, color=colors[i] if per_agent else "k", ls="--", lw=0.9)
    if bounds:
        panel.plot([], [], color="0.4", ls="--", lw=0.9, label=r"MIET bound $\tau_i$")
    panel.axvline(a.tick_s * 1e3, color="k", ls=":", lw=0.9,
                  label=f"tick {a.tick_s * 1e3:g} ms")
    panel.set_xscale("log")
    panel.set_yscale("log")
    panel.set_xlabel("inter-event time [ms]")
    panel.set_ylabel("count")
    legend(fig, 4)
    return fig


def fig_modes(a: Analysis) -> Figure | None:
    """Mode timeline: attack windows, alarms and defense mode per agent."""
    rows = a.summary["agents"]
    if not rows:
        return None
    fig, ax = new_figure(1.0 + 0.26 * len(rows))
    panel = ax[0, 0]
    end = a.duration_s
    for r in rows:
        i = r["id"]
        _bars(panel, r["windows"], i, 0.8, end, color=ATTACK["color"], alpha=0.18)
        _bars(panel, r["defense_intervals"], i + 0.12, 0.36, end, color=DEFENSE_COLOR)
        _bars(panel, r["alarms"], i - 0.22, 0.14, end, color=ALARM_COLOR)
        _bars(panel, r.get("degraded_intervals") or [], i + 0.34, 0.1, end,
              color=DEGRADED_COLOR)
        if r["detected_at_s"] is not None:
            panel.plot(r["detected_at_s"], i - 0.36, marker="v", color="k", ms=4, ls="")
        for t in r["false_alarm_times_s"]:
            panel.plot(t, i - 0.36, marker="x", color="#d62728", ms=5, ls="")
        for w in r["missed_windows"]:
            panel.text(w[1], i, " missed", va="center", ha="left", fontsize=7,
                       color=ATTACK["color"], bbox={"fc": "white", "ec": "none", "pad": 0.5})
    jams = jam_windows(a)
    for w in jams:  # the sensor-link jammer (hil.net.jam): a hatched band over the row
        _bars(panel, [(w["start_s"], min(w["stop_s"], end))], w["agent"], 0.8, end,
              facecolor="none", edgecolor=JAM_COLOR, hatch="////", lw=0.8)
        panel.text(w["start_s"], w["agent"], f" jam {w['mode']}", fontsize=6, va="center",
                   color=JAM_COLOR, bbox={"fc": "white", "ec": "none", "pad": 0.5})
    panel.set_yticks([r["id"] for r in rows], [str(r["id"]) for r in rows])
    panel.set_ylim(len(rows) + 0.6, 0.4)
    panel.set_xlim(0, end)
    panel.grid(axis="y", visible=False)
    panel.set_ylabel("agent")
    panel.set_xlabel("time $t$ [s]")
    fig.legend(handles=[
        Patch(color=ATTACK["color"], alpha=0.18, label="attack active"),
        Patch(color=ALARM_COLOR, label="alarm raised"),
        Patch(color=DEFENSE_COLOR, label="defense mode"),
        Line2D([], [], marker="v", color="k", ls="", ms=4, label="true detection"),
        Line2D([], [], marker="x", color="#d62728", ls="", ms=5, label="false alarm"),
        *([Patch(color=DEGRADED_COLOR, label="detector degraded")]
          if any(r.get("degraded_intervals") for r in rows) else []),
        *([Patch(facecolor="none", edgecolor=JAM_COLOR, hatch="////",
                 label="sensor link jammed")] if jams else []),
    ], ncols=3 if jams else 5, loc="outside upper center", handlelength=1.4)
    return fig


def _bars(ax, intervals: list, y: float, height: float, end: float, **kw: object) -> None:
    """Horizontal bars for (start, end-or-None) intervals; an open one runs to the end."""
    spans = [(s, (e if e is not None else end) - s) for s, e in intervals]
    if spans:
        ax.broken_barh(spans, (y - height / 2, height), **kw)


def fig_compare_spread(a: Analysis, b: Analysis) -> Figure | None:
    """Output spread max_i y_i - min_i y_i over time, this run against the other."""
    sa, sb = spread_series(a.ch, a.agents), spread_series(b.ch, b.agents)
    if sa is None or sb is None:
        return None
    fig, ax = new_figure(2.6)
    panel = ax[0, 0]
    panel.plot(*sa, color="#1f77b4", lw=1.0, label=f"this run: {a.label}")
    panel.plot(*sb, color="#d62728", lw=1.0, ls="--", label=f"other: {b.label}")
    shade(panel, attack_windows(a))
    panel.set_yscale("log")
    panel.set_xlabel("time $t$ [s]")
    panel.set_ylabel(r"spread $\max_i y_i - \min_i y_i$")
    legend(fig, 2)
    return fig


@dataclass(frozen=True)
class FigureSpec:
    name: str
    title: str
    caption: Callable[[Analysis], str]
    draw: Callable[[Analysis], Figure | None]


def _colour_note(a: Analysis) -> str:
    n = len(a.agents)
    return f" Colour: agent 1 (dark) to {n} (yellow)." if n > 10 else ""


def _grid_note(a: Analysis) -> str:
    rows, cols = grid(len(a.agents))
    return f"One panel per agent ({rows} x {cols}), one time axis"


FIGURES = (
    FigureSpec("outputs", "Outputs of all agents (paper Fig. 3a)",
               lambda a: "Plant outputs y_i as recorded on agent/<i>/y; red bands: attack "
               "active on at least one agent (non-zero true injection). Right: zoom on the "
               "attack." + _colour_note(a), fig_outputs),
    FigureSpec("passivity", "Passivity terms of every agent (paper Fig. 2a)",
               lambda a: f"{_grid_note(a)}, from the arming of the detectors (or 1 s before "
               "the first attack) to 2 s after the last attack. Top: storage S; bottom: its "
               "rate dS/dt and the supply u^T yhat (status fields S, dS, supply). Orange: the "
               "detector's inequality (passivity_inequality) is violated; red: that agent's "
               "attack windows; dashed: its detection (first alarm in an attack window).",
               fig_passivity),
    FigureSpec("attack_estimate", "True injection and its estimate, every agent (paper "
               "Fig. 2b)",
               lambda a: f"{_grid_note(a)}, around the attacks. Red line: the true injection "
               "u^a (truth/<i>/ua); blue line: the controller's estimate uahat (status); "
               "red band: that agent's attack windows; blue band: its defense mode, the only "
               "mode in which the estimator runs; dashed: its detection.",
               fig_attack_estimate),
    FigureSpec("events", "Event raster (paper Fig. 3b)",
               lambda a: "One tick per authenticated measurement (agent/<i>/meas, at its "
               "sample time t_sim); the count per agent is in brackets.", fig_events),
    FigureSpec("inter_event", "Inter-event times and the MIET bound",
               lambda a: "Histogram of the times between consecutive events of each agent; "
               "dashed: the MIET bound tau_i of (MIET_thm) with the measured sigma_i; dotted: "
               "the tick, the smallest possible inter-event time.", fig_inter_event),
    FigureSpec("modes", "Mode timeline",
               lambda a: "Per agent: attack windows (red), alarm raised (orange), defense "
               "mode (blue), true detection (triangle), false alarms (cross).", fig_modes),
    FigureSpec("latency_cdf", "Link latency CDFs, per link and per agent",
               lambda a: "Fraction of messages delivered within a given latency (log axis, "
               "ms). (a) The links compared, all agents pooled, and the end-to-end wall "
               "time (dashed). Then one panel per link, one curve per agent: a curve to the "
               "right of the others is a slow agent. Dotted: the p50 and p99 levels; a curve "
               "that starts above 0 has messages at <= 0 ms (two hosts' clocks)."
               + _colour_note(a), fig_latency_cdf),
    FigureSpec("latency_time", "Link latency over the run",
               lambda a: "Latency of every message (one dot, coloured by agent) against the "
               "scenario time t_sim it carries, one row per link, log scale; black: the "
               "median over each 1/200 of the run; red bands: an attack active on at least "
               "one agent. Messages at <= 0 ms are not drawn." + _colour_note(a),
               fig_latency_time),
    FigureSpec("latency", "Link latency histograms",
               lambda a: "Receive minus send time of every message per link, all agents "
               "pooled, log scale; solid p50, dashed p99. Last panel: wall time from the "
               "plant tick whose output fired an event to the plant tick that applied the "
               "response.", fig_latency),
    FigureSpec("jitter", "Tick lateness",
               lambda a: "Left: each process's tick lateness from its health messages "
               "(p50: median of windows; p99 and max: worst window). Right: publication "
               "lateness of every plant tick against its absolute deadline.", fig_jitter),
)


def _rendered(name: str, title: str, caption: str, fig: Figure) -> Rendered:
    return Rendered(name, title, caption, *finish(fig, name))


def render(a: Analysis, other: Analysis | None = None) -> list[Rendered]:
    """Every figure the recording supports, in the report's order."""
    out = []
    with mpl.rc_context(STYLE):
        for spec in FIGURES:
            fig = spec.draw(a)
            if fig is not None:
                out.append(_rendered(spec.name, spec.title, spec.caption(a), fig))
        if other is not None:
            fig = fig_compare_spread(a, other)
            if fig is not None:
                out.append(_rendered("compare_spread", "Output spread, both runs",
                                     "Output spread over time of this run (solid) and the "
                                     "other (dashed), log scale; red: attack active.", fig))
    return out
