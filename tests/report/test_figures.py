"""The figures' machinery: small multiples, the min/max decimation, inline SVG; and what
the synthetic run's figures and latency tables show."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib as mpl
import numpy as np
import pytest

from hil.report import tables
from hil.report.canvas import (
    COLUMNS_PER_IN,
    MAX_HEIGHT_IN,
    STYLE,
    WIDTH_IN,
    envelope,
    finish,
    grid,
    new_figure,
    small_multiples,
)
from hil.report.figures import _mask_intervals
from hil.report.timing_figures import _binned_p50
from tests.report.conftest import Synthetic


@pytest.mark.parametrize(("n", "shape"), [(1, (1, 1)), (2, (1, 2)), (5, (2, 3)), (8, (2, 4)),
                                          (24, (4, 6)), (40, (7, 6))])
def test_grid_of_small_multiples(n: int, shape: tuple[int, int]) -> None:
    assert grid(n) == shape


@pytest.mark.parametrize("n", [5, 24, 40])
def test_small_multiples_stay_page_sized(n: int) -> None:
    fig, cells = small_multiples(n, (1.0, 1.6))
    w, h = fig.get_size_inches()
    assert w == WIDTH_IN and h <= MAX_HEIGHT_IN
    assert len(cells) == n and all(len(c) == 2 for c in cells)
    # one time axis for all: moving one panel moves every other
    cells[0][0].set_xlim(3, 4)
    assert all(ax.get_xlim() == (3, 4) for c in cells for ax in c)


def test_envelope_keeps_every_spike_in_two_vertices_a_column() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(size=100_000)
    spikes = [123, 50_000, 99_998]
    y[spikes] = [40.0, -40.0, 55.0]
    col = np.arange(y.size) // 1000  # 100 columns
    keep = envelope(col, y)
    assert len(keep) <= 200 and np.all(np.diff(keep) > 0)  # in drawing order
    assert set(spikes) <= set(keep.tolist())
    for c in range(100):  # each column keeps its extent
        block = y[c * 1000:(c + 1) * 1000]
        kept = y[keep[col[keep] == c]]
        assert kept.min() == block.min() and kept.max() == block.max()


def test_envelope_keeps_gaps() -> None:
    y = np.ones(1000)
    y[500] = np.nan
    keep = envelope(np.arange(1000) // 100, y)
    assert 500 in keep and np.isnan(y[keep]).sum() == 1


def test_long_traces_are_decimated_without_moving_the_axes() -> None:
    t = np.linspace(0, 10, 50_001)
    y = np.sin(40 * t)
    y[25_000] = 9.0
    with mpl.rc_context(STYLE):
        fig, ax = new_figure(2.0)
        (line,) = ax[0, 0].plot(t, y)
        before = ax[0, 0].get_xlim(), ax[0, 0].get_ylim()
        png, svg = finish(fig, "test")
    assert (ax[0, 0].get_xlim(), ax[0, 0].get_ylim()) == before
    n = len(line.get_xdata())
    assert n <= 2 * WIDTH_IN * COLUMNS_PER_IN and 9.0 in line.get_ydata()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and svg.startswith("<svg")
    assert len(svg) < 60_000  # the 50k vertices would be a megabyte


def _svg(label: str) -> str:
    with mpl.rc_context(STYLE):
        fig, ax = new_figure(1.5)
        ax[0, 0].plot([0, 1], [0, 1], marker="o")
        ax[0, 0].set_gid("agent-1")
        return finish(fig, label)[1]


def test_inline_svgs_share_a_page_without_clashing_ids() -> None:
    page = _svg("one") + _svg("two")
    ids = re.findall(r' id="([^"]+)"', page)
    assert len(ids) == len(set(ids))
    assert {"svg-one", "svg-two", "one-agent-1", "two-agent-1"} <= set(ids)
    refs = re.findall(r'(?:href="#|url\(#)([^"\)]+)', page)
    assert refs and set(refs) <= set(ids)
    assert "<?xml" not in page and "<!DOCTYPE" not in page
    assert not re.search(r"<svg[^>]* width=", page)  # CSS sizes it
    assert "#svg-one *{stroke-linejoin" in page  # its style sheet is its own


def test_mask_intervals_merge_what_a_column_cannot_separate() -> None:
    t = np.arange(0, 1, 0.001)
    mask = (t >= 0.2) & (t < 0.3) | (t >= 0.302) & (t < 0.4) | (t >= 0.7) & (t < 0.8)
    got = _mask_intervals(t, mask, merge_s=0.005)
    assert got == [pytest.approx((0.2, 0.4)), pytest.approx((0.7, 0.8))]
    assert _mask_intervals(t, np.zeros_like(t, bool), 0.005) == []


def test_binned_median_is_nearest_rank_per_slice() -> None:
    t = np.array([0.1, 0.2, 0.3, 1.5, 1.6])
    v = np.array([5.0, 1.0, 3.0, 7.0, 9.0])
    x, p50 = _binned_p50(t, v, 0.0, 2.0, 2)
    assert x.tolist() == [0.5, 1.5] and p50.tolist() == [3.0, 7.0]


def test_every_agent_has_a_panel_in_the_paper_figures(synthetic_report: Path) -> None:
    page = (synthetic_report / "report.html").read_text()
    for fig in ("passivity", "attack_estimate"):
        for i in (1, 2):
            assert f'id="{fig}-agent-{i}"' in page, (fig, i)
    for fig in ("latency_cdf", "latency_time"):
        assert f'id="svg-{fig}"' in page


def test_latency_per_agent_table(synthetic: Synthetic) -> None:
    t = tables.latency_per_agent(synthetic.analysis)
    assert t is not None and [r[0] for r in t.rows] == ["1", "2"]
    links = synthetic.analysis.latency["links"]
    assert [g for g, _span in t.groups[1:]] == [r["link"] for r in links]
    meas = [r["link"] for r in links].index("gateway -> controller")
    want = links[meas]["per_agent"]["2"]
    assert t.rows[1][1 + 2 * meas:3 + 2 * meas] == [f"{want['p50_ms']:.2f}",
                                                   f"{want['p99_ms']:.2f}"]


def test_no_developer_tables_on_the_page(synthetic_report: Path) -> None:
    page = (synthetic_report / "report.html").read_text()
    assert "JSON keys tried" not in page and "read as" not in page
    assert "Health fields" not in page
    # every table can scroll sideways in its own box on a narrow window
    assert page.count("<table>") == page.count('<div class="scroll"><table>') > 0
