"""The drawing machinery of the report's figures: page-sized matplotlib figures on an Agg
canvas, small multiples, decimation of long traces, and output as PNG and as inline SVG.

Figures are sized for a paper's appendix: 6.5 in wide (a full text width), 8-9 pt text.
No pyplot: a Figure on an Agg canvas touches no global state and needs no display.

Each figure is written twice from the same drawing: a PNG at 200 dpi (the file next to the
HTML, for pasting) and an SVG inlined in the HTML page (vector, so the browser zooms it
without blur). Before either is written, long traces are decimated (``decimate_lines``):

* **the rule**: the width of every axes is cut into columns of 1/COLUMNS_PER_IN inch; a line
  with more than two vertices per column keeps, of each run of consecutive vertices that
  fall in one column, the vertex of least and the vertex of greatest y, in drawing order.
  Columns are taken in display space, so a log axis is cut evenly on the page too. A
  vertex that is not finite (a gap) is kept as it is.
* **why it is faithful**: every column keeps its vertical extent, so every spike of a 1 kHz
  trace stays where it was; what is lost is detail narrower than a column, finer than the
  PNG's pixel pairs and than the page's pixels at 100 %.
* the axes' limits are frozen first, so no axis moves because of it.

Dense layers of markers (an event raster, the latency of every message) are drawn with
``rasterized=True`` instead: inside the SVG they are one image, whatever their count.
"""

from __future__ import annotations

import io
import math
import re

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

Array = np.ndarray
WIDTH_IN = 6.5
DPI = 200
#: Resolution of the rasterized layers inside an SVG (their pixels are the only ones in it).
SVG_RASTER_DPI = 150
#: Decimation columns per inch of axes width (see the module docstring).
COLUMNS_PER_IN = 120
#: Small multiples: at most this many panels a row, and a figure at most this tall.
MAX_COLS = 6
MAX_HEIGHT_IN = 9.0
STYLE = {
    "font.family": "DejaVu Sans", "mathtext.fontset": "dejavusans",
    "font.size": 8.5, "axes.titlesize": 9, "axes.labelsize": 8.5, "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5, "ytick.labelsize": 7.5, "axes.grid": True, "grid.alpha": 0.3,
    "grid.linewidth": 0.5, "lines.linewidth": 1.0, "axes.spines.top": False,
    "axes.spines.right": False, "legend.frameon": False, "figure.dpi": 100,
    # Text as text: a page searchable for "agent 3", and a tenth of the bytes of glyph paths.
    "svg.fonttype": "none",
    # The same drawing gives the same bytes (ids are hashes salted with this).
    "svg.hashsalt": "hil-report",
}
#: Panels narrower than this (many agents a row) get smaller type: NARROW_PT for ticks,
#: one point more for titles.
NARROW_IN = 1.6
NARROW_PT = 6.0


