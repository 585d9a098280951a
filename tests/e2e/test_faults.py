"""Faults of a live run (issue 6, item 4): nodes killed with -9, a frozen node (SIGSTOP), a
killed recorder. The supervisor names each (kind and pid), restarts what the scenario's
``network.restart`` lists, the plants' watchdog acts while their actuator hop is gone, and
the recording stays readable. Two live runs (the start of 17 processes and of the restarted
ones dominates: 30-60 s each on the loaded 2-core machine); the fast tests need no network."""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import signal
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hil.net.codec import STATUS_FIELDS, Kind, encode
from hil.nodes.base import first_tick
from hil.nodes.pacing import Pacer
from hil.nodes.recorder import StallWatch
from hil.recording.reader import read_recording
from hil.runtime.results import merge_restarts
from hil.scenario.errors import ScenarioError
from hil.scenario.load import load_scenario
from tests.builders import Sample, make_node
from tests.e2e.conftest import (
    SCENARIO,
    LiveRun,
    alive,
    hil,
    node_pids,
    output_of,
    started,
    wait_for,
)

LEASE_S = 2.0
#: Detection of a frozen node may take the lease plus this (poll periods, a loaded machine).
FREEZE_MARGIN_S = 3.0
#: the plants' watchdog (network.watchdog_s)
WATCHDOG_S = load_scenario(SCENARIO).cfg.network.watchdog_s
#: The recorder flushes once a second; allow this much more for its backlog under load.
FLUSH_SLACK_S = 0.5
STATUS = {f: k for k, f in enumerate(STATUS_FIELDS)}


def _scenario(tmp: Path, **network: object) -> str:
    """paper_case_a with extra ``[network]`` settings."""
    lines = "".join(f"{k} = {json.dumps(v)}\n" for k, v in network.items())
    text = Path(SCENARIO).read_text().replace("[network]", "[network]\n" + lines.rstrip(), 1)
    path = tmp / "faults.toml"
    path.write_text(text)
    return str(path)


# ----- fast: no network --------------------------------------------------------------------

def test_restart_policy_defaults_and_one_line_errors(tmp_path: Path) -> None:
    net = load_scenario(SCENARIO).cfg.network
    assert (net.restart, net.max_restarts, net.lease_s) == ([], 3, 10.0)  # today's behaviour
    net = load_scenario(_scenario(tmp_path, restart=["gateway"], lease_s=1.5)).cfg.network
    assert (net.restart, net.lease_s) == (["gateway"], 1.5)
    for bad, field in (({"restart": ["recorder"]}, "network.restart"),
                       ({"lease_s": 0.01}, "network.lease_s"),
                       ({"max_restarts": -1}, "network.max_restarts")):
        with pytest.raises(ScenarioError) as e:
            load_scenario(_scenario(tmp_path, **bad))
        assert field in str(e.value) and "\n" not in str(e.value)


class _Query:
    """Just enough of a zenoh.Query for the attacker's command handler."""

    def __init__(self, cmd: dict) -> None:
        self.payload = type("Z", (), {"to_bytes": lambda _self: json.dumps(cmd).encode()})()
        self.replies: list[dict] = []

    def reply(self, _key: str, payload: bytes) -> None:
        self.replies.append(json.loads(payload))


