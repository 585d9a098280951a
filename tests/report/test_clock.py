"""Clock offset between hosts from two opposite links (hil.report.clock)."""

from __future__ import annotations

from hil.nodes.stats import Histogram, NodeStats
from hil.report.clock import estimate


def _health(node_stats: NodeStats) -> dict:
    return node_stats.as_dict()


def test_offset_is_half_the_difference_of_the_opposite_minima() -> None:
    """Control host 400 us ahead; true delays 150 us each way plus queueing on some."""
    theta, true = 400_000, 150_000
    health = {}
    for i in (1, 2):
        ctl, plant = NodeStats(), NodeStats()
        for k, queue in enumerate((0, 30_000, 900_000)):
            t = 10**9 * k
            ctl.received("meas", t, t + true + queue + theta)  # receiver clock ahead
            plant.received("uc", t, t + true + queue - theta)  # receiver clock behind
        health[f"controller-{i}"], health[f"plant-{i}"] = _health(ctl), _health(plant)
    c = estimate(health, [1, 2, 3])
    assert c["available"] and [r["agent"] for r in c["agents"]] == [1, 2]  # 3 has no health
    assert c["offset_us"] == theta / 1e3 and c["offset_spread_us"] == 0.0
    assert c["agents"][0]["backward_min_us"] == (true - theta) / 1e3  # negative, kept signed
    assert c["agents"][0]["round_trip_floor_us"] == 2 * true / 1e3


def test_no_receiver_minima_means_no_estimate() -> None:
    c = estimate({"controller-1": {"rx_latency": {"meas": {"p50_us": 100.0}}}}, [1])
    assert not c["available"] and c["offset_us"] is None


def test_histogram_minimum_and_mean_are_exact_and_signed() -> None:
    h, g = Histogram(), Histogram()
    for ns in (-5_000, 2_000, 9_000):
        h.add(ns)
    g.add(-7_000)
    h.merge(g)
    s = h.summary()
    assert s["min_us"] == -7.0 and s["mean_us"] == -0.25 and s["max_us"] == 9.0 and s["n"] == 4
    assert Histogram().summary()["min_us"] is None


def test_the_report_says_whether_a_run_kept_real_time() -> None:
    """The same verdict as hil run, from a recording's final health and sequence gaps."""
    from hil.report.timing import timing, timing_line

    plant = {"ticks": 2000, "deadline_misses": 40, "lateness": {"p99_us": 900.0}}
    v = timing({"plant-1": plant}, {"y": {"missing": 0}}, 1000.0)
    assert not v["kept"] and v["worst_node"] == "plant-1" and v["worst_miss_ratio"] == 0.02
    assert "2.00% of deadlines missed" in timing_line(v)