def new_figure(height_in: float, rows: int = 1, cols: int = 1,
               **kw: object) -> tuple[Figure, Array]:
    """A page-wide figure with a grid of axes (always a 2-D array)."""
    fig = Figure(figsize=(WIDTH_IN, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)


def grid(n: int) -> tuple[int, int]:
    """(rows, columns) of n small multiples: about 1.5 times wider than tall, at most
    MAX_COLS a row (5 agents: 2 x 3; 24 agents: 4 x 6)."""
    cols = max(1, min(n, MAX_COLS, math.ceil(math.sqrt(1.5 * n))))
    return -(-n // cols), cols


def small_multiples(n: int, height_ratios: tuple[float, ...] = (1.0,), cell_aspect: float = 0.62,
                    sharey: bool = False) -> tuple[Figure, list[list[Axes]]]:
    """One cell per item (agent) in a ``grid(n)``, each a stack of axes with these height
    ratios, all sharing one x axis (and one y axis with sharey, labelled in the first
    column only). A cell is cell_aspect times as tall as it is wide
    (within 1.2-2.4 in), and the figure at most MAX_HEIGHT_IN tall. Only the lowest cell
    of each column labels its time axis; narrow panels (``is_narrow``) get smaller ticks."""
    rows, cols = grid(n)
    cell_w = WIDTH_IN / cols
    cell_h = min(2.4, max(1.2, cell_aspect * cell_w * len(height_ratios) ** 0.5))
    fig = Figure(figsize=(WIDTH_IN, min(MAX_HEIGHT_IN, rows * cell_h + 0.45)),
                 layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(h_pad=0.02, w_pad=0.02, hspace=0.02, wspace=0.02)
    outer = fig.add_gridspec(rows, cols)
    cells: list[list[Axes]] = []
    first: Axes | None = None
    for k in range(n):
        left = k % cols == 0
        sub = outer[k // cols, k % cols].subgridspec(len(height_ratios), 1,
                                                     height_ratios=height_ratios)
        cell = []
        for j in range(len(height_ratios)):
            cell.append(fig.add_subplot(sub[j, 0], sharex=first,
                                        sharey=first if sharey else None))
            first = first or cell[0]
        lowest = k + cols >= n
        for j, ax in enumerate(cell):
            ax.tick_params(labelbottom=lowest and j == len(cell) - 1,
                           labelleft=left or not sharey)
            if is_narrow(n):
                ax.tick_params(labelsize=NARROW_PT)
        cells.append(cell)
    return fig, cells


def is_narrow(n: int) -> bool:
    """Whether n small multiples make panels narrower than NARROW_IN."""
    return WIDTH_IN / grid(n)[1] < NARROW_IN


def title_pt(n: int) -> float:
    """Title size of a panel of n small multiples."""
    return NARROW_PT + 1 if is_narrow(n) else 8.0


def envelope(col: Array, y: Array) -> Array:
    """Indices of the vertices kept by the min/max rule of the module docstring, given
    each vertex's column and y: per run of one column, its least and greatest y, in order;
    a non-finite vertex is a run of its own (a gap in the line stays a gap)."""
    n = len(y)
    if n < 3:
        return np.arange(n)
    fin = np.isfinite(y) & np.isfinite(col)
    c = np.where(fin, col, 0)
    starts = np.r_[True, (c[1:] != c[:-1]) | ~fin[1:] | ~fin[:-1]]
    run = np.cumsum(starts) - 1
    first = np.flatnonzero(starts)
    last = np.r_[first[1:], n] - 1
    # Runs are contiguous, so after sorting by (run, y) each run keeps its positions.
    order = np.lexsort((np.where(fin, y, 0.0), run))
    return np.unique(np.concatenate([order[first], order[last]]))


def _plain_line(line: Line2D) -> bool:
    """A line without markers: markers are data points and must all stay."""
    return line.get_marker() in (None, "", " ", "None", "none") and line.get_linestyle() not in (
        "None", "none", "", " ")


def decimate_lines(fig: Figure) -> None:
    """Apply the min/max rule (module docstring) to every long line of the figure."""
    px_per_col = fig.dpi / COLUMNS_PER_IN
    for ax in fig.axes:
        lines = [ln for ln in ax.lines if _plain_line(ln)]
        width_cols = ax.get_window_extent().width / px_per_col
        long = [ln for ln in lines if len(ln.get_xydata()) > 2 * width_cols]
        if not long:
            continue
        ax.set_xlim(ax.get_xlim())
        ax.set_ylim(ax.get_ylim())
        for ln in long:
            xy = np.asarray(ln.get_xydata(), dtype=float)
            with np.errstate(invalid="ignore", divide="ignore"):
                px = ln.get_transform().transform(xy)[:, 0]
                col = np.floor(px / px_per_col)
            keep = envelope(col, xy[:, 1])
            ln.set_data(xy[keep, 0], xy[keep, 1])


_PATH = re.compile(r' d="([^"]*)"')
_DIGITS = re.compile(r"(\.\d\d)\d+")
_REF = re.compile(r'(href="#|url\(#)')
_ID = re.compile(r' id="([^"]+)"')
#: matplotlib's own names: of its groups (axes_1, line2d_7) and hashes (image11e3706dc5,
#: equal for equal images). Those that nothing references are dropped.
_AUTO_ID = re.compile(r"[\w.]+_\d+|[a-z]+[0-9a-f]{10}")
_NOISE = re.compile(r"<!--.*?-->|(?<=>)\s+(?=<)", re.S)
_SIZE = re.compile(r'<svg([^>]*?) width="[^"]*" height="[^"]*"')


def _short_path(m: re.Match) -> str:
    """Path data to 0.01 pt (1/7200 in, far below any zoom's pixel) on one line: matplotlib
    writes six decimals and a newline a vertex, half of a figure's bytes."""
    return ' d="' + _DIGITS.sub(r"\1", m.group(1)).replace(" \n", " ") + '"'


def inline_svg(svg: str, scope: str) -> str:
    """matplotlib's SVG as an element for an HTML page: no XML prolog, comments or
    indentation; ids prefixed with scope (they repeat from figure to figure, and a page
    must hold each once), matplotlib's unreferenced group names dropped, gids (``agent-3``)
    kept; its style sheet limited to itself; no fixed size (CSS gives its width); path
    data rounded (``_short_path``)."""
    body = _NOISE.sub("", svg[svg.index("<svg"):])
    body = _PATH.sub(_short_path, body)
    used = set(re.findall(r'(?:href="#|url\(#)([^"\)]+)', body))

    def scoped(m: re.Match) -> str:
        x = m.group(1)
        return "" if x not in used and _AUTO_ID.fullmatch(x) else f' id="{scope}-{x}"'

    body = _REF.sub(lambda m: f"{m.group(1)}{scope}-", _ID.sub(scoped, body))
    body = _SIZE.sub(rf'<svg\1 id="svg-{scope}"', body, count=1)
    return body.replace("*{stroke-linejoin", f"#svg-{scope} *{{stroke-linejoin", 1)


def finish(fig: Figure, scope: str) -> tuple[bytes, str]:
    """The figure as PNG bytes and as an inline SVG element, from one layout and one
    decimation (so the two show the same thing)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
    # The layout is done: saving twice must neither redo it nor move anything.
    fig.set_layout_engine("none")
    decimate_lines(fig)
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=DPI)
    svg = io.StringIO()
    fig.savefig(svg, format="svg", dpi=SVG_RASTER_DPI,
                metadata={"Date": None, "Creator": None, "Format": None, "Type": None})
    return png.getvalue(), inline_svg(svg.getvalue(), scope)
