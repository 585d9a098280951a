"""One live run with an impaired sensor link and a jam window (hil.nodes.link, hil.net.jam).

Case A without its actuator attacks, at the e2e tick, with 20 ms of sensor-link latency on
every agent and a scenario jam dropping agent 2's measurements over [JAM_START, JAM_STOP).
From the nodes' final health and the recording it checks that the measured median added
delay is the configured one, that the callbacks never waited for the delay line, that the
controller accepted no measurement while jammed and accepted them again after it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.net.codec import STATUS_FIELDS
from hil.recording.reader import read_recording
from tests.e2e.conftest import SCENARIO, TICK_HZ, output_of

pytestmark = pytest.mark.net

DURATION = 5.0
LATENCY_MS = 20.0
JAMMED = 2
JAM_START, JAM_STOP = 2.5, 3.5
#: The relative error the brief allows on the median (5%); the histogram's own resolution
#: is 0.2% (hil.nodes.stats), inside it.
REL = 0.05
#: The longest a thread waits for the GIL before its holder is asked to drop it.
GIL_SWITCH_US = sys.getswitchinterval() * 1e6


def _scenario(tmp: Path) -> str:
    text = Path(SCENARIO).read_text()
    text = text[: text.index("[[attacks]]")]  # case A's sine attacks: not this test's
    # an actuator attack on the jammed agent keeps its gateway sending through the jam
    # window: without one, case A converges and its event-triggered sensor may send
    # nothing in that second (seen in CI: 0 of agent 2's 115 events fell in it)
    text += (f"\n[network.links.sensor]\nlatency_ms = {LATENCY_MS}\n\n"
             f"[[attacks]]\nagent = {JAMMED}\nkind = \"sine\"\namplitude = 15.0\n"
             f"omega = 8.7\nstart_s = 2.0\nstop_s = {DURATION}\n\n"
             f"[[attacks]]\nagent = {JAMMED}\nkind = \"jam\"\nmode = \"drop\"\n"
             f"start_s = {JAM_START}\nstop_s = {JAM_STOP}\n")
    path = tmp / "links.toml"
    path.write_text(text)
    return str(path)


def test_sensor_latency_and_jam(start_run) -> None:
    run = start_run("links", DURATION, "--no-defense", scenario=_scenario(start_run.tmp))
    assert run.wait(timeout=150) == 0, output_of(start_run.tmp, "links")
    summary = json.loads((run.out / "summary.json").read_text())
    health = summary["nodes"]  # each node's final health, by name

    for i in range(1, 6):
        link = health[f"controller-{i}"]["links"][f"sensor/{i}"]
        p50 = link["delay"]["p50_us"]
        # measured = configured + the delay line's lateness; the link stamps its own
        # release, so no tick quantises it
        assert abs(p50 - LATENCY_MS * 1e3) <= REL * LATENCY_MS * 1e3, (i, link["delay"])
        # the callback only enqueues (a SimpleQueue put, no lock shared with the line's
        # thread: tests/nodes/test_link.py). A callback that waited for the line would
        # take the link's latency (20 ms) for every delayed item, so its median would be
        # at least that; one that only enqueues is held up by nothing but a GIL handover
        # and the put waking the line's real-time thread, each bounded by the
        # interpreter's switch interval (5 ms). On this 2-core machine under 17 processes
        # the median is 0.1-0.3 ms, of which the put is ~1 us: preemption, not the line.
        assert link["callback"]["p50_us"] < GIL_SWITCH_US < LATENCY_MS * 1e3, \
            (i, link["callback"])
        assert link["dropped"] == {"loss": 0, "burst": 0, "queue": 0}

    ctl = health[f"controller-{JAMMED}"]
    jam = ctl["links"][f"sensor/{JAMMED}"]
    rec = read_recording(run.out / "run.mcap")
    # every measurement the gateway put well inside the window (the recorder sees the
    # medium before the jam), a first one or one asked for again, was dropped at the
    # controller's end
    meas = rec.series[f"agent/{JAMMED}/meas"]
    put = (meas.log_time - summary["t0_ns"]) / 1e9
    assert jam["jammed"]["dropped"] >= np.sum((put > JAM_START + 0.05)
                                              & (put < JAM_STOP - 0.05)) > 0
    st = rec.series[f"agent/{JAMMED}/status"]
    accepted = st.values[:, STATUS_FIELDS.index("accepted")]
    t = st.t_sim
    # a measurement released just before the window is verified at the next tick, at the
    # latest after the controller's worst tick lateness and the line's worst lateness
    margin = (1 / TICK_HZ + ctl["lateness"]["max_us"] / 1e6 + jam["lateness"]["max_us"] / 1e6)
    inside = (t >= JAM_START + margin) & (t < JAM_STOP)
    assert inside.sum() > 0.5 * (JAM_STOP - JAM_START) * TICK_HZ, "too few status in the jam"
    assert np.ptp(accepted[inside]) == 0, "a measurement was accepted while jammed"
    before = accepted[t < JAM_START]
    after = accepted[(t >= JAM_STOP) & (t < JAM_STOP + 0.5)]
    assert before.size and after.size and after.max() > accepted[inside][0]
    other = rec.series[f"agent/{JAMMED % 5 + 1}/status"].values[:, STATUS_FIELDS.index(
        "accepted")]
    assert other.max() > 0  # the others were never jammed
