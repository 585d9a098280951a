"""The report's figures (PNG), drawn from the recording with matplotlib's Agg canvas.

Figures are sized for a paper's appendix: 6.5 in wide (a full text width), 8-9 pt text,
200 dpi. Each is built by one small function that returns None when the recording lacks
what it needs, so that a partial recording still gives the figures it can. No pyplot: a
Figure on an Agg canvas touches no global state and needs no display.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from hil.net.codec import STATUS_FIELDS
from hil.report.analysis import Analysis
from hil.report.jitter import parse_t0_ns, plant_lateness_samples
from hil.report.latency import LINKS, end_to_end_samples, latency_ms
from hil.report.metrics import F, spread_series

Array = np.ndarray
WIDTH_IN = 6.5
DPI = 200
STYLE = {
    "font.family": "DejaVu Sans", "mathtext.fontset": "dejavusans",
    "font.size": 8.5, "axes.titlesize": 9, "axes.labelsize": 8.5, "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5, "ytick.labelsize": 7.5, "axes.grid": True, "grid.alpha": 0.3,
    "grid.linewidth": 0.5, "lines.linewidth": 1.0, "axes.spines.top": False,
    "axes.spines.right": False, "legend.frameon": False, "figure.dpi": 100,
}
ATTACK = {"color": "#d62728", "alpha": 0.10, "lw": 0}
DEFENSE_COLOR = "#1f77b4"
ALARM_COLOR = "#ff7f0e"


@dataclass
class Rendered:
    """One figure as written: its file name, caption and PNG bytes (for the HTML page)."""

    name: str
    title: str
    caption: str
    png: bytes

    @property
    def filename(self) -> str:
        return f"{self.name}.png"


def _figure(height_in: float, rows: int = 1, cols: int = 1, **kw: object) -> tuple[Figure, Array]:
    fig = Figure(figsize=(WIDTH_IN, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _agent_colors(n: int) -> list:
    """tab10 for a paper-sized team, a sequential map for larger ones."""
    cmap = mpl.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(k if n <= 10 else k / max(1, n - 1)) for k in range(n)]


def _attack_windows(a: Analysis) -> list[tuple[float, float]]:
    """Union of every agent's attack windows (the shaded bands of the time plots)."""
    ws = sorted(tuple(w) for r in a.summary["agents"] for w in r["windows"])
    out: list[list[float]] = []
    for s, e in ws:
        if out and s <= out[-1][1]:
            out[-1][1] = max(out[-1][1], e)
        else:
            out.append([s, e])
    return [(s, e) for s, e in out]


def _shade(ax, windows: list[tuple[float, float]], label: str | None = "attack active") -> None:
    for k, (s, e) in enumerate(windows):
        ax.axvspan(s, e, **ATTACK, label=label if k == 0 else None)


def _agent_row(a: Analysis, i: int) -> dict:
    return next(r for r in a.summary["agents"] if r["id"] == i)


def _legend(fig: Figure, ncols: int = 6) -> None:
    """One legend above the plot for every labelled artist of every axes (first label wins)."""
    seen: dict[str, object] = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen.keys()), loc="outside upper center",
                   ncols=min(ncols, len(seen)), handlelength=1.6, columnspacing=1.2)


def fig_outputs(a: Analysis) -> Figure | None:
    """Fig. 3a: every agent's output, the whole run and a zoom on the attack."""
    ys = [(i, a.ch.get(f"agent/{i}/y")) for i in a.agents]
    ys = [(i, y) for i, y in ys if y is not None and len(y)]
    if not ys:
        return None
    windows = _attack_windows(a)
    zoom = _zoom_range(a, windows)
    fig, ax = _figure(2.6, 1, 2 if zoom else 1, width_ratios=[1, 1] if zoom else None)
    colors = _agent_colors(len(a.agents))
    for col, panel in enumerate(ax[0]):
        for k, (i, y) in enumerate(ys):
            m = slice(None) if col == 0 else (y.t_sim >= zoom[0]) & (y.t_sim <= zoom[1])
            panel.plot(y.t_sim[m], y.values[m, 0], color=colors[k], lw=0.9,
                       label=f"$y_{{{i}}}$" if col == 0 and len(ys) <= 10 else None)
        _shade(panel, windows, "attack" if col == 0 else None)
        panel.set_xlabel("time $t$ [s]")
    ax[0, 0].set_ylabel("output $y_i$")
    ax[0, 0].set_title("(a) whole run", loc="left")
    if zoom:
        ax[0, 1].set_xlim(*zoom)
        ax[0, 1].set_title(f"(b) attack, t in [{zoom[0]:g}, {zoom[1]:g}] s", loc="left")
    _legend(fig)
    return fig


