"""A networked run of paper case A as real processes over Zenoh on loopback.

One run serves every check (starting 17 processes costs more than the run itself):
the scenario's own attacks are off; the test starts an attack on agent 4 with ``hil
attack`` once the detectors are armed, and meanwhile forges, tampers with and replays
measurements of agent 2 on its measurement key. From the recording and the nodes' final
health it then checks detection, completeness of the recording, the rejections and that
no process outlived the run.
"""

from __future__ import annotations

import json
import re
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hil.core.attacks import AttackSchedule, AttackSpec
from hil.net import health
from hil.net import keyexpr as kx
from hil.net.auth import Signer
from hil.net.codec import HEADER_SIZE, STATUS_FIELDS, Kind, decode
from hil.net.keys import load_key
from hil.net.session import make_config
from hil.recording.reader import read_recording
from hil.report.analysis import analyse
from hil.scenario.tick import load_for_run
from hil.sim.engine import Simulation
from tests.e2e.conftest import SCENARIO, TICK_HZ, LiveRun, alive, meas_sent, output_of, wait_for
from tests.recording.test_independent_reader import assert_decodes_completely

pytestmark = pytest.mark.net

DURATION = 8.0
ATTACK_AT = 1.8  # scenario s: the detectors arm at about 1.1-1.7 s
ATTACK = ("--agent", "4", "--kind", "sine", "--amplitude", "15", "--frequency", "2",
          "--duration", "3")
FORGED_AGENT = 2
COUNTS = {"tag": 8, "replay": 5, "malformed": 3, "stale": 3, "agent": 3}


class Client:
    """The test's own Zenoh client of the run: asks the attacker for the scenario time,
    captures agent 2's and 3's measurements, and injects bad ones on agent 2's key."""

    def __init__(self, endpoint: str, run_id: str, keys: Path) -> None:
        self.run_id = run_id
        self.session = zenoh.open(make_config("client", connect=[endpoint]))
        self.captured: dict[int, list[bytes]] = {FORGED_AGENT: [], 3: []}
        self.subs = [self.session.declare_subscriber(
            kx.agent_key(run_id, a, "meas"),
            lambda s, a=a: self.captured[a].append(s.payload.to_bytes())) for a in (2, 3)]
        self.pub = self.session.declare_publisher(kx.agent_key(run_id, FORGED_AGENT, "meas"))
        self.real = Signer(load_key(keys, FORGED_AGENT), run_id, FORGED_AGENT)
        self.wrong = Signer(secrets.token_bytes(32), run_id, FORGED_AGENT)

    def ask(self) -> dict | None:
        """The attacker's answer to a list command (None while it is not up)."""
        for r in self.session.get(kx.attacker_cmd(self.run_id), payload=b'{"op": "list"}',
                                  timeout=2.0):
            if r.ok is not None:
                return json.loads(r.ok.payload.to_bytes())
        return None

    def scenario_time(self) -> float | None:
        """The attacker's scenario time; None before t0 (or without an answer)."""
        reply = self.ask()
        return float(reply["t"]) if reply and reply.get("started") else None

    def inject(self) -> None:
        wait_for(lambda: len(self.captured[FORGED_AGENT]) > 5 and self.captured[3], 30,
                 "authentic measurements to capture")
        old = self.captured[FORGED_AGENT][:5]  # accepted long ago: replays, never first
        now = time.time_ns
        bad: list[bytes] = []
        bad += [self.wrong.sign(10**6 + k, now(), 1.0, [123.0]) for k in range(4)]  # forged
        for m in old[:4]:  # tampered: one bit of the value flipped
            b = bytearray(m)
            b[HEADER_SIZE + 3] ^= 0x10
            bad.append(bytes(b))
        bad += list(old)  # replayed as captured
        bad += [b"", b"\x00\x01\x00", secrets.token_bytes(80)]  # malformed
        bad += [self.real.sign(10**7 + k, now() - 10**10, 1.0, [0.0]) for k in range(3)]  # stale
        bad += self.captured[3][:1] * 3  # agent 3's authentic measurement on agent 2's key
        for b in bad:
            self.pub.put(b)
            time.sleep(0.01)

    def close(self) -> None:
        self.subs.clear()
        self.session.close()


def _status_last(rec, agent: int) -> dict[str, float]:
    s = rec.series[f"agent/{agent}/status"]
    return {f: float(s.values[-1, k]) for k, f in enumerate(STATUS_FIELDS)}