def test_a_restarted_attacker_takes_up_the_commanded_attacks(tmp_path, monkeypatch) -> None:
    """Accepted start/stop commands go to a journal; the next attacker of the same run
    (same t0) replays them at their original times: same windows, same injection."""
    from hil.nodes.protocol import StartInfo
    from hil.runtime import runfile

    monkeypatch.setenv("HIL_RUNTIME_DIR", str(tmp_path / "rt"))
    (tmp_path / "rt" / "runs").mkdir(parents=True)
    sc = load_scenario(SCENARIO)
    t0 = time.time_ns() - 3 * 10**9  # the run started 3 s ago
    start = StartInfo("r", t0, 60.0, sc.cfg.tick_hz, sc.name, "d")
    first = make_node("attacker", sc, tmp_path, agent=None)
    first.started(start)
    for cmd in ({"op": "start", "agent": 3, "amplitude": 7, "frequency": 2, "duration": 20},
                {"op": "start", "agent": 9},  # refused: not journalled
                {"op": "stop", "agent": 1}):
        q = _Query(cmd)
        first._on_cmd(q)
    assert [q.replies[0]["ok"]] == [True]
    journal = runfile.attack_journal("r", t0)
    assert len(journal.read_text().splitlines()) == 2
    again = make_node("attacker", sc, tmp_path, agent=None)
    again.started(start)  # a restart: the same run, the same t0
    assert again.restored == 2
    assert [e.id for e in again.book.entries] == [e.id for e in first.book.entries]
    t = 5.0
    assert np.array_equal(again.book.inject(t), first.book.inject(t))
    assert again.book.inject(t)[2, 0] != 0.0 and again.book.inject(t)[0, 0] == 0.0
    runfile.remove_run_state("r")
    assert not journal.exists()


def test_a_restarted_plant_carries_its_state_on_over_the_gap(tmp_path, monkeypatch) -> None:
    """The checkpoint (tick, x, u^c) of the dead plant, propagated exactly over the gap
    under the fail-safe input, is where the restarted plant goes on."""
    from hil.core.plant import propagate
    from hil.nodes.protocol import StartInfo
    from hil.runtime import runfile

    monkeypatch.setenv("HIL_RUNTIME_DIR", str(tmp_path / "rt"))
    (tmp_path / "rt" / "runs").mkdir(parents=True)
    sc = load_scenario(SCENARIO)
    start = StartInfo("r", time.time_ns(), 60.0, sc.cfg.tick_hz, sc.name, "d")
    sink = type("P", (), {"put": lambda _self, b: None, "add": lambda _self, b: None})()
    first = make_node("plant", sc, tmp_path, agent=2)
    first.started(start)
    first.pub_y = first.pub_x = sink
    for k in range(250):
        first.tick(k, k * sc.dt)
    first.health()  # writes the checkpoint of tick 200 (every 0.1 s)
    ckpt = json.loads(runfile.plant_checkpoint("r", start.t0_ns, 2).read_text())
    assert ckpt["k"] == 200
    again = make_node("plant", sc, tmp_path, agent=2)
    again.started(start)
    again.pub_y = again.pub_x = sink
    x_before = again.bank.x.copy()  # the scenario's initial state
    again.resume(1200)  # restarted one second after the checkpoint
    expect = propagate(sc.models[1], np.array(ckpt["x"]), np.zeros(sc.p), 1.0)  # "zero"
    assert np.allclose(again.bank.x[0, : again.m], expect) and again.resumed_gap_s == 1.0
    assert not np.allclose(again.bank.x, x_before)
    # carried over zero gap it is the checkpoint itself; a later tick goes on from there
    assert np.allclose(propagate(sc.models[1], np.array(ckpt["x"]), np.zeros(sc.p), 0.0),
                       ckpt["x"])
    again.end_ns = 0
    again.finish()
    assert not runfile.plant_checkpoint("r", start.t0_ns, 2).exists()


def test_a_node_started_after_t0_continues_the_tick_index() -> None:
    pacer = Pacer(t0_ns=1_000_000_000, period_ns=4_000_000, phase=0.5)
    assert first_tick(pacer, 0) == 0  # a normal start, before t0
    assert first_tick(pacer, pacer.deadline(0)) == 0
    assert first_tick(pacer, pacer.deadline(750) + 1) == 751  # joined mid-run: next tick due
    assert first_tick(pacer, pacer.deadline(750)) == 750


