"""``hil replay`` and ``hil rerun`` on one real, short ``hil run`` recording of case A.

The run (2.5 s at 100 Hz, the scenario's attacks on agents 1, 2, 4 and 5 from t = 2 s) is
made once for the module; the replay puts it onto a fresh router on loopback, where a
subscriber checks bytes, order, tags and timing; the rerun feeds its inputs to fresh
controllers and must raise the alarms the run raised.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hil.net import keyexpr as kx
from hil.net.auth import Verifier
from hil.net.codec import CARRIES, PACKED_KINDS, split
from hil.net.keys import load_key
from hil.net.router import Router
from hil.net.session import free_port, make_config, open_session, tcp_endpoint
from hil.recording.raw import RawRecording, read_raw
from hil.recording.replay import plan, select
from tests.e2e.conftest import ROOT, SCENARIO, LiveRun, hil, wait_for

RUN_ID = "replay1"
TICK_HZ = 100.0
DURATION = 2.5
ATTACKED = (1, 2, 4, 5)  # paper_case_a's attacks, from t = 2 s
SPEED = 2.0


@dataclass
class Recorded:
    path: Path
    keys: Path
    env: dict[str, str]
    tmp: Path
    raw: RawRecording


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    """One ``hil run``, every process of it stopped by pid whatever happens."""
    tmp = tmp_path_factory.mktemp("replay")
    env = {**os.environ, "HIL_RUNTIME_DIR": str(tmp / "rt"), "PYTHONUNBUFFERED": "1"}
    keys = tmp / "keys"
    assert hil("keys", "gen", "--agents", "5", "--dir", str(keys), env=env).returncode == 0
    out = tmp / "run"
    with open(tmp / "run.out", "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli.main", "run", SCENARIO, "-o", str(out),
             "--duration", str(DURATION), "--tick-hz", str(TICK_HZ), "--run-id", RUN_ID,
             "--keys", str(keys)],
            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT, start_new_session=True)
        run = LiveRun(proc, RUN_ID, out, env)
        try:
            wait_for(lambda: run.snapshot_pids() or proc.poll() is not None, 150,
                     "the run to end", step=1.0)
        finally:
            run.stop()
    assert (out / "run.mcap").exists(), (tmp / "run.out").read_text()
    return Recorded(out / "run.mcap", keys, env, tmp, read_raw(out / "run.mcap"))


def _expected(raw: RawRecording, topics: list[str] | None = None) -> dict[str, list[bytes]]:
    return {t: list(r.data) for t, r in raw.channels.items()
            if topics is None or t in topics}


class Listener:
    """A subscriber of the whole run on a fresh router: every message split out of what
    it receives, by channel, with its receive time."""

    def __init__(self) -> None:
        self.endpoint = tcp_endpoint("127.0.0.1", free_port())
        self.router = Router([self.endpoint])
        self.got: dict[str, list[bytes]] = defaultdict(list)
        self.rx: list[tuple[int, str]] = []  # (receive ns, topic) of each put
        self.lock = threading.Lock()

    def on_sample(self, s: object) -> None:
        now = time.monotonic_ns()
        topic = kx.topic(str(s.key_expr))  # type: ignore[attr-defined]
        payload = s.payload.to_bytes()  # type: ignore[attr-defined]
        parts = kx.parse_channel(topic)
        packed = CARRIES.get((parts.topic, parts.leaf)) in PACKED_KINDS
        with self.lock:
            self.got[topic].extend(split(payload) if packed else [payload])
            self.rx.append((now, topic))

    def replay(self, rec: Recorded, *args: str) -> subprocess.CompletedProcess:
        # The listener runs in pytest's own process, whose heap after a few hundred tests
        # makes one full collection long enough to hold the receive callback (it needs the
        # GIL), back up the router and block the replayer's puts (BLOCK congestion
        # control): a p90 of 138 ms in one CI run. The replay's timing is under test, not
        # this process's collector, so it stays off while the listener listens.
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            with open_session(make_config("client", connect=[self.endpoint])) as s:
                sub = s.declare_subscriber(kx.run_pattern(RUN_ID), self.on_sample)
                r = hil("replay", str(rec.path), "--connect", self.endpoint, *args,
                        env=rec.env, timeout=60)
                time.sleep(0.3)  # the last puts' transit
                sub.undeclare()
        finally:
            gc.enable()
            gc.unfreeze()
        return r

    def close(self) -> None:
        self.router.close()


@pytest.fixture
def listener() -> Listener:
    lst = Listener()
    yield lst
    lst.close()


@pytest.mark.net
def test_replay_puts_the_recorded_bytes_in_order_with_their_timing(recorded, listener):
    raw = recorded.raw
    r = listener.replay(recorded, "--speed", str(SPEED))
    assert r.returncode == 0, r.stderr
    expected = _expected(raw)
    assert dict(listener.got) == expected  # every channel, every byte, in recorded order
    assert r.stdout.startswith(f"published {sum(map(len, expected.values()))} messages")
    verified = 0
    for a in range(1, 6):
        # the replayed tags verify with the run's key and id (freshness is not under test:
        # the messages are old)
        v = Verifier(load_key(recorded.keys, a), RUN_ID, a, 1e9, n_values=1)
        assert [v.check(b)[1] for b in listener.got[kx.agent_channel(a, "meas")]] == \
            ["ok"] * len(expected[kx.agent_channel(a, "meas")])
        verified += v.counts["ok"]
    assert verified > 500
    # Timing: put i is due (log_i - log_0) / SPEED after put 0, never before (absolute
    # deadlines); it is received a transit later. Preserved at the run's resolution
    # means: a message lands in the replayed tick it was recorded in, so its offset from
    # the schedule is within half a replayed tick, period / (2 SPEED), at the median
    # and at the 90th percentile (a shared machine has its spikes).
    sched = sorted(p.log_time for p in plan(raw, select(raw.channels, None)))
    got = sorted(t for t, _ in listener.rx)
    assert len(got) == len(sched)
    err = (np.array(got) - got[0]) - (np.array(sched) - sched[0]) / SPEED
    half_tick = 1e9 / TICK_HZ / (2 * SPEED)
    assert np.median(np.abs(err)) < half_tick and np.percentile(np.abs(err), 90) < half_tick
    span = (sched[-1] - sched[0]) / SPEED / 1e9
    took = float(r.stdout.split(" s:")[0].rsplit(" in ", 1)[1])
    assert took >= span - 0.0005  # never compressed beyond SPEED (printed to the ms)
    print(f"replay: {len(got)} puts over {span:.2f} s; |error| median "
          f"{np.median(np.abs(err)) / 1e6:.2f} ms, p90 {np.percentile(np.abs(err), 90) / 1e6:.2f}"
          f" ms, max {np.abs(err).max() / 1e6:.2f} ms")


@pytest.mark.net
def test_replay_only_puts_the_chosen_channels(recorded, listener):
    r = listener.replay(recorded, "--speed", "20", "--only", "agent/*/meas,agent/1/yhat")
    assert r.returncode == 0, r.stderr
    chosen = [kx.agent_channel(a, "meas") for a in range(1, 6)] + ["agent/1/yhat"]
    assert dict(listener.got) == _expected(recorded.raw, chosen)


@pytest.mark.net
def test_rerun_with_the_recorded_scenario_raises_the_recorded_alarms(recorded, tmp_path):
    r = hil("rerun", str(recorded.path), "-o", str(tmp_path), "--keys", str(recorded.keys),
            env=recorded.env, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "rerun.json").read_text())
    agents = {a["agent"]: a for a in doc["agents"]}
    tick = 1 / TICK_HZ
    # The run's own detection is not what is tested here (its attack lasts 0.5 s, and a
    # late loop's detector is less sensitive for a while: docs/design.md, note 15; a CI run
    # under load missed an agent): the rerun must raise what the run raised, the same
    # alarm at the same tick, and no alarm where the run raised none.
    flagged = [i for i in ATTACKED if agents[i]["recorded_first_alarm_t"] is not None]
    assert flagged, "the recorded run flagged no attacked agent: nothing to compare"
    for i in ATTACKED:
        a = agents[i]
        if a["recorded_first_alarm_t"] is None:
            assert a["rerun_first_alarm_t"] is None, a
            continue
        assert a["recorded_first_alarm_t"] >= 2.0
        assert a["rerun_first_alarm_t"] == pytest.approx(a["recorded_first_alarm_t"],
                                                         abs=tick + 1e-9)
        assert a["rerun_mode_switches"] == a["recorded_mode_switches"]
    assert agents[3]["recorded_first_alarm_t"] is None
    assert agents[3]["rerun_first_alarm_t"] is None and agents[3]["rerun_mode_switches"] == 0
    # every recorded measurement verified with the run's key, as the node's verifier did
    assert all(a["measurements"] == len(recorded.raw.channels[f"agent/{i}/meas"].data)
               for i, a in agents.items())
    rows = (tmp_path / "rerun.csv").read_text().splitlines()
    assert rows[0].startswith("agent,tick,t,recorded_mode,rerun_mode")
    assert len(rows) == 1 + 5 * doc["ticks"]
    print("rerun:", {i: (a["recorded_first_alarm_t"], a["rerun_first_alarm_t"],
                         a["mode_agreement"], a["u_reproduced"]) for i, a in agents.items()})


@pytest.mark.net
def test_rerun_takes_another_scenario_at_the_runs_tick(recorded, tmp_path):
    """The shipped file (1 kHz as written) is run at the recording's 100 Hz: the same
    detector, so the same alarms as the embedded scenario's."""
    r = hil("rerun", str(recorded.path), "-o", str(tmp_path), "--scenario", "paper_case_a",
            env=recorded.env, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "rerun.json").read_text())
    assert doc["tick_hz"] == TICK_HZ
    assert [a["rerun_first_alarm_t"] is not None for a in doc["agents"]] == [
        a["recorded_first_alarm_t"] is not None for a in doc["agents"]]
    assert any(a["rerun_first_alarm_t"] is not None for a in doc["agents"])
    assert doc["agents"][2]["rerun_first_alarm_t"] is None  # agent 3 is not attacked


@pytest.mark.net
@pytest.mark.parametrize("verb", ["replay", "rerun"])
def test_bad_input_is_one_line(recorded, tmp_path, verb):
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    out = ("-o", str(tmp_path / "o")) if verb == "rerun" else ("--connect", "tcp/127.0.0.1:9")
    cases = [(str(tmp_path / "missing.mcap"), (), "cannot be read"),
             (str(text), (), "not an MCAP file")]
    if verb == "replay":
        cases.append((str(recorded.path), ("--only", "agent/9/*"), "no recorded channel"))
    for path, extra, says in cases:
        r = hil(verb, path, *out, *extra, env=recorded.env)
        err = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(err) == 1 and says in err[0], r.stderr
        assert err[0].startswith("hil: error: ") and "Traceback" not in r.stderr
