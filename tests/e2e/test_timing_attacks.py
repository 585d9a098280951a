"""Issue 21: an attacker of the test's own on the actuator hop plays with what crosses his
link (sequence numbers, order, timing) while injecting a step: every attacked agent is
flagged, by the passivity test or by the timing alarm, and none is blind and silent."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest

from hil.net.codec import STATUS_FIELDS
from hil.recording.reader import read_recording
from tests.e2e.conftest import ROOT, LiveRun, output_of, wait_for

pytestmark = pytest.mark.net

DURATION = 8.0
ONSET = 3.0
#: one timing attack per agent, each with a step of 5 on its command from ONSET on
PLAN = {"1": "relabel_older", "2": "delay", "3": "drop_half", "4": "replay", "5": "reorder"}


def test_timing_attacks_on_the_actuator_hop_are_flagged_never_silent(
        start_run: Callable[..., LiveRun]) -> None:
    run = start_run("mitm", DURATION, "--only", "plants,gateways,controllers,recorder",
                    "--no-defense")
    endpoint = wait_for(run.endpoint, 60, "the run's endpoint")
    plan = {a: {"mode": m, "step": 5.0, "from_s": ONSET} for a, m in PLAN.items()}
    mitm = subprocess.Popen(
        [sys.executable, "-m", "tests.e2e.mitm", endpoint, run.run_id, str(DURATION + 40),
         json.dumps(plan)], cwd=ROOT, env=run.env, stdout=subprocess.PIPE, text=True)
    try:
        run.proc.wait(timeout=DURATION + 90)
    finally:
        mitm.kill()
        mitm.wait()
    assert run.proc.returncode == 0, output_of(run.out.parent, run.run_id)[-3000:]
    summary = json.loads((run.out / "summary.json").read_text())
    health = summary["detector_health"]
    rec = read_recording(run.out / "run.mcap")
    flag = STATUS_FIELDS.index("flag")
    timing = STATUS_FIELDS.index("timing_alarm")
    for agent, mode in PLAN.items():
        st = rec.series[f"agent/{agent}/status"]
        after = st.t_sim >= ONSET
        flagged = bool(np.any(st.values[after, flag] > 0))
        timed = bool(np.any(st.values[:, timing] > 0))
        h = health[f"controller-{agent}"]
        print(f"agent {agent} ({mode}): passivity flag {flagged}, timing alarm {timed} "
              f"at {h['timing_alarm_s']}, degraded {h['degraded_s']:.2f} s "
              f"{h['degraded_by_reason_s']}")
        assert flagged or timed, f"agent {agent} ({mode}) was neither flagged nor timed"
        assert timed == h["timing_alarm"]