def _zoom_range(a: Analysis, windows: list[tuple[float, float]]) -> tuple[float, float] | None:
    """From 0.5 s before the first attack to 1 s after the last one, inside the run."""
    if not windows:
        return None
    return max(0.0, windows[0][0] - 0.5), min(a.duration_s, windows[-1][1] + 1.0)


def _status_window(a: Analysis, i: int) -> tuple[Array, Array, tuple[float, float]] | None:
    """Agent i's status rows from the armed detector (the start-up transient is outside the
    detector's scope, Assumption assum_obs) to 2 s after its last attack."""
    s = a.ch.get(f"agent/{i}/status")
    if s is None or len(s) == 0:
        return None
    row = _agent_row(a, i)
    start = row["armed_at_s"] if row["armed_at_s"] is not None else float(s.t_sim[0])
    if row["windows"]:
        start = max(start, row["windows"][0][0] - 1.0)
        end = min(a.duration_s, row["windows"][-1][1] + 2.0)
    else:
        end = a.duration_s
    m = (s.t_sim >= start) & (s.t_sim <= end)
    return s.t_sim[m], s.values[m], (start, end)


def fig_passivity(a: Analysis) -> Figure | None:
    """Fig. 2a: storage S, its rate dS/dt and the supply u^T yhat of the focus agent."""
    i = a.focus_agent()
    got = None if i is None else _status_window(a, i)
    if got is None:
        return None
    t, v, span = got
    row = _agent_row(a, i)
    fig, ax = _figure(3.4, 2, 1, sharex=True, height_ratios=[1, 1.6])
    top, bot = ax[0, 0], ax[1, 0]
    top.plot(t, v[:, F["S"]], color="k", lw=1.0, label=r"$S=\frac{1}{2}\hat{x}^T\hat{x}$")
    top.set_ylabel("storage $S$")
    bot.plot(t, v[:, F["dS"]], color="#9467bd", lw=0.8, label=r"$\dot S$")
    bot.plot(t, v[:, F["supply"]], color="#2ca02c", lw=1.2, label=r"$u^T\hat{y}$")
    violated = v[:, F["violation"]] > 0.5
    bot.fill_between(t, 0, 1, where=violated, transform=bot.get_xaxis_transform(),
                     color=ALARM_COLOR, alpha=0.15, lw=0,
                     label=r"inequality violated ($u^T\hat y < \dot S$)")
    bot.set_ylabel(r"$\dot S$, $u^T\hat y$")
    bot.set_xlabel("time $t$ [s]")
    for panel in (top, bot):
        _shade(panel, row["windows"], "attack" if panel is top else None)
        if row["detected_at_s"] is not None:
            panel.axvline(row["detected_at_s"], color="k", ls="--", lw=0.8,
                          label="detected" if panel is top else None)
    bot.set_xlim(*span)
    _legend(fig, 6)
    return fig


def fig_attack_estimate(a: Analysis) -> Figure | None:
    """Fig. 2b: the true injection u^a against the estimate uahat of the focus agent."""
    i = a.focus_agent()
    ua, s = a.ch.get(f"truth/{i}/ua"), a.ch.get(f"agent/{i}/status")
    if i is None or ua is None or s is None or len(ua) == 0 or len(s) == 0:
        return None
    row = _agent_row(a, i)
    nf = len(STATUS_FIELDS)
    p = min(ua.values.shape[1], s.values.shape[1] - nf)
    fig, ax = _figure(2.4)
    panel = ax[0, 0]
    for c in range(p):
        sub = f"{i}" if p == 1 else f"{i},{c + 1}"
        panel.plot(s.t_sim, s.values[:, nf + c], color="#1f77b4", lw=0.7, alpha=0.85,
                   label=f"$\\hat u^a_{{{sub}}}$ (estimate)")
        panel.plot(ua.t_sim, ua.values[:, c], color="#d62728", lw=1.5, zorder=3,
                   label=f"$u^a_{{{sub}}}$ (true)")
    defense = s.values[:, F["mode"]] > 0.5
    panel.fill_between(s.t_sim, 0, 1, where=defense, transform=panel.get_xaxis_transform(),
                       color=DEFENSE_COLOR, alpha=0.08, lw=0, label="defense mode")
    lo, hi = _zoom_range(a, row["windows"]) or (0.0, a.duration_s)
    panel.set_xlim(lo, min(a.duration_s, hi + 1.0))
    panel.set_xlabel("time $t$ [s]")
    panel.set_ylabel("actuator injection")
    _legend(fig)
    return fig


