"""The networked capacity search's verdict per size: real time and drops, from a summary.

No run here: summary.json documents shaped as ``hil run`` writes them, so that what counts as
holding, and what the row says when a size does not, is pinned.
"""

from __future__ import annotations

import os

import pytest

from hil.bench.capacity import MISS_LIMIT, SOFT_MISS_LIMIT, largest, trial_of

TICKS = 1500


def _summary(n: int, misses: dict[str, int] | None = None, lost: int = 0, missing: int = 0,
             stale: int = 0) -> dict:
    misses = misses or {}
    nodes: dict[str, dict] = {"recorder": {"kind": "recorder", "ticks": 0, "deadline_misses": 0,
                                           "max_queue": 40}}
    for a in range(1, n + 1):
        for kind in ("plant", "controller"):
            name = f"{kind}-{a}"
            nodes[name] = {"kind": kind, "ticks": TICKS, "deadline_misses": misses.get(name, 0),
                           "lateness": {"p99_us": 120.0}, "failsafe_entries": 0,
                           "rejected": {"stale": stale} if kind == "controller" else {}}
        nodes[f"gateway-{a}"] = {"kind": "gateway", "ticks": 0, "deadline_misses": 0}
    links = {k: {"lost": 0, "missing": 0} for k in ("y", "meas", "u", "uc", "yhat")}
    links["uc"] = {"lost": lost, "missing": missing}
    for doc in nodes.values():
        doc["cpu_s"] = 0.25
    return {"nodes": nodes, "links": links, "duration_s": 3.0, "tick_hz": 500.0}


def test_a_clean_run_holds_and_says_nothing_was_dropped() -> None:
    t = trial_of(3, _summary(3))
    assert t.holds and t.lost == 0 and not t.worst
    assert (t.ticks, t.controller_ticks) == (3 * TICKS, 3 * TICKS)
    assert t.cpu_share == pytest.approx(10 * 0.25 / (3.0 * os.cpu_count()))  # 3 N + 1 nodes
    assert t.period_us == 2000.0


def test_the_node_that_fell_behind_is_named() -> None:
    many = int(3 * TICKS * MISS_LIMIT) + 1  # over the limit for the three controllers
    t = trial_of(3, _summary(3, {"controller-2": many, "plant-1": 1}))
    assert not t.holds and t.misses == 1 and t.controller_misses == many
    assert t.worst == "controller-2" and "controller-2 fell behind most" in t.why()


def test_every_drop_fails_the_size_and_is_reported() -> None:
    for kw, text in (({"lost": 2}, "uc: 2 gaps, 0 not recorded"),
                     ({"missing": 5}, "uc: 0 gaps, 5 not recorded"),
                     ({"stale": 1}, "measurements refused as stale")):
        t = trial_of(2, _summary(2, **kw))
        assert t.on_time() and not t.holds and t.lost > 0, kw
        assert text in t.why(), t.why()
    assert "recorder queue peaked at 40" in trial_of(2, _summary(2, missing=1)).why()


def test_strict_and_soft_limits_give_their_own_largest_size() -> None:
    """0.5% missed by N=2's plants fails the strict limit but not the soft one."""
    some = int(2 * TICKS * 0.005)
    trials = [trial_of(1, _summary(1)), trial_of(2, _summary(2, {"plant-1": some})),
              trial_of(3, _summary(3, {"plant-2": TICKS // 2}))]
    assert trials[1].holds_at(SOFT_MISS_LIMIT) and not trials[1].holds
    best, failed = largest(trials, MISS_LIMIT)
    assert (best.n, failed.n) == (1, 2)
    best, failed = largest(trials, SOFT_MISS_LIMIT)
    assert (best.n, failed.n) == (2, 3) and "plant-2 fell behind most" in failed.why()
    assert largest(trials[:1], MISS_LIMIT) == (trials[0], None)
