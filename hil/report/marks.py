"""What the report's figures share: colours, the attack windows and their shading, one legend
per figure."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

from hil.report.analysis import Analysis
from hil.report.latency import LINKS

Array = np.ndarray


ATTACK = {"color": "#d62728", "alpha": 0.10, "lw": 0}
DEFENSE_COLOR = "#1f77b4"
ALARM_COLOR = "#ff7f0e"
#: One colour per link kind (not tab10: that is the agents' palette).
LINK_COLORS = dict(zip((link.key for link in LINKS),
                       (mpl.colormaps["Dark2"](k) for k in range(len(LINKS))), strict=True))
#: Events of a raster above which it is drawn as one image inside the SVG.
DENSE_EVENTS = 1500


def agent_colors(n: int) -> list:
    """tab10 for a paper-sized team, a sequential map for larger ones."""
    cmap = mpl.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(k if n <= 10 else k / max(1, n - 1)) for k in range(n)]


def attack_windows(a: Analysis) -> list[tuple[float, float]]:
    """Union of every agent's attack windows (the shaded bands of the time plots)."""
    ws = sorted(tuple(w) for r in a.summary["agents"] for w in r["windows"])
    out: list[list[float]] = []
    for s, e in ws:
        if out and s <= out[-1][1]:
            out[-1][1] = max(out[-1][1], e)
        else:
            out.append([s, e])
    return [(s, e) for s, e in out]


def shade(ax, windows: list[tuple[float, float]], label: str | None = "attack active") -> None:
    for k, (s, e) in enumerate(windows):
        ax.axvspan(s, e, **ATTACK, label=label if k == 0 else None)


def agent_row(a: Analysis, i: int) -> dict:
    return next(r for r in a.summary["agents"] if r["id"] == i)


def legend(fig: Figure, ncols: int = 6) -> None:
    """One legend above the plot for every labelled artist of every axes (first label
    wins, so small multiples label each of their artists and get each entry once)."""
    seen: dict[str, object] = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen.keys()), loc="outside upper center",
                   ncols=min(ncols, len(seen)), handlelength=1.6, columnspacing=1.2)