def _event_times(a: Analysis) -> list[tuple[int, Array]]:
    out = []
    for i in a.agents:
        m = a.ch.get(f"agent/{i}/meas")
        out.append((i, np.sort(m.t_sim) if m is not None else np.zeros(0)))
    return out


def fig_events(a: Analysis) -> Figure | None:
    """Fig. 3b: the event raster, one row of authenticated measurements per agent."""
    ev = _event_times(a)
    if not any(len(t) for _i, t in ev):
        return None
    fig, ax = _figure(0.9 + 0.22 * len(ev))
    panel = ax[0, 0]
    colors = _agent_colors(len(ev))
    panel.eventplot([t for _i, t in ev], lineoffsets=[i for i, _t in ev], linelengths=0.7,
                    linewidths=0.5, colors=colors)
    _shade(panel, _attack_windows(a))
    panel.set_yticks([i for i, _t in ev], [f"{i} ({len(t)})" for i, t in ev])
    panel.set_ylim(len(ev) + 0.6, 0.4)
    panel.set_ylabel("agent (events)")
    panel.set_xlabel("time $t$ [s]")
    panel.set_xlim(0, a.duration_s)
    panel.grid(axis="y", visible=False)
    _legend(fig)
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
    fig, ax = _figure(2.6)
    panel = ax[0, 0]
    colors = dict(zip(a.agents, _agent_colors(len(a.agents)), strict=True))
    per_agent = len(iets) <= 8
    if per_agent:
        for i, v in iets:
            panel.hist(v, bins=bins, histtype="step", color=colors[i], lw=1.1,
                       label=f"agent {i}")
    else:
        panel.hist(allv, bins=bins, color="0.5", label="all agents")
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
    _legend(fig, 4)
    return fig


def fig_modes(a: Analysis) -> Figure | None:
    """Mode timeline: attack windows, alarms and defense mode per agent."""
    rows = a.summary["agents"]
    if not rows:
        return None
    fig, ax = _figure(1.0 + 0.26 * len(rows))
    panel = ax[0, 0]
    end = a.duration_s
    for r in rows:
        i = r["id"]
        _bars(panel, r["windows"], i, 0.8, end, color=ATTACK["color"], alpha=0.18)
        _bars(panel, r["defense_intervals"], i + 0.12, 0.36, end, color=DEFENSE_COLOR)
        _bars(panel, r["alarms"], i - 0.22, 0.14, end, color=ALARM_COLOR)
        if r["detected_at_s"] is not None:
            panel.plot(r["detected_at_s"], i - 0.36, marker="v", color="k", ms=4, ls="")
        for t in r["false_alarm_times_s"]:
            panel.plot(t, i - 0.36, marker="x", color="#d62728", ms=5, ls="")
        for w in r["missed_windows"]:
            panel.text(w[1], i, " missed", va="center", ha="left", fontsize=7,
                       color=ATTACK["color"], bbox={"fc": "white", "ec": "none", "pad": 0.5})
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
        mpl.lines.Line2D([], [], marker="v", color="k", ls="", ms=4, label="true detection"),
        mpl.lines.Line2D([], [], marker="x", color="#d62728", ls="", ms=5, label="false alarm"),
    ], ncols=5, loc="outside upper center", handlelength=1.4)
    return fig


def _bars(ax, intervals: list, y: float, height: float, end: float, **kw: object) -> None:
    """Horizontal bars for (start, end-or-None) intervals; an open one runs to the end."""
    spans = [(s, (e if e is not None else end) - s) for s, e in intervals]
    if spans:
        ax.broken_barh(spans, (y - height / 2, height), **kw)