def test_a_restarted_gateway_is_accepted_and_a_rejoining_controller_gets_a_fresh_ybar(
        tmp_path: Path) -> None:
    from hil.net.auth import Verifier
    from hil.net.keys import load_key

    sc = load_scenario(SCENARIO)
    first_gw = make_node("gateway", sc, tmp_path)  # makes the keys
    verifier = Verifier(load_key(tmp_path / "keys", 1), "r", 1, 5.0)

    def feed(gw, ks: range, value: Callable[[int], float]) -> list[bytes]:
        sent: list[bytes] = []
        gw.pub_meas = type("P", (), {"put": lambda _self, b: sent.append(b)})()
        for k in ks:
            gw._on_y(Sample(encode(Kind.Y, 1, k, time.time_ns(), k / 250, [value(k)])))
        return sent

    first = feed(first_gw, range(200), lambda k: 10.0 * np.sin(k / 7))
    assert len(first) > 5
    assert all(verifier.check(m)[1] == "ok" for m in first)
    # a fresh process (the restart) sees the plant's later ticks: every event is accepted
    gw = make_node("gateway", sc, tmp_path)
    again = feed(gw, range(230, 330), lambda k: 10.0 * np.sin(k / 7))
    assert again and all(verifier.check(m)[1] == "ok" for m in again)
    # steady output: no event, until the controller's token appears (it restarted)
    assert len(feed(gw, range(330, 400), lambda k: 0.0)) <= 1  # the jump to 0, then quiet
    gw._on_controller(type("S", (), {"kind": zenoh.SampleKind.PUT})())
    resynced = feed(gw, range(400, 402), lambda k: 0.0)
    assert len(resynced) == 1 and verifier.check(resynced[0])[1] == "ok"
    assert gw.health()["resyncs"] == 1


def test_counters_add_up_across_restarts() -> None:
    old = {"pid": 1, "ticks": 500, "msgs_in": 10, "sent": {"u": 500}, "rejected": {"stale": 1},
           "mode": 0, "armed": True}
    new = {"pid": 2, "ticks": 300, "msgs_in": 4, "sent": {"u": 290, "yhat": 290},
           "rejected": {}, "mode": 1, "armed": False}
    doc = merge_restarts(new, [old])
    assert (doc["ticks"], doc["msgs_in"], doc["pid"], doc["mode"], doc["armed"]) == \
        (800, 14, 2, 1, False)
    assert doc["sent"] == {"u": 790, "yhat": 290} and doc["rejected"] == {"stale": 1}


def test_a_recorder_stall_is_counted_with_its_start() -> None:
    ms = 1_000_000
    w = StallWatch(threshold_ns=500 * ms)
    assert w.seen(10 * ms) is None  # before the start message: not the run's traffic
    w.start(t0_ns=1000 * ms, end_ns=9000 * ms)
    for t in range(1000, 3000, 4):  # a healthy 250 Hz stream
        assert w.seen(t * ms) is None
    assert w.summary(3100 * ms) == {"stalls": 0, "stalled_s": 0.0}
    live = w.summary(3800 * ms)  # silent for 0.8 s, still silent: an ongoing stall
    assert live["stalls"] == 1 and live["stalled_since_t"] == pytest.approx(1.996)
    assert w.seen(4200 * ms) == (2996 * ms, 1204 * ms)  # the stall ends: start, length
    assert w.seen(4600 * ms) is None  # 0.4 s: below the threshold
    # silent to the run's end (9 s; the recorder lingers after it): counted up to the end
    assert w.close(9300 * ms) == (4600 * ms, 4400 * ms)
    doc = w.summary(9500 * ms)
    assert doc == {"stalls": 2, "stalled_s": pytest.approx(5.604),
                   "first_stall_t": pytest.approx(1.996)}
    assert w.seen(9800 * ms) is None  # trailing messages after the run's end are no stall


# ----- live ----------------------------------------------------------------------------------

def _wait_output(run: LiveRun, pattern: str, timeout: float) -> re.Match:
    return wait_for(lambda: re.search(pattern, output_of(run.out.parent, run.run_id)),
                    timeout, f"{pattern!r} in the output of hil run", step=0.05)


def _status(rec, agent: int, after_ns: int) -> np.ndarray:
    s = rec.series[f"agent/{agent}/status"]
    keep = s.log_time > after_ns
    return s.values[keep], s.seq[keep], s.seq[~keep]


