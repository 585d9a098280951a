"""Latency, loss and end-to-end figures are exactly those built into the synthetic run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.report.latency import LINKS, distribution, sequence_loss
from tests.report.conftest import Synthetic

#: hil.recording reads times through float64: at epoch-ns magnitudes (1.7e18) one ulp is
#: 256 ns, so a recorded latency is exact to within 2 ulp.
TIME_ULP_MS = 256e-6 * 2


def nearest_rank(values: list[float], p: float) -> float:
    """The textbook definition, independent of numpy: the ceil(p n / 100)-th smallest."""
    s = sorted(values)
    return s[max(0, math.ceil(p / 100 * len(s)) - 1)]


def test_sequence_loss_counts_gaps_duplicates_and_reordering() -> None:
    assert sequence_loss(np.array([3, 4, 6, 6, 5, 9])) == {
        "lost": 2, "duplicates": 1, "reordered": 1}
    assert sequence_loss(np.array([], dtype=np.int64)) == {
        "lost": 0, "duplicates": 0, "reordered": 0}


def test_distribution_is_nearest_rank() -> None:
    d = distribution(np.arange(1, 101, dtype=float))
    assert (d["p50_ms"], d["p90_ms"], d["p99_ms"], d["max_ms"]) == (50, 90, 99, 100)
    assert sum(d["histogram"]["counts"]) == 100
    assert distribution(np.zeros(0)) == {"count": 0}


@pytest.mark.parametrize("link", LINKS, ids=lambda link: link.key)
def test_link_figures_are_the_constructed_ones(synthetic: Synthetic, link) -> None:
    row = next(r for r in synthetic.analysis.latency["links"] if r["key"].endswith(link.key))
    want = synthetic.expected.latency_ms[link.key]
    assert row["count"] == len(want)
    assert row["lost"] == synthetic.expected.lost[link.key]
    assert row["duplicates"] == synthetic.expected.duplicates.get(link.key, 0)
    assert row["reordered"] == synthetic.expected.reordered.get(link.key, 0)
    for p in (50, 90, 99):
        assert row[f"p{p}_ms"] == pytest.approx(nearest_rank(want, p), abs=TIME_ULP_MS)
    assert row["max_ms"] == pytest.approx(max(want), abs=TIME_ULP_MS)


def test_known_percentiles_of_the_event_link(synthetic: Synthetic) -> None:
    """meas latencies are 300 + j us for event j of each agent; agent 2 lost event 50, so
    of the 199 the 100th smallest is j = 49, the 180th j = 90 and the 198th j = 99."""
    row = next(r for r in synthetic.analysis.latency["links"] if r["key"].endswith("/meas"))
    got = [row[k] for k in ("p50_ms", "p90_ms", "p99_ms", "max_ms")]
    assert got == pytest.approx([0.349, 0.390, 0.399, 0.399], abs=TIME_ULP_MS)
    assert row["per_agent"]["2"]["lost"] == 1 and row["per_agent"]["1"]["lost"] == 0
    assert row["loss_ratio"] == pytest.approx(1 / 200)


def test_end_to_end_in_ticks(synthetic: Synthetic) -> None:
    e = synthetic.analysis.latency["end_to_end"]
    want = synthetic.expected.e2e_ticks
    assert e["events"] == len(want) and e["unmatched_events"] == 0
    t = e["ticks"]
    assert (t["count"], t["min_ticks"], t["max_ticks"]) == (len(want), 2, 3)
    for p in (50, 90, 99):
        assert t[f"p{p}_ticks"] == nearest_rank(want, p)
    assert e["resolution_ms"] == pytest.approx(1.0)
    assert e["wall"]["p50_ms"] == pytest.approx(2.0, abs=TIME_ULP_MS)
    stages = e["stages_p50_ms"]
    # u leaves 600 us after the deadline; event j arrives 450 + j us after it (median j 49)
    assert stages["controller computes"] == pytest.approx(0.101, abs=TIME_ULP_MS)
    assert stages["controller -> attacker"] == pytest.approx(0.4, abs=TIME_ULP_MS)
    assert stages["plant waits for its tick"] == pytest.approx(0.75, abs=TIME_ULP_MS)
    assert not synthetic.analysis.latency["zero_by_construction"]