def _log_range(values: list[Array]) -> tuple[float, float] | None:
    """A log axis range holding every positive value, at least one decade wide."""
    pos = [v[v > 0] for v in values]
    pos = [p for p in pos if p.size]
    if not pos:
        return None
    lo, hi = min(p.min() for p in pos) / 1.5, max(p.max() for p in pos) * 1.5
    if hi / lo < 10:
        mid = np.sqrt(lo * hi)
        lo, hi = mid / np.sqrt(10), mid * np.sqrt(10)
    return lo, hi


def _plain_log_axis(axis) -> None:
    """Log ticks at 1, 2, 5 x 10^k labelled as plain numbers (0.2, 1, 50)."""
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    axis.set_minor_formatter(NullFormatter())


def _log_hist(panel, values_ms: Array, color: str,
              span: tuple[float, float] | None = None) -> None:
    """Histogram on a log time axis: robust to outliers decades above the bulk; p50 and
    p99 marked; values <= 0 (clock skew) cannot be placed and are counted in the corner."""
    v = np.asarray(values_ms, dtype=float)
    pos = v[v > 0]
    span = span or _log_range([v])
    if span is not None and pos.size:
        panel.hist(pos, bins=np.geomspace(*span, 60), color=color, alpha=0.75)
        for q, ls, lab in ((50, "-", "p50"), (99, "--", "p99")):
            panel.axvline(np.percentile(v, q, method="inverted_cdf"), color="k", ls=ls, lw=0.8,
                          label=lab)
        panel.set_xscale("log")
        panel.set_xlim(*span)
        _plain_log_axis(panel.xaxis)
        panel.set_yscale("log")
        panel.set_ylim(bottom=0.7)
    if pos.size < v.size:
        panel.text(0.02, 0.95, f"{v.size - pos.size} at <= 0 ms", transform=panel.transAxes,
                   va="top", fontsize=7)


def _link_latencies(a: Analysis, key: str) -> Array:
    parts = [latency_ms(s) for i in a.agents if (s := a.ch.get(f"agent/{i}/{key}")) is not None]
    return np.concatenate(parts) if parts else np.zeros(0)