def _end_run(run: LiveRun, linger_s: float) -> None:
    """Let the run go on ``linger_s`` more, then stop it with SIGTERM (exit 130)."""
    time.sleep(linger_s)
    run.proc.send_signal(signal.SIGTERM)
    assert run.wait(60) == 130


def _freeze_attacker(run: LiveRun) -> tuple[dict[str, int], int]:
    """A second into the run, SIGSTOP the attacker hop; the nodes' pids and its pid."""
    started(run)
    time.sleep(1.0)
    pids = node_pids(run)
    os.kill(pids["attacker"], signal.SIGSTOP)
    return pids, pids["attacker"]


def _thaw_and_kill(pid: int | None) -> None:
    """The SIGSTOP'd original of a restarted node: continue it so that it can die."""
    if pid is not None and alive(pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)


#: the nodes the restart test kills with -9
KILLED = ("controller-3", "gateway-2", "plant-4", "attacker")


@pytest.mark.net
def test_killed_and_frozen_nodes_are_named_restarted_and_plants_fail_safe(
        start_run: Callable[..., LiveRun]) -> None:
    """kill -9 of a controller, a gateway, a plant and the attacker, SIGSTOP of another
    gateway.

    A restarted process needs seconds to come up on a loaded machine (imports, compiled
    kernels: 2-20 s measured), so the run is long and the test ends it (SIGTERM) once every
    restarted node is live again and has run a few seconds: adaptive, not a fixed sleep.
    """
    sc = _scenario(start_run.tmp, restart=["controller", "gateway", "attacker", "plant"],
                   lease_s=LEASE_S)
    run = start_run(f"flt{secrets.token_hex(2)}", 90.0, "--no-attack", "--no-defense",
                    scenario=sc)
    frozen = None
    try:
        started(run)
        time.sleep(2.0)  # detectors armed (about 1.5 s at 250 Hz)
        pids = node_pids(run)
        # The attacker is held for twice the plants' watchdog before it dies: a node forked
        # from the fork server is back within a watchdog period (0.5 s), and the plants'
        # fail-safe is under test here, not the restart's speed.
        os.kill(pids["attacker"], signal.SIGSTOP)
        time.sleep(2 * WATCHDOG_S)
        kill_ns = time.time_ns()
        for name in KILLED:
            os.kill(pids[name], signal.SIGKILL)
        frozen = pids["gateway-1"]
        os.kill(frozen, signal.SIGSTOP)
        t_stop = time.monotonic()
        _wait_output(run, rf"node gateway-1 \(pid {frozen}\) is frozen", LEASE_S + 30)
        detected_s = time.monotonic() - t_stop
        for name in KILLED:
            _wait_output(run, rf"node {name} \(pid {pids[name]}\) exited with status -9 during "
                              r"the run: restarted it as pid \d+", 30)
        for name in (*KILLED, "gateway-1"):
            _wait_output(run, rf"node {name} \(pid \d+\) is live again", 75)
        live_ns = time.time_ns()
        run.snapshot_pids()
        _end_run(run, 4.0)  # the restarted controller gets a measurement and re-arms
    finally:
        _thaw_and_kill(frozen)
    out = output_of(start_run.tmp, run.run_id)
    print(f"frozen gateway reported {detected_s:.2f} s after SIGSTOP (lease {LEASE_S:g} s)")
    assert detected_s <= LEASE_S + FREEZE_MARGIN_S, detected_s
    assert "restarts: " in out
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["restarts"] == {"attacker": 1, "controller-3": 1, "gateway-1": 1,
                                   "gateway-2": 1, "plant-4": 1}
    nodes = summary["nodes"]
    assert nodes["controller-3"]["restarts"] == 1 and "restarts" not in nodes["plant-1"]
    # the plants kept pacing without the actuator hop, and their watchdog acted
    for i in (1, 2, 3, 5):  # (plant-4 was restarted itself, maybe after the attacker)
        assert nodes[f"plant-{i}"]["failsafe_entries"] >= 1, nodes[f"plant-{i}"]
    # the restarted plant carried its state on from its last checkpoint, not from x0
    assert 0.0 < nodes["plant-4"]["resumed_gap_s"] < 60.0, nodes["plant-4"]
    rec = read_recording(run.out / "run.mcap")
    for i in range(1, 6):  # u^c reached every plant again after the attacker's restart
        assert np.sum(rec.series[f"agent/{i}/uc"].log_time > live_ns) > 0, i
        assert np.sum(rec.series[f"agent/{i}/y"].log_time > live_ns) > 250, i  # paced on
    # the restarted gateway's measurements were accepted again (its sequence went on)
    st2, _, _ = _status(rec, 2, kill_ns)
    meas2 = rec.series["agent/2/meas"]
    new = meas2.log_time > kill_ns + round(0.5e9)  # the killed gateway's were in flight
    assert np.any(new) and meas2.seq[new].min() > meas2.seq[~new].max()
    assert st2[-1, STATUS["rejected_replay"]] == 0
    # every measurement the recorder had by the controller's last status (its send time)
    # was accepted; one may have reached the two on different sides of that tick. Those
    # after it (the gateway stops after the controller) cannot be in that status (the test
    # counted all and allowed one; a CI run had two after it).
    last_status_ns = rec.series["agent/2/status"].publish_time.max()
    before = int(np.sum(meas2.log_time <= last_status_ns))
    assert st2[-1, STATUS["accepted"]] >= before - 1, (st2[-1, STATUS["accepted"]], before,
                                                       len(meas2))
    # the restarted controller: a fresh detector, disarmed, that re-arms before it may flag
    # (statuses the killed process had in flight land after kill_ns: skip half a second;
    # the new process needs seconds to come up)
    st3, seq_after, seq_before = _status(rec, 3, kill_ns + round(0.5e9))
    armed, detected = st3[:, STATUS["armed"]], st3[:, STATUS["alarm"]]
    assert seq_after.min() > seq_before.max()  # its sequence continues (tick index)
    assert armed[0] == 0 and armed[-1] == 1, armed
    assert not np.any(detected[armed == 0])
    r = hil("report", str(run.out / "run.mcap"), "-o", str(run.out / "report"), env=run.env,
            timeout=180)
    assert r.returncode == 0 and "read " in r.stdout, r.stdout + r.stderr


