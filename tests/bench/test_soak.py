"""One minute of ``hil bench soak`` (issue 15: CI runs one minute): case A under the bus
fuzzer, SIGKILLs and commanded attacks. Every kill is restarted, every commanded attack
detected, nothing unrecorded, and the recording opens in a reader that is not ours.

Marked ``soak`` and left out of the default run (it takes about 90 s of the two cores):
.ci/run runs it as a step of its own, ``pytest -m soak``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.bench.soak import SoakPlan, report, run_soak
from hil.recording.reader import read_recording
from hil.scenario.shipped import find
from tests.recording.test_independent_reader import assert_decodes_completely

pytestmark = [pytest.mark.soak, pytest.mark.net]


@pytest.mark.timeout(400)
def test_a_minute_under_faults_loses_nothing_and_detects_every_attack(tmp_path: Path) -> None:
    scenario = find("paper_case_a")
    assert scenario is not None
    ev, summary, rec_path = run_soak(SoakPlan(1.0), tmp_path, scenario)
    doc = report(ev, summary, rec_path, tmp_path)
    print(doc["kills"], doc["restarts"], doc["attacks"], doc["minutes"])
    assert ev.kills, "the soak killed nothing"
    restarted = sum(doc["restarts"].values())
    assert restarted == len(ev.kills), (ev.kills, doc["restarts"])
    a = doc["attacks"]
    assert a["commanded"] == a["accepted"] == a["windows"] >= 3, a
    assert a["missed"] == 0, a
    for link in doc["links"]:
        assert link["missing"] == 0, link  # every message the recorder saw is in the file
    assert doc["fuzzed"] > 500
    rec = read_recording(rec_path)
    assert not rec.truncated
    assert_decodes_completely(rec_path, rec)
