"""The parts of the node processes, each without a network: attack commands, statistics,
pacing, the start message, the plant, gateway, controller and recorder loops fed by hand,
and their warm-up."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from hil.core.attacks import AttackSpec
from hil.net.codec import STATUS_FIELDS
from hil.nodes.commands import AttackBook
from hil.nodes.controller import status_vector
from hil.nodes.options import NodeArgs
from hil.nodes.pacing import Pacer
from hil.nodes.protocol import StartInfo
from hil.nodes.stats import Histogram, NodeStats
from hil.runtime.results import commanded_attacks
from hil.scenario import assemble
from tests.builders import Sample, make_node
from tests.e2e.conftest import SCENARIO


def _cmd(book: AttackBook, t: float, **cmd: object) -> dict:
    return book.handle(json.dumps(cmd).encode(), t)


def test_attack_book_start_list_stop(sc) -> None:
    book = AttackBook(sc, list(sc.attacks))
    assert [e.id for e in book.entries] == ["s1", "s2", "s3", "s4"]
    r = _cmd(book, 1.0, op="start", agent=4, kind="sine", amplitude=15, frequency=2,
             duration=3)
    assert r["ok"] and r["id"] == "c1"
    a = r["attack"]
    assert (a["agent"], a["start_s"], a["stop_s"]) == (4, 1.0, 4.0)
    assert a["frequency"] == pytest.approx(2.0)
    ua = book.inject(1.1)
    assert ua[3, 0] == pytest.approx(15 * math.sin(2 * math.pi * 2 * 1.1))
    assert _cmd(book, 1.2, op="stop", id="c1") == {"ok": True, "stopped": ["c1"], "t": 1.2}
    assert book.inject(1.3)[3, 0] == 0.0
    listing = _cmd(book, 1.3, op="list")["attacks"]
    assert [(x["id"], x["active"]) for x in listing][-1] == ("c1", False)
    assert _cmd(book, 2.5, op="stop", all=True)["stopped"] == ["s1", "s2", "s3", "s4"]
    assert not book.inject(3.0).any()


@pytest.mark.parametrize(("cmd", "error"), [
    ({"op": "start", "agent": 9}, "agent must be an integer 1..5"),
    ({"op": "start", "agent": True}, "agent must be an integer"),
    ({"op": "start", "agent": 1, "kind": "laser"}, "unknown kind 'laser'"),
    ({"op": "start", "agent": 1, "amplitude": "big"}, "amplitude must be a finite number"),
    ({"op": "start", "agent": 1, "duration": -1}, "duration must be positive"),
    ({"op": "start", "agent": 1, "frequency": 1, "omega": 2}, "not both"),
    ({"op": "start", "agent": 1, "colour": "red"}, "unknown field 'colour'"),
    ({"op": "stop"}, 'stop needs "id", "agent" or "all"'),
    ({"op": "stop", "id": "c7"}, "no attack with id 'c7'"),
    ({"op": "launch"}, "unknown op 'launch'"),
])
def test_bad_commands_get_an_error_reply(sc, cmd: dict, error: str) -> None:
    r = AttackBook(sc, []).handle(json.dumps(cmd).encode(), 0.5)
    assert r["ok"] is False and error in r["error"]


def test_non_json_commands_are_refused(sc) -> None:
    book = AttackBook(sc, [])
    for payload in (b"", b"{", b"[1, 2]", b"\xff\xfe"):
        assert book.handle(payload, 0.0)["ok"] is False


def test_an_attack_starts_no_earlier_than_now(sc) -> None:
    r = _cmd(AttackBook(sc, []), 2.0, op="start", agent=1, at=0.5)
    assert r["attack"]["start_s"] == 2.0


def test_commanded_attacks_come_back_from_health(sc) -> None:
    book = AttackBook(sc, [])
    _cmd(book, 1.0, op="start", agent=2, kind="step", amplitude=3, duration=1)
    health = {"attacker": {"attacks": [book.describe(e, 1.0) for e in book.entries]}}
    (spec,) = commanded_attacks(health)
    assert spec == AttackSpec(agent=1, kind="step", amplitude=3.0, omega=2 * math.pi,
                              start=1.0, stop=2.0)


def test_histogram_percentiles_and_merge() -> None:
    h = Histogram()
    assert h.summary()["p50_us"] is None
    for us in range(1, 101):
        h.add(us * 1000 - 1)
    assert h.percentiles_us() == [50.0, 99.0]
    h.add(10**12)  # beyond the last bin: counted, max exact
    assert h.summary()["max_us"] == 1e9
    g = Histogram()
    g.add(-5)  # negative (clock step) counts as 0
    g.merge(h)
    assert g.count == 102


def test_histogram_percentiles_do_not_clip_at_any_latency() -> None:
    """Slow hops (a recorder behind by 0.7 s) read as they were, to 0.2%, not as a cap."""
    rng = np.random.default_rng(0)
    for scale_ns in (3e4, 2e6, 7e8, 4e10):
        v = rng.exponential(scale_ns, 5000).astype(np.int64)
        h = Histogram()
        for x in v:
            h.add(int(x))
        exact = np.percentile(v, [50, 99], method="inverted_cdf") / 1e3
        for got, want in zip(h.percentiles_us(), exact, strict=True):
            assert want <= got <= max(want * 1.002, want + 1.0), (scale_ns, got, want)


def test_node_stats_count_misses_and_links() -> None:
    st = NodeStats()
    st.tick(10_000, 1_000_000)
    st.tick(2_000_000, 1_000_000)
    st.received("y", 100, 300_100)
    st.reject("tag")
    d = st.as_dict()
    assert d["ticks"] == 2 and d["deadline_misses"] == 1
    assert d["rx_latency"]["y"]["p50_us"] == 300.0 and d["rejected"] == {"tag": 1}


def test_pacer_deadlines_are_absolute() -> None:
    now = [1_000]
    p = Pacer(t0_ns=10_000, period_ns=1_000, phase=0.5, clock=lambda: now[0])
    assert p.deadline(0) == 10_500 and p.deadline(3) == 13_500
    assert p.scenario_time(2) == pytest.approx(2.5e-6)
    now[0] = 20_000  # far behind: no wait, lateness measured against the deadline
    assert p.wait(3) == 20_000 - 13_500
    real = Pacer(time.time_ns() + 2_000_000, 1_000_000)
    late = real.wait(0)
    assert 0 <= late < 50_000_000


def test_pacer_returns_on_stop() -> None:
    p = Pacer(time.time_ns() + 60 * 10**9, 1_000_000)
    t = time.monotonic()
    assert p.wait(0, stop=lambda: True) == 0
    assert time.monotonic() - t < 0.5


def test_start_message_round_trip_and_errors() -> None:
    s = StartInfo("r1", 123, 4.0, 500.0, "x", "abcd", False, True, ["plant-1"])
    assert StartInfo.from_json(s.to_json()) == s
    assert s.end_ns == 123 + 4 * 10**9
    for bad in (b"nope", b"[]", b'{"run_id": "r1"}',
                json.dumps({**json.loads(s.to_json()), "duration_s": -1}).encode()):
        with pytest.raises(ValueError):
            StartInfo.from_json(bad)


def test_status_vector_matches_the_codec_layout(sc) -> None:
    bank = assemble.controllers(sc, [0])
    step = bank.step(np.zeros((1, sc.p)), np.zeros((1, sc.p)))
    v = status_vector(step, {"ok": 7, "tag": 2, "replay": 1})
    from hil.net.codec import STATUS_FIELDS

    f = {name: v[k] for k, name in enumerate(STATUS_FIELDS)}
    assert (f["accepted"], f["rejected_tag"], f["rejected_replay"]) == (7, 2, 1)
    assert len(v) == len(STATUS_FIELDS) + sc.p


def test_plant_applies_commands_by_their_tick_and_has_a_watchdog(sc, tmp_path) -> None:
    from hil.net.codec import Kind, encode

    plant = make_node("plant", sc, tmp_path)
    plant.started(StartInfo("r", 0, 1.0, 1000.0, "x", "d"))
    for seq, v in ((0, 1.0), (2, 3.0), (1, 2.0), (4, 5.0)):  # seq 1 arrives after seq 2
        plant.inbox.append((encode(Kind.UC, 1, seq, 0, 0.0, [v]), 10))
    plant.inbox.append((b"junk", 10))
    plant._take_uc(1)  # tick 2 applies controller tick 1's command, not the later ones
    pol = plant.policy
    assert plant.uc[0, 0] == 2.0 and pol.uc_seq == 1 and sorted(pol.pending) == [2, 4]
    plant._take_uc(3)  # tick 4: 3's never came, the newest older one applies (a slip)
    assert plant.uc[0, 0] == 3.0 and list(plant.policy.pending) == [4]
    plant.inbox.append((encode(Kind.UC, 1, 2, 0, 0.0, [9.0]), 10))  # a duplicate, too late
    plant._take_uc(4)
    assert plant.uc[0, 0] == 5.0 and plant.stats.rejected == {"stale": 1, "malformed": 1}
    plant._watchdog(10 + plant.watchdog_ns // 2)
    assert not plant.in_failsafe and plant.uc[0, 0] == 5.0
    plant._watchdog(11 + plant.watchdog_ns)
    assert plant.in_failsafe and plant.failsafe_entries == 1 and plant.uc[0, 0] == 0.0  # zero


def test_plant_flags_a_slip_with_the_lag_of_the_command_it_applied(sc, tmp_path) -> None:
    from hil.net.codec import Kind, decode, encode, slip_lag

    plant = make_node("plant", sc, tmp_path)
    plant.started(StartInfo("r", time.time_ns(), 1.0, 1000.0, "x", "d"))
    ys: list[int | None] = []
    sink = type("P", (), {"put": lambda _self, b: ys.append(slip_lag(decode(b).flags)),
                          "add": lambda _self, b: None})()
    plant.pub_y, plant.pub_x = sink, sink
    for k in range(8):  # commands 0..6 (command q arrives at tick q + 1), but 3 and 4 never
        if k >= 1 and k - 1 not in (3, 4):
            plant.inbox.append((encode(Kind.UC, 1, k - 1, 0, 0.0, [float(k)]), time.time_ns()))
        plant.tick(k, k * sc.dt)
    # tick k's y reports the command applied over [k-1, k): 2's over [4, 5), [5, 6)
    assert ys == [0, 0, 0, 0, 0, 1, 2, 0] and plant.policy.slips == 2
    plant._watchdog(time.time_ns() + plant.watchdog_ns + 1)  # fail-safe zero from tick 8 on
    plant.tick(8, 8 * sc.dt)
    plant.tick(9, 9 * sc.dt)
    assert ys[-2:] == [0, None]  # over [8, 9): none applied


def test_gateway_signs_events_and_drops_bad_samples(sc, tmp_path) -> None:
    from hil.net.auth import Verifier
    from hil.net.codec import Kind, encode
    from hil.net.keys import load_key

    gw = make_node("gateway", sc, tmp_path)
    sent: list[bytes] = []
    gw.pub_meas = type("P", (), {"put": lambda _self, b: sent.append(b)})()
    gw._on_y(Sample(encode(Kind.Y, 1, 0, time.time_ns(), 0.0, [5.0])))  # first: always fires
    gw._on_y(Sample(encode(Kind.Y, 1, 0, time.time_ns(), 0.0, [9.0])))  # duplicate seq
    gw._on_y(Sample(encode(Kind.Y, 2, 1, time.time_ns(), 0.0, [5.0])))  # another agent's
    gw._on_y(Sample(b"\x00" * 40))
    assert len(sent) == 1 and gw.stats.rejected == {"replay": 1, "malformed": 2}
    v = Verifier(load_key(tmp_path / "keys", 1), "r", 1, 5.0)
    msg, reason = v.check(sent[0])
    assert reason == "ok" and msg is not None and msg.values.tolist() == [5.0]


def test_controller_rejections_never_reach_the_observer(sc, tmp_path) -> None:
    from hil.net.auth import Signer
    from hil.net.keys import load_key

    ctl = make_node("controller", sc, tmp_path, agent=2)
    good = Signer(load_key(tmp_path / "keys", 2), "r", 2)
    forged = Signer(bytes(32), "r", 2)
    now = time.time_ns()
    ctl.meas_in.extend([(forged.sign(5, now, 0.0, [99.0]), now),
                        (good.sign(0, now, 0.0, [1.5]), now),
                        (good.sign(0, now, 0.0, [7.0]), now)])  # replayed seq
    ctl._receive_meas()
    assert ctl.loop.ybar_at(0).tolist() == [1.5]
    assert ctl.verifier.counts["tag"] == 1 and ctl.verifier.counts["replay"] == 1
    sent: list[bytes] = []
    sink = type("P", (), {"put": lambda _self, b: sent.append(b),
                          "add": lambda _self, b: sent.append(b)})()  # a Packer's add, too
    ctl.pub_u = ctl.pub_yhat = ctl.pub_status = sink
    ctl.tick(0, 0.0005)
    assert len(sent) == 3 and ctl.loop.steps == 1


def test_controller_takes_a_reordered_measurement_once_and_puts_it_at_its_tick(
        sc, tmp_path) -> None:
    """The sensor link may reorder (jitter, or the attacker's delay): a measurement
    overtaken by a later one is still accepted (the replay guard's sliding window), once,
    and the loop re-runs from its tick; a copy of it is a replay."""
    from hil.net.auth import Signer
    from hil.net.keys import load_key

    ctl = make_node("controller", sc, tmp_path, agent=1)
    loop = ctl.loop
    sign, dt, now = Signer(load_key(tmp_path / "keys", 1), "r", 1).sign, sc.dt, time.time_ns()
    ctl.meas_in.append((sign(0, now, 0.0, [1.0]), now))
    ctl._receive_meas()
    for k in range(8):
        loop.step(k)
    late = sign(1, now, 6 * dt, [6.0])
    ctl.meas_in.extend([(sign(2, now, 7 * dt, [7.0]), now), (late, now), (late, now)])
    ctl._receive_meas()
    assert ctl.verifier.counts["ok"] == 3 and ctl.verifier.counts["replay"] == 1
    loop.step(8)
    assert loop.late_meas == 2 and loop.reruns == 1 and loop.rerun_ticks == 2  # ticks 6, 7
    assert loop.history.ybar_of(6).tolist() == [6.0]
    assert loop.history.ybar_of(7).tolist() == [7.0] and loop.ybar.tolist() == [7.0]
    assert loop.lost == 0 and loop.contig == 2


def test_a_loose_key_file_is_one_warning_line_in_the_node_log(sc, tmp_path, capsys) -> None:
    from hil.net.keys import generate, key_path

    keys = tmp_path / "keys"
    generate(keys, sc.n)
    key_path(keys, 1).chmod(0o644)
    make_node("gateway", sc, tmp_path)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gateway-1: warning: ") and "chmod 600" in err[0]
    make_node("gateway", sc, tmp_path, agent=2)  # a private key file: nothing said
    assert capsys.readouterr().err == ""


def test_realtime_pacing_is_granted_or_refused_with_a_reason() -> None:
    """SCHED_FIFO for the calling thread: granted (root/CAP_SYS_NICE) and then undone, or
    refused with one reason; an impossible priority is refused, never raised."""
    import os
    import threading

    from hil.sched import realtime

    out: dict[str, object] = {}

    def probe() -> None:  # a thread of its own: the test process keeps its policy
        out["why"] = realtime(10)
        out["policy"] = os.sched_getscheduler(0)
        out["bad"] = realtime(1000)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    assert (out["why"] is None and out["policy"] == os.SCHED_FIFO) or (
        isinstance(out["why"], str) and "SCHED_FIFO" in out["why"])
    assert isinstance(out["bad"], str) and "SCHED_FIFO" in out["bad"]


def test_node_garbage_collector_is_kept_off_the_tick_path() -> None:
    import gc

    from hil.nodes.base import quiet_gc

    before = gc.get_threshold()
    try:
        quiet_gc()
        assert gc.get_freeze_count() > 1000 and gc.get_threshold()[0] == 7000
    finally:
        gc.unfreeze()
        gc.set_threshold(*before)


def test_recorder_stores_each_message_of_a_pack_as_its_own(sc, tmp_path) -> None:
    """Truth and status come a pack at a time (hil.nodes.packer): the recording holds every
    message of a pack with its own seq and publish time, as encoded; a payload that is no
    whole pack is kept as it came (evidence)."""
    from hil.net.codec import Kind, encode, pack
    from hil.nodes import node_class
    from hil.recording.reader import read_recording

    out = tmp_path / "r.mcap"
    rec = node_class("recorder")(NodeArgs("recorder", SCENARIO, "r", None, out=str(out)), sc)
    n = len(STATUS_FIELDS) + 1
    msgs = [encode(Kind.STATUS, 2, s, 1000 + s, s * sc.dt, np.zeros(n)) for s in range(5)]
    rec._write("hil/r/agent/2/status", pack(msgs[:3]), 7)
    rec._write("hil/r/agent/2/status", pack(msgs[3:]), 8)
    rec._write("hil/r/truth/1/x", b"HL-not-a-pack", 9)
    rec.writer.close()
    got = read_recording(out, keep_raw=True)
    status = got.series["agent/2/status"]
    assert status.seq.tolist() == [0, 1, 2, 3, 4] and status.log_time.tolist() == [7] * 3 + [8] * 2
    assert got.raw["agent/2/status"] == msgs
    assert status.publish_time.tolist() == [1000, 1001, 1002, 1003, 1004]
    assert got.undecodable == 1 and got.raw["truth/1/x"] == [b"HL-not-a-pack"]


def _signatures() -> dict[str, int]:
    """How many signatures each compiled kernel of hil.core has in this process."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import hil.core

    out = {}
    for info in pkgutil.iter_modules(hil.core.__path__):
        mod = importlib.import_module(f"hil.core.{info.name}")
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == mod.__name__:
                out[f"{info.name}.{name}"] = len(obj.signatures)
    return out


def test_warm_up_compiles_every_signature_the_run_uses(sc, tmp_path) -> None:
    """A node's warm-up must leave nothing to compile mid-run: a kernel fed a received
    value (a read-only view, before the codec copied it) compiled a second signature at
    the first message, in every node at once, on the first run of a fresh install."""
    from hil.net.auth import Signer
    from hil.net.codec import Kind, encode
    from hil.net.keys import load_key

    gw, ctl, plant = (make_node(k, sc, tmp_path) for k in ("gateway", "controller", "plant"))
    for node in (gw, ctl, plant):
        node.warm_up()
    before = _signatures()
    start = StartInfo("r", time.time_ns(), 1.0, 1000.0, "x", "d")
    sink = type("P", (), {"put": lambda _self, b: None, "add": lambda _self, b: None})()
    gw.pub_meas = sink
    gw._on_y(Sample(encode(Kind.Y, 1, 0, time.time_ns(), 0.0, [5.0])))
    ctl.pub_u = ctl.pub_yhat = ctl.pub_status = sink
    signer = Signer(load_key(tmp_path / "keys", 1), "r", 1)
    ctl.meas_in.append((signer.sign(0, time.time_ns(), 0.0, [1.5]), time.time_ns()))
    ctl.yhat_in.append((1, encode(Kind.YHAT, 2, 0, time.time_ns(), 0.0, [0.5]), 0))
    ctl.tick(0, 0.0)
    plant.started(start)
    plant.pub_y = plant.pub_x = sink
    plant.inbox.append((encode(Kind.UC, 1, 0, 0, 0.0, [1.0]), time.time_ns()))
    plant.tick(0, 0.0)
    plant.tick(1, sc.dt)
    assert _signatures() == before


def test_health_reads_the_stats_while_new_links_arrive():
    """The health thread reads NodeStats while receive threads add a link's first arrival;
    reading the live dict raised 'dictionary changed size during iteration' and killed the
    health thread (a controller then never reported its time: seen in tests/e2e)."""
    import sys
    import threading

    from hil.nodes.stats import NodeStats

    stats = NodeStats()
    stop = threading.Event()

    def arrivals() -> None:
        for k in range(300):
            stats.received(f"link-{k}", 0, 1000)
        stop.set()

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter allows
    t = threading.Thread(target=arrivals)
    t.start()
    try:
        while not stop.is_set():
            stats.as_dict()
    finally:
        stop.set()
        t.join()
        sys.setswitchinterval(old)
