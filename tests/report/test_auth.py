"""The report's authentication table: rejection counts by reason, from status alone."""

from __future__ import annotations

import numpy as np

from hil.net.codec import STATUS_FIELDS, Kind
from hil.recording.reader import Series
from hil.report.auth import agent_counts, authentication


def _status(rows: list[dict[str, float]], p: int = 1) -> Series:
    n = len(rows)
    vals = np.array([[r.get(f, 0.0) for f in STATUS_FIELDS] + [0.0] * p for r in rows])
    z = np.zeros(n, dtype=np.int64)
    return Series(Kind.STATUS, 1, z, z, np.arange(n), np.zeros(n), vals, z)


def test_counts_are_the_cumulative_maxima_by_reason() -> None:
    s = _status([{"accepted": 3}, {"accepted": 9, "rejected_tag": 4, "rejected_replay": 2},
                 {"accepted": 8, "rejected_tag": 4, "rejected_stale": 1}])  # out of order
    assert agent_counts(s) == {"accepted": 9, "tag": 4, "agent": 0, "replay": 2, "stale": 1,
                               "malformed": 0}
    auth = authentication({"agent/2/status": s}, [1, 2])
    assert [r["id"] for r in auth["agents"]] == [2]  # agent 1 has no status channel
    assert auth["rejected"] == 7 and auth["by_reason"]["tag"] == 4
    assert auth["agents"][0]["agent"] == 0  # the reason, not the row id


def test_a_status_of_another_layout_is_skipped() -> None:
    bad = Series(Kind.STATUS, 1, *(np.zeros(1, dtype=np.int64),) * 3, np.zeros(1),
                 np.zeros((1, 3)), np.zeros(1, dtype=np.int64))
    assert agent_counts(bad) is None
    assert authentication({"agent/1/status": bad}, [1])["agents"] == []


def test_a_simulated_run_says_its_measurements_are_not_signed(synthetic) -> None:
    """Its controllers verify nothing (flag UNSIGNED), so its zeros are no verdict."""
    import copy

    from hil.report import tables

    hil_run = tables.authentication(synthetic.analysis)
    assert "not signed" not in (hil_run.note or "")
    sim = copy.copy(synthetic.analysis)
    sim.summary = {**synthetic.analysis.summary, "mode": "sim"}
    note = tables.authentication(sim).note or ""
    assert note.startswith("A simulated run: its measurements are not signed")
