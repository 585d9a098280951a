"""The real-time verdict of a networked run."""

from __future__ import annotations


def test_timing_verdict_names_the_worst_node_and_every_limit() -> None:
    from hil.report.timing import timing, timing_line

    ok = {"ticks": 1000, "deadline_misses": 0, "lateness": {"p99_us": 150.0}}
    nodes = {"plant-1": ok, "controller-1": {**ok, "deadline_misses": 1}, "recorder": {}}
    links = {"y": {"missing": 0}}
    t = timing(nodes, links, 1000.0)
    assert t["kept"] and t["worst_node"] == "controller-1" and t["worst_miss_ratio"] == 0.001
    assert timing_line(t).startswith("timing: real time kept")
    late = {**nodes, "plant-1": {**ok, "lateness": {"p99_us": 250.0}}}  # 25% of the period
    assert not timing(late, links, 1000.0)["kept"]
    lost = timing(nodes, {"y": {"missing": 3}}, 1000.0)
    assert not lost["kept"] and "3 messages not recorded" in timing_line(lost)
    missed = timing({"plant-1": {**ok, "deadline_misses": 20}}, links, 1000.0)
    assert not missed["kept"] and "did NOT keep real time" in timing_line(missed)
    assert "no paced node" in timing_line(timing({"recorder": {}}, links, 1000.0))
    stalled = timing({**nodes, "recorder": {"stalls": 2}}, links, 1000.0)
    assert not stalled["kept"] and "the recorder stalled 2 time(s)" in timing_line(stalled)
    # a first process that began after t0 missed the run's first ticks; a restarted one may
    began = timing({**nodes, "plant-1": {**ok, "first_tick": 304}}, links, 1000.0)
    assert not began["kept"] and "started after t0: plant-1 (tick 304)" in timing_line(began)
    again = timing({**nodes, "plant-1": {**ok, "first_tick": 304, "restarts": 1}}, links, 1e3)
    assert again["kept"] and again["late_starts"] == {}