@pytest.mark.net
def test_a_killed_recorder_leaves_a_readable_file(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"rec{secrets.token_hex(2)}", 20.0, "--no-attack", "--no-defense")
    started(run)
    time.sleep(3.0)
    victim = node_pids(run)["recorder"]
    os.kill(victim, signal.SIGKILL)
    kill_ns = time.time_ns()
    assert run.wait(90) == 1
    out = output_of(start_run.tmp, run.run_id)
    assert f"node recorder (pid {victim}) exited with status -9" in out, out
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []
    rec = read_recording(run.out / "run.mcap")
    last_ns = max(int(s.log_time.max()) for s in rec.series.values() if len(s))
    lost_s = (kill_ns - last_ns) / 1e9
    print(f"recorder killed: {rec.messages} messages recovered, the last {lost_s:.2f} s lost")
    assert rec.truncated and lost_s <= 1.0 + FLUSH_SLACK_S
    r = hil("report", str(run.out / "run.mcap"), "-o", str(run.out / "report"), "--json",
            env=run.env, timeout=180)
    assert r.returncode == 0, r.stderr
    facts = json.loads(r.stdout)["recording"]
    assert facts["truncated"] is True and facts["messages"] > 0
    assert facts["recovered_span_s"] >= 1.0  # killed ~3 s after the progress began