def _gapless(rec, topic: str) -> tuple[int, int]:
    """First and last sequence number of a topic recorded without a gap or a duplicate.

    A controller numbers u (and the attacker u^c) by its tick index and publishes from its
    first authenticated measurement on, so those start after 0; a plant's y starts at 0.
    """
    s = rec.series[topic]
    seq = np.sort(s.seq)
    assert np.array_equal(seq, np.arange(seq[0], seq[0] + len(seq))), \
        f"{topic}: gaps or duplicates"
    return int(seq[0]), int(seq[-1])


def _sim_delay(onset: float) -> float | None:
    """The simulator's detection delay of agent 4 for the same attack at the same tick."""
    sc = load_for_run(SCENARIO, TICK_HZ)
    sim = Simulation(sc, attacks=False, defense=False)
    sim.schedule = AttackSchedule([AttackSpec(agent=3, kind="sine", amplitude=15.0,
                                              omega=2 * np.pi * 2, start=onset,
                                              stop=onset + 3)], sc.n, sc.p)
    tr = sim.run(DURATION)
    assert tr is not None
    hit = np.flatnonzero(tr.alarm[:, 3] & (tr.t >= onset))
    return float(tr.t[hit[0]] - onset) if hit.size else None


def test_live_run_attack_forgery_and_recording(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"e2e{secrets.token_hex(3)}", DURATION, "--no-attack", "--no-defense")
    endpoint = wait_for(lambda: run.endpoint() or run.proc.poll() is not None, 60, "run file")
    assert run.proc.poll() is None, output_of(start_run.tmp, run.run_id)
    client = Client(endpoint, run.run_id, start_run.keys)
    try:
        wait_for(lambda: client.ask() or run.proc.poll() is not None, 90, "the attacker")
        # bad commands: one-line errors, exit 2, and the run goes on
        r = run.attack("start", "--agent", "9", timeout=60)
        assert r.returncode == 2 and "agent must be an integer 1..5" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        r = run.attack("stop", "--id", "c99", timeout=60)
        assert r.returncode == 2 and "no attack with id" in r.stderr, r.stderr
        wait_for(lambda: client.scenario_time() is not None, 90, "the start")
        run.snapshot_pids()
        injector = threading.Thread(target=client.inject)
        injector.start()
        wait_for(lambda: (client.scenario_time() or 0.0) >= ATTACK_AT, 30, "the attack time")
        r = run.attack("start", *ATTACK, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "started c1: sine on agent 4" in r.stdout
        listing = json.loads(run.attack("list", "--json", timeout=60).stdout)
        assert [a["id"] for a in listing["attacks"]] == ["c1"]
        run.snapshot_pids()
        injector.join(60)
    finally:
        client.close()
    assert run.wait(180) == 0, output_of(start_run.tmp, run.run_id)

    # no process outlived the run
    assert run.pids, "no child processes were seen"
    assert [p for p in run.pids if alive(p)] == []

    summary = json.loads((run.out / "summary.json").read_text())
    rec = read_recording(run.out / "run.mcap")
    assert summary["mode"] == "hil" and summary["run_id"] == run.run_id
    # the start-up (launch to t0) is said and kept
    assert 0.0 < summary["startup_s"] < 180.0, summary["startup_s"]
    assert re.search(r"start-up: \d+ node processes live, t0 [\d.]+ s after launch",
                     output_of(start_run.tmp, run.run_id))
    assert not rec.truncated

    # detection: agent 4 flagged within the bound after the injection, nobody before it
    a4 = summary["agents"][3]
    onset = a4["attack_onset_s"]
    assert a4["attacked"] and onset == pytest.approx(listing["attacks"][0]["start_s"], abs=0.05)
    for a in summary["agents"]:
        assert all(t0 >= onset for t0, _ in a["alarms"]), (a["id"], a["alarms"])
        assert a["id"] == 4 or a["false_alarms"] == 0, a  # the simulator raises none either
    sim_delay = _sim_delay(onset)
    timing = summary["timing"]
    delay = a4["detection_delay_s"]
    print(f"detection delay agent 4: hil {delay} s, sim {sim_delay} s (onset {onset:.3f}); "
          f"{timing['command_slips']} slips, {timing['late_measurements']} late measurements, "
          f"{timing['reruns']} re-runs; detectors {summary['detector_health']}")
    if timing["kept"]:  # the loop the design assumed: the simulator's delay, within a hop
        assert sim_delay is not None and delay is not None  # (and the decision delay)
        settle = load_for_run(SCENARIO, TICK_HZ).cfg.network.settle_s
        assert delay <= sim_delay + 2 / TICK_HZ + 0.05 + settle, (delay, sim_delay)
    else:  # a late loop: corrected exactly (note 16), so flagged, or its detector degraded
        assert timing["command_slips"] > 0 or timing["worst_miss_ratio"] > 0
        assert (delay is not None and 0 <= delay <= DURATION) or \
            summary["detector_health"]["controller-4"]["degraded_s"] > 0

    # every sensor and actuator message recorded, in sequence, nothing missing
    for key in ("y", "meas", "u", "uc", "yhat"):
        assert summary["links"][key]["missing"] == 0, (key, summary["links"][key])
    ticks = round(DURATION * TICK_HZ)
    for i in range(1, 6):
        assert _gapless(rec, f"agent/{i}/y") == (0, ticks - 1)
        first_u, last_u = _gapless(rec, f"agent/{i}/u")
        assert last_u - first_u + 1 == summary["nodes"][f"controller-{i}"]["steps"]
        assert last_u == ticks - 1
        assert _gapless(rec, f"agent/{i}/uc") == (first_u, last_u)  # one u^c per u, none lost
    # authentic measurements: every one the gateway sent is recorded, in sequence
    signer = Signer(load_key(start_run.keys, FORGED_AGENT), run.run_id, FORGED_AGENT)
    meas = rec.series[f"agent/{FORGED_AGENT}/meas"]
    raw = read_recording(run.out / "run.mcap", keep_raw=True).raw[f"agent/{FORGED_AGENT}/meas"]
    authentic = [decode(b).seq for b in raw if len(b) > HEADER_SIZE + 32
                 and signer.tag(b[:-32]) == b[-32:] and decode(b).seq < 10**6]
    gw = summary["nodes"][f"gateway-{FORGED_AGENT}"]
    assert sorted(set(authentic)) == list(range(meas_sent(gw)))
    assert len(meas) > meas_sent(gw)  # the forgeries were recorded too (evidence)

    # rejections: counted by reason in status (and health); valid ones never rejected
    st = _status_last(rec, FORGED_AGENT)
    assert st["accepted"] <= meas_sent(gw)  # status: up to the last tick; health: all
    assert summary["nodes"][f"controller-{FORGED_AGENT}"]["accepted"] == meas_sent(gw)
    assert st["rejected_tag"] == COUNTS["tag"]
    assert st["rejected_replay"] == COUNTS["replay"]
    assert st["rejected_malformed"] == COUNTS["malformed"]
    assert st["rejected_stale"] == COUNTS["stale"]
    assert st["rejected_agent"] == COUNTS["agent"]
    for i in (1, 3, 4, 5):
        s = _status_last(rec, i)
        assert sum(s[f] for f in STATUS_FIELDS if f.startswith("rejected")) == 0
        ctl = summary["nodes"][f"controller-{i}"]
        assert ctl["accepted"] == meas_sent(summary["nodes"][f"gateway-{i}"])
        assert ctl["rejected"] == {}
    assert summary["nodes"][f"controller-{FORGED_AGENT}"]["rejected"] == COUNTS
    assert Kind.MEAS is rec.series[f"agent/{FORGED_AGENT}/meas"].kind

    # a reader that is not ours decodes every message of the recording, fields by name,
    # and every health document is one of the model's
    counts = assert_decodes_completely(run.out / "run.mcap", rec)
    print(f"independent reader: {sum(counts.values())} messages on {len(counts)} channels")
    assert all(counts[f"agent/{i}/{leaf}"] > 0 for i in range(1, 6)
               for leaf in ("y", "meas", "yhat", "u", "uc", "status"))
    assert all(health.parse(j.data) is not None for js in rec.json.values() for j in js)

    # the report reads the same counts back from the recording alone
    row = next(r for r in analyse(run.out / "run.mcap").auth["agents"] if r["id"] == FORGED_AGENT)
    assert {k: row[k] for k in COUNTS} == COUNTS and row["accepted"] == st["accepted"]