def fig_latency(a: Analysis) -> Figure | None:
    """Histograms of every link's latency and of the end-to-end delay (networked runs)."""
    if a.latency["zero_by_construction"]:
        return None
    panels = [(link.name, _link_latencies(a, link.key)) for link in LINKS]
    panels = [(t, v) for t, v in panels if v.size]
    span = _log_range([v for _t, v in panels])
    e2e = end_to_end_samples(a.ch, a.agents, a.tick_s).wall_ms
    if e2e.size:
        panels.append(("end to end, wall clock", e2e))
    if not panels:
        return None
    cols = 3
    rows = -(-len(panels) // cols)
    fig, ax = _figure(1.9 * rows + 0.3, rows, cols)
    for k, panel in enumerate(ax.flat):
        if k >= len(panels):
            panel.set_visible(False)
            continue
        title, v = panels[k]
        is_e2e = k == len(panels) - 1 and e2e.size > 0
        _log_hist(panel, v, "#9467bd" if is_e2e else "#1f77b4", None if is_e2e else span)
        panel.set_title(title, fontsize=8)
        panel.set_xlabel("latency [ms]")
        if k % cols == 0:
            panel.set_ylabel("messages")
    _legend(fig)
    return fig


def fig_jitter(a: Analysis) -> Figure | None:
    """Tick lateness: per node from health (p50, p99, max) and per plant tick from y."""
    nodes = [n for n in a.jitter["nodes"] if n["lateness_max_ms"] is not None]
    plant = plant_lateness_samples(a.ch, a.agents, parse_t0_ns(a.run))
    if not nodes and plant is None:
        return None
    fig, ax = _figure(2.6, 1, 2 if nodes and plant is not None else 1)
    panels = iter(ax[0])
    if nodes:
        panel = next(panels)
        x = np.arange(len(nodes))
        for off, key, color in ((-0.27, "lateness_p50_ms", "#2ca02c"),
                                (0.0, "lateness_p99_ms", "#ff7f0e"),
                                (0.27, "lateness_max_ms", "#d62728")):
            panel.bar(x + off, [n[key] or 0.0 for n in nodes], 0.27, color=color,
                      label=f"node {key.split('_')[1]}")
        panel.set_xticks(x, [n["node"] for n in nodes], rotation=30, ha="right", fontsize=6.5)
        panel.set_yscale("log")
        _plain_log_axis(panel.yaxis)
        panel.set_ylabel("tick lateness [ms]")
        panel.set_title("(a) per process, health messages", loc="left")
    if plant is not None:
        panel = next(panels)
        tick_ms = a.tick_s * 1e3
        _log_hist(panel, plant, "#9467bd", _log_range([plant, np.array([tick_ms])]))
        panel.axvline(tick_ms, color="k", ls=":", lw=0.9, label="one tick")
        panel.set_xlabel("publication lateness of plant ticks [ms]")
        panel.set_ylabel("ticks")
        panel.set_title("(b) every plant tick", loc="left")
    _legend(fig)
    return fig


def fig_compare_spread(a: Analysis, b: Analysis) -> Figure | None:
    """Output spread max_i y_i - min_i y_i over time, this run against the other."""
    sa, sb = spread_series(a.ch, a.agents), spread_series(b.ch, b.agents)
    if sa is None or sb is None:
        return None
    fig, ax = _figure(2.6)
    panel = ax[0, 0]
    panel.plot(*sa, color="#1f77b4", lw=1.0, label=f"this run: {a.label}")
    panel.plot(*sb, color="#d62728", lw=1.0, ls="--", label=f"other: {b.label}")
    _shade(panel, _attack_windows(a))
    panel.set_yscale("log")
    panel.set_xlabel("time $t$ [s]")
    panel.set_ylabel(r"spread $\max_i y_i - \min_i y_i$")
    _legend(fig, 2)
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


def _focus(a: Analysis) -> str:
    i = a.focus_agent()
    return f"agent {i} (the first attacked agent to be detected)" if i else "no attacked agent"


FIGURES = (
    FigureSpec("outputs", "Outputs of all agents (paper Fig. 3a)",
               lambda a: "Plant outputs y_i as recorded on agent/<i>/y; red bands: attack "
               "active on at least one agent (non-zero true injection). Right: zoom on the "
               "attack." + _colour_note(a), fig_outputs),
    FigureSpec("passivity", "Passivity terms (paper Fig. 2a)",
               lambda a: f"{_focus(a)}: storage S, dS/dt and the supply u^T yhat (status "
               "fields S, dS, supply); orange: the detector's inequality is violated; dashed: "
               "first alarm. Shown from the arming of the detector.", fig_passivity),
    FigureSpec("attack_estimate", "True injection and its estimate (paper Fig. 2b)",
               lambda a: f"{_focus(a)}: true injection u^a (truth/<i>/ua) and the "
               "controller's estimate uahat (status); blue band: defense mode, the only mode "
               "in which the estimator runs.", fig_attack_estimate),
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
    FigureSpec("latency", "Link latency",
               lambda a: "Receive minus send time of every message per link, all agents "
               "pooled, log scale; solid p50, dashed p99. Last panel: wall time from the "
               "plant tick whose output fired an event to the plant tick that applied the "
               "response.", fig_latency),
    FigureSpec("jitter", "Tick lateness",
               lambda a: "Left: each process's tick lateness from its health messages "
               "(p50: median of windows; p99 and max: worst window). Right: publication "
               "lateness of every plant tick against its absolute deadline.", fig_jitter),
)


def render(a: Analysis, other: Analysis | None = None) -> list[Rendered]:
    """Every figure the recording supports, in the report's order."""
    out = []
    with mpl.rc_context(STYLE):
        for spec in FIGURES:
            fig = spec.draw(a)
            if fig is not None:
                out.append(Rendered(spec.name, spec.title, spec.caption(a), _png(fig)))
        if other is not None:
            fig = fig_compare_spread(a, other)
            if fig is not None:
                out.append(Rendered("compare_spread", "Output spread, both runs",
                                    "Output spread over time of this run (solid) and the "
                                    "other (dashed), log scale; red: attack active.",
                                    _png(fig)))
    return out

