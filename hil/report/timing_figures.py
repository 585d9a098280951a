"""The report's timing figures: latency per link and agent (histograms, CDFs, latency over
the run) and tick lateness (jitter), from the recording's send and receive times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator

from hil.report.analysis import Analysis
from hil.report.canvas import (
    new_figure,
)
from hil.report.jitter import parse_t0_ns, plant_lateness_samples
from hil.report.latency import LINKS, end_to_end_samples, latency_ms, link_series
from hil.report.marks import (
    LINK_COLORS,
    agent_colors,
    attack_windows,
    legend,
    shade,
)

Array = np.ndarray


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


def _plain_log_axis(axis, span: tuple[float, float] | None = None) -> None:
    """Log ticks labelled as plain numbers (0.2, 1, 50): at 1, 2, 5 x 10^k over at most
    two decades of span; over more, at every decade (their labels would collide), with
    unlabelled minor ticks at 2 and 5 x 10^k (the eight of matplotlib's default are a
    third of a log figure's drawing time and of its SVG)."""
    if span is None:
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    else:
        decades = np.log10(span[1] / span[0])
        # numticks above the decade count: else, on a short axis, LogLocator skips decades,
        # and with several subs it then gives no tick at all.
        numticks = int(np.ceil(decades)) + 2
        wide = decades > 2
        axis.set_major_locator(LogLocator(base=10, subs=(1.0,) if wide else (1.0, 2.0, 5.0),
                                          numticks=numticks))
        axis.set_minor_locator(LogLocator(base=10, subs=(2.0, 5.0), numticks=numticks)
                               if wide else NullLocator())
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
        panel.hist(pos, bins=np.geomspace(*span, 60), color=color, alpha=0.75,
                   histtype="stepfilled")
        for q, ls, lab in ((50, "-", "p50"), (99, "--", "p99")):
            panel.axvline(np.percentile(v, q, method="inverted_cdf"), color="k", ls=ls, lw=0.8,
                          label=lab)
        panel.set_xscale("log")
        panel.set_xlim(*span)
        _plain_log_axis(panel.xaxis, span)
        panel.set_yscale("log")
        panel.set_ylim(bottom=0.7)
        _plain_log_axis(panel.yaxis, panel.get_ylim())
    if pos.size < v.size:
        panel.text(0.02, 0.95, f"{v.size - pos.size} at <= 0 ms", transform=panel.transAxes,
                   va="top", fontsize=7)


@dataclass
class _LinkSamples:
    """One link's messages per agent: scenario time t_sim and latency (hil.report.latency)."""

    name: str
    key: str
    agents: list[int]
    t: list[Array]
    ms: list[Array]

    @property
    def pooled(self) -> Array:
        return np.concatenate(self.ms)


def _link_samples(a: Analysis) -> list[_LinkSamples]:
    """Every link that carried a message in a networked run (none in a simulated one)."""
    if a.latency["zero_by_construction"]:
        return []
    out = []
    for link in LINKS:
        got = link_series(a.ch, link, a.agents)
        if got:
            out.append(_LinkSamples(link.name, link.key, [i for i, _s in got],
                                    [s.t_sim for _i, s in got], [latency_ms(s) for _i, s in got]))
    return out


def fig_latency(a: Analysis) -> Figure | None:
    """Histograms of every link's latency and of the end-to-end delay (networked runs)."""
    links = _link_samples(a)
    panels = [(ln.name, ln.pooled) for ln in links]
    span = _log_range([v for _t, v in panels])
    e2e = end_to_end_samples(a.ch, a.agents, a.tick_s).wall_ms if links else np.zeros(0)
    if e2e.size:
        panels.append(("end to end, wall clock", e2e))
    if not panels:
        return None
    cols = 3
    rows = -(-len(panels) // cols)
    fig, ax = new_figure(1.9 * rows + 0.3, rows, cols)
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
    legend(fig)
    return fig


def _short(link_name: str) -> str:
    """A link's name short enough for the title of a third of the page."""
    return link_name.replace("neighbour controllers", "neighbours")


def _ecdf(ax, values_ms: Array, **kw: object) -> None:
    """Empirical CDF on a log axis: the fraction of messages at or below each latency.
    Values <= 0 (two hosts' clocks) cannot be placed: the curve starts at their share."""
    v = np.asarray(values_ms, dtype=float)
    pos = np.sort(v[v > 0])
    if pos.size:
        frac = (v.size - pos.size + np.arange(1, pos.size + 1)) / v.size
        # Steps show each of a few hundred messages; past that they are narrower than the
        # decimation's columns (hil.report.canvas) and would only double the vertices.
        steps = "steps-post" if pos.size <= 300 else "default"
        ax.plot(pos, frac, drawstyle=steps, **kw)


def _cdf_axes(ax, span: tuple[float, float]) -> None:
    ax.set_xscale("log")
    ax.set_xlim(*span)
    _plain_log_axis(ax.xaxis, span)
    ax.set_ylim(0, 1.02)
    for q in (0.5, 0.99):
        ax.axhline(q, color="0.45", ls=":", lw=0.7)


def fig_latency_cdf(a: Analysis) -> Figure | None:
    """Empirical CDFs of link latency on a log axis: (a) the links compared, all agents
    pooled, with the end-to-end wall time; then one panel per link, one curve per agent."""
    links = _link_samples(a)
    if not links:
        return None
    e2e = end_to_end_samples(a.ch, a.agents, a.tick_s).wall_ms
    span = _log_range([ln.pooled for ln in links] + [e2e])
    rows, cols = -(-(len(links) + 1) // 3), min(3, len(links) + 1)
    fig, ax = new_figure(1.75 * rows + 0.45, rows, cols, sharex=True, sharey=True)
    panels = list(ax.flat)
    first = panels[0]
    for ln in links:
        _ecdf(first, ln.pooled, color=LINK_COLORS[ln.key], lw=1.1, label=_short(ln.name))
    _ecdf(first, e2e, color="k", ls="--", lw=1.0, label="end to end (wall)")
    first.set_title("(a) links, all agents", loc="left", fontsize=7.5)
    colors = dict(zip(a.agents, agent_colors(len(a.agents)), strict=True))
    many = len(a.agents) > 10
    for k, (ln, panel) in enumerate(zip(links, panels[1:], strict=False)):
        for i, v in zip(ln.agents, ln.ms, strict=True):
            _ecdf(panel, v, color=colors[i], lw=0.5 if many else 0.9,
                  label=None if many else f"agent {i}")
        panel.set_title(f"({chr(ord('b') + k)}) {_short(ln.name)}", loc="left", fontsize=7.5)
    for k, panel in enumerate(panels):
        if k > len(links):
            panel.set_visible(False)
            continue
        _cdf_axes(panel, span)
        if k % cols == 0:
            panel.set_ylabel("fraction at or below")
        if k + cols > len(links):
            panel.set_xlabel("latency [ms]")
            panel.tick_params(labelbottom=True)
    legend(fig, 4)
    return fig


def _binned_p50(t: Array, v: Array, lo: float, hi: float, bins: int) -> tuple[Array, Array]:
    """Median (nearest rank) of v in each of bins equal slices of [lo, hi] of t, at the
    slices' centres; empty slices are left out."""
    width = (hi - lo) / bins
    b = np.clip(np.floor((t - lo) / width), 0, bins - 1).astype(np.int64)
    o = np.lexsort((v, b))
    b, v = b[o], v[o]
    starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    counts = np.diff(np.r_[starts, len(b)])
    return lo + (b[starts] + 0.5) * width, v[starts + (counts - 1) // 2]


#: Slices of the run over which the latency-over-time figure takes its running median.
TIME_BINS = 200


def fig_latency_time(a: Analysis) -> Figure | None:
    """Latency of every message against its scenario time t_sim, one row per link, with
    the attack windows: spikes line up with the attacks, and with each other across links.
    The dots are one rasterized layer (a 1 kHz run has hundreds of thousands)."""
    links = _link_samples(a)
    if not links:
        return None
    span = _log_range([ln.pooled for ln in links])
    colors = dict(zip(a.agents, agent_colors(len(a.agents)), strict=True))
    windows = attack_windows(a)
    fig, ax = new_figure(0.55 + 1.05 * len(links), len(links), 1, sharex=True, sharey=True)
    for k, (ln, panel) in enumerate(zip(links, ax[:, 0], strict=True)):
        t, v = np.concatenate(ln.t), ln.pooled
        c = np.concatenate([np.tile(colors[i], (len(x), 1)) for i, x in zip(
            ln.agents, ln.t, strict=True)])
        pos = v > 0
        # Not antialiased: a few flat colours make the layer's image a fraction of the size.
        panel.scatter(t[pos], v[pos], s=1.5, c=c[pos], lw=0, rasterized=True,
                      antialiased=False)
        if pos.any():
            panel.plot(*_binned_p50(t[pos], v[pos], 0.0, a.duration_s, TIME_BINS), color="k",
                       lw=0.7, label="median" if k == 0 else None)
        shade(panel, windows, "attack (any agent)" if k == 0 else None)
        panel.set_title(ln.name, loc="left", fontsize=8, pad=2)
        panel.set_ylabel("[ms]")
    panel = ax[0, 0]
    panel.set_yscale("log")
    if span:
        panel.set_ylim(*span)
        _plain_log_axis(panel.yaxis, span)
    panel.set_xlim(0, a.duration_s)
    ax[-1, 0].set_xlabel("scenario time $t$ of the message [s]")
    if len(a.agents) <= 10:
        for i in a.agents:
            panel.plot([], [], ls="", marker="o", ms=3, color=colors[i], label=f"agent {i}")
    legend(fig, 7)
    return fig


def fig_jitter(a: Analysis) -> Figure | None:
    """Tick lateness: per node from health (p50, p99, max) and per plant tick from y."""
    nodes = [n for n in a.jitter["nodes"] if n["lateness_max_ms"] is not None]
    plant = plant_lateness_samples(a.ch, a.agents, parse_t0_ns(a.run))
    if not nodes and plant is None:
        return None
    fig, ax = new_figure(2.6, 1, 2 if nodes and plant is not None else 1)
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
    legend(fig)
    return fig