@pytest.mark.net
def test_a_frozen_attacker_is_restarted_and_the_recorder_keeps_recording(
        start_run: Callable[..., LiveRun]) -> None:
    """SIGSTOP of the actuator hop alone: found within the lease, restarted, and meanwhile
    the recorder keeps every plant and controller message (no sequence gap, no stall).

    Frozen together with other nodes restarting, the attacker has stalled the recorder for
    seconds (README "Faults"); the recorder's health then counts the stall (``stalls``,
    ``first_stall_t``) and this test would name it.
    """
    sc = _scenario(start_run.tmp, restart=["attacker"], lease_s=LEASE_S)
    run = start_run(f"fra{secrets.token_hex(2)}", 60.0, "--no-attack", "--no-defense",
                    scenario=sc)
    frozen = None
    try:
        _, frozen = _freeze_attacker(run)
        t_stop = time.monotonic()
        _wait_output(run, rf"node attacker \(pid {frozen}\) is frozen", LEASE_S + 30)
        detected_s = time.monotonic() - t_stop
        _wait_output(run, r"node attacker \(pid \d+\) is live again", 75)
        live_ns = time.time_ns()
        run.snapshot_pids()
        _end_run(run, 5.0)  # routes to the new peer take seconds on a loaded machine
    finally:
        _thaw_and_kill(frozen)
    print(f"frozen attacker reported {detected_s:.2f} s after SIGSTOP (lease {LEASE_S:g} s)")
    assert detected_s <= LEASE_S + FREEZE_MARGIN_S, detected_s
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []
    recorder = json.loads((run.out / "summary.json").read_text())["nodes"]["recorder"]
    assert recorder["stalls"] == 0, recorder  # first_stall_t says from when
    rec = read_recording(run.out / "run.mcap")
    for i in range(1, 6):
        for leaf in ("y", "u", "yhat"):
            seq = rec.series[f"agent/{i}/{leaf}"].seq
            assert np.all(np.diff(np.sort(seq)) == 1), (i, leaf)  # nothing lost meanwhile
        assert np.sum(rec.series[f"agent/{i}/uc"].log_time > live_ns) > 0, i


#: How long the old failure froze the attacker while other nodes restarted (README "Faults").
FREEZE_S = 8.0


@pytest.mark.net
def test_a_frozen_attacker_beside_restarting_nodes_does_not_stall_the_recorder(
        start_run: Callable[..., LiveRun]) -> None:
    """The old failure (issue 15, item 4): the attacker hop frozen for 8 s while a
    controller and a gateway are killed and restarted stalled the recorder for seconds in
    3 runs of 5, its Zenoh threads waiting for the GIL while two fresh interpreters
    imported numpy, scipy and numba beside 15 nodes. The recorder must receive on: no
    stall, and no sequence gap in any plant's y or in the yhat of a controller not
    killed."""
    sc = _scenario(start_run.tmp, restart=["controller", "gateway", "attacker"])
    run = start_run(f"frs{secrets.token_hex(2)}", 60.0, "--no-attack", "--no-defense",
                    scenario=sc)
    frozen = None
    try:
        pids, frozen = _freeze_attacker(run)
        t_stop = time.monotonic()
        for name in ("controller-2", "gateway-4"):
            os.kill(pids[name], signal.SIGKILL)
        for name in ("controller-2", "gateway-4"):
            _wait_output(run, rf"node {name} \(pid \d+\) is live again", 75)
        time.sleep(max(0.0, FREEZE_S - (time.monotonic() - t_stop)))
        os.kill(frozen, signal.SIGCONT)
        run.snapshot_pids()
        _end_run(run, 4.0)
    finally:
        _thaw_and_kill(frozen)
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []
    summary = json.loads((run.out / "summary.json").read_text())
    recorder = summary["nodes"]["recorder"]
    links = summary["links"]
    print(f"recorder: {recorder['stalls']} stalls; missing per link: "
          + ", ".join(f"{k} {v.get('missing')}" for k, v in links.items()))
    assert recorder["stalls"] == 0, recorder  # first_stall_t says from when
    rec = read_recording(run.out / "run.mcap")
    for i in range(1, 6):
        leaves = ("y", "yhat") if i != 2 else ("y",)
        for leaf in leaves:
            seq = rec.series[f"agent/{i}/{leaf}"].seq
            assert np.all(np.diff(np.sort(seq)) == 1), (i, leaf)
