"""Hostile input against a live run: a foreign Zenoh client puts generated bad payloads on
every key a node subscribes to, and no node crashes, stalls or loses count.

During a short run of paper case A (250 Hz, --no-defense, as the other e2e tests) the test
joins the run's router as a plain client and puts, on ``agent/<i>/{y,meas,u,uc,yhat}`` of
every agent, on ``control/start`` and as queries on ``attacker/cmd``: random bytes, empty
and truncated messages, valid headers with the wrong kind, agent, size or length, NaN/inf
values and t_sim, unknown kinds and versions, oversized payloads, measurements signed with
the real key but replayed, stale, misaddressed, of the wrong size or NaN, non-JSON and
wrong JSON. Every payload is checked to be invalid for its receiver before it is sent (a
local Verifier for measurements), so the receivers' counters must match exactly:

* each receiver's ``rejected`` counters in summary.json "nodes" add up to what was put on
  its keys (measurements: by the verifier's reason), and every node counts each foreign
  start message; every command gets exactly one refusal;
* the run ends with exit 0, every plant and controller ran every tick, plants' deadline
  misses stay under a bound, controllers accepted exactly the gateways' events (but those
  a controller starved by the machine's load took up after the freshness window: stale);
* the recorder kept every bad payload byte for byte (evidence), and summary.json exists.

The codec alone is fuzzed by hypothesis in tests/net/test_fuzz_codec.py; the fixes this test
found are pinned without a network in test_fuzz_receive.py.
"""

from __future__ import annotations

import json
import math
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hil.bench.fuzz import LEAF_KIND, codec_garbage, valid_for
from hil.net import keyexpr as kx
from hil.net.auth import Signer, Verifier
from hil.net.codec import (
    Kind,
    encode,
)
from hil.net.keys import load_key
from hil.net.session import make_config
from hil.recording.reader import read_recording
from hil.runtime.plan import plan as node_plan
from hil.scenario.tick import load_for_run
from tests.e2e.conftest import SCENARIO, TICK_HZ, LiveRun, meas_sent, output_of, wait_for

pytestmark = pytest.mark.net

DURATION = 8.0
FUZZ_FROM_S = 0.8  # scenario s: every node is in its loop
FUZZ_UNTIL_S = DURATION - 1.5  # the plants' last ticks still drain their inboxes after it
PER_KEY = 24  # generated payloads per agent key
N_START = 20
N_CMD = 20
BURST = 25
#: Plants' deadline misses / ticks. The machine is shared with other engineers' runs (load
#: averages of 20-40 on 2 cores were seen, with 25% misses and no fuzzer at all): the bound
#: catches a plant stalled by hostile input (it would miss nearly every tick after it),
#: not the machine's jitter.
MISS_BOUND = 0.5
SEED = 20260615


# ----- generators: every payload is invalid for the node that receives it ---------------

def signed_garbage(rng: random.Random, real: Signer, other_key: Signer, agent: int,
                   n_agents: int, p: int) -> list[tuple[bytes, str]]:
    """Measurements that pass (or nearly pass) the tag, with the reason they must get."""
    now, v = time.time_ns(), [rng.uniform(-1, 1) for _ in range(p)]
    body_nan = encode(Kind.MEAS, agent, 10**8, now, 1.0, np.array([math.nan] * p))
    misaddressed = encode(Kind.MEAS, agent % n_agents + 1, 10**8 + 1, now, 1.0, np.array(v))
    body = encode(Kind.MEAS, agent, 10**8 + 4, now, 1.0, np.array(v))
    return [
        (real.sign(0, now, 1.0, v), "replay"),  # seq 0 was accepted long ago
        (real.sign(10**8 + 2, now - 3_600 * 10**9, 1.0, v), "stale"),
        (real.sign(10**8 + 3, now, 1.0, [*v, 0.5]), "malformed"),  # tagged, wrong size
        (body_nan + real.tag(body_nan), "malformed"),  # tagged NaN
        (misaddressed + real.tag(misaddressed), "agent"),
        (body + other_key.tag(body), "tag"),  # another agent's key
    ]


START_GARBAGE = [b"", b"\xff\xfe", b"not json", b"[]", b"null", b"{}", b'{"run_id": 3}',
                 b"[" * 50_000, b'{"t0_ns": "soon"}', b'{"run_id": "fz", "t0_ns": 1}']
CMD_GARBAGE = [b"", b"\x00\xff", b"{", b"[1, 2]", b"[" * 50_000 + b"]" * 50_000,
               b'{"op": "launch"}', b'{"op": null}', b'{"op": "start", "agent": 9}',
               b'{"op": "start", "agent": 1, "frequency": 1e308}',
               b'{"op": "start", "agent": 1, "kind": "random", "seed": -1}',
               b'{"op": "start", "agent": 1, "kind": "random", "hold": 1e-300}',
               b'{"op": "start", "agent": 1, "amplitude": NaN}',
               b'{"op": "start", "agent": true}', b'{"op": "start", "agent": 1, "x": 1}',
               b'{"op": "stop"}', b'{"op": "stop", "id": "c99"}',
               b'{"op": "forge", "agent": 7}', b'{"op": "forge", "agent": 1, "mode": "x"}',
               b'{"op": "forge", "agent": 1, "rate": 1e9}', b'{"op": "forge", "x": 1}']


def plan_payloads(sc, run_id: str, keys: Path) -> tuple[list[tuple[str, bytes]],
                                                        dict[int, Counter]]:
    """(key, payload) to put, shuffled, and per agent the reasons its measurements get."""
    rng = random.Random(SEED)
    out: list[tuple[str, bytes]] = []
    reasons: dict[int, Counter] = {}
    signers = {a: Signer(load_key(keys, a), run_id, a) for a in range(1, sc.n + 1)}
    for a in range(1, sc.n + 1):
        verifier = Verifier(load_key(keys, a), run_id, a, 1.0, n_values=sc.p)
        reasons[a] = Counter()
        for leaf, kind in LEAF_KIND.items():
            gen = codec_garbage(rng, kind, a, sc.n, sc.p, huge=a == 1)
            got = 0
            while got < PER_KEY:
                b = next(gen)
                if leaf == "meas":
                    reason = verifier.check(b)[1]
                    assert reason != "ok"
                    reasons[a][reason] += 1
                elif valid_for(leaf, a, sc.p, b):
                    continue  # valid by chance: not bad input
                out.append((kx.agent_key(run_id, a, leaf), b))
                got += 1
        for b, reason in signed_garbage(rng, signers[a], signers[a % sc.n + 1], a, sc.n,
                                        sc.p):
            out.append((kx.agent_key(run_id, a, "meas"), b))
            reasons[a][reason] += 1
    starts = [START_GARBAGE[k % len(START_GARBAGE)] + (b" " * (k // len(START_GARBAGE)))
              for k in range(N_START)]  # distinct bytes, never the leader's own
    out += [(kx.control_start(run_id), b) for b in starts]
    rng.shuffle(out)
    return out, reasons


# ----- the test -------------------------------------------------------------------------

def _t0(session: zenoh.Session, run_id: str, timeout: float) -> int:
    got: list[int] = []
    sub = session.declare_subscriber(kx.control_start(run_id),
                                     lambda s: got.append(json.loads(s.payload.to_bytes())
                                                          ["t0_ns"]))
    wait_for(lambda: got, timeout, "the start message")
    sub.undeclare()
    return got[0]


def _commands(session: zenoh.Session, run_id: str) -> list[tuple[bytes, list[dict]]]:
    """Each bad command and the replies it got (the attacker must send exactly one)."""
    return [(payload, [json.loads(r.ok.payload.to_bytes())
                       for r in session.get(kx.attacker_cmd(run_id), payload=payload,
                                            timeout=10.0) if r.ok is not None])
            for payload in (CMD_GARBAGE * 2)[:N_CMD]]


#: health documents on plant-1's key that do not come from plant-1
FOREIGN_HEALTH = (b"\xff not json", json.dumps({"node": "plant-2", "ticks": 1}).encode(),
                  b"[1, 2]", b"[" * 50_000 + b"]" * 50_000)


def test_hostile_payloads_on_every_key_are_counted_and_harmless(
        start_run: Callable[..., LiveRun]) -> None:
    sc = load_for_run(SCENARIO, TICK_HZ)
    run = start_run("fz", DURATION, "--no-defense")
    plan, meas_reasons = plan_payloads(sc, run.run_id, start_run.keys)
    endpoint = wait_for(run.endpoint, 60, "the run's endpoint")
    session = zenoh.open(make_config("client", connect=[endpoint]))
    try:
        t0 = _t0(session, run.run_id, 90)
        pubs = {k: session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE)
                for k in {k for k, _ in plan}}
        while time.time_ns() < t0 + FUZZ_FROM_S * 1e9:
            time.sleep(0.05)
        run.snapshot_pids()
        replies: list[tuple[bytes, list[dict]]] = []
        queries = threading.Thread(target=lambda: replies.extend(_commands(session,
                                                                           run.run_id)))
        queries.start()
        # bursts, not one sleep per message: on a loaded machine each sleep oversleeps
        for k0 in range(0, len(plan), BURST):
            for k, b in plan[k0: k0 + BURST]:
                pubs[k].put(b)
            time.sleep(0.02)
        # as the other puts: Zenoh's default (drop) let the router drop one of the four on
        # its way to the supervisor under load (the recorder had all four; a run missed 1)
        health = session.declare_publisher(kx.node_key(run.run_id, "plant-1", "health"),
                                           congestion_control=zenoh.CongestionControl.BLOCK,
                                           reliability=zenoh.Reliability.RELIABLE)
        for b in FOREIGN_HEALTH:  # the supervisor must not take these for plant-1's health
            health.put(b)
        puts_done = (time.time_ns() - t0) / 1e9
        queries.join(60)
        late = (time.time_ns() - t0) / 1e9
        assert late < FUZZ_UNTIL_S, (f"fuzzing ended at t = {late:.2f} s (puts at "
                                     f"{puts_done:.2f} s), too close to the end")
    finally:
        session.close()
    assert len(replies) == N_CMD
    assert run.wait(180) == 0, output_of(start_run.tmp, run.run_id)
    for payload, got in replies:
        assert len(got) == 1 and got[0]["ok"] is False and got[0]["error"], (payload[:40], got)
    summary = json.loads((run.out / "summary.json").read_text())
    check_counts(sc, summary["nodes"], plan, meas_reasons)
    check_valid_traffic(sc, summary["nodes"])
    check_recorded(run.out / "run.mcap", run.run_id, plan)
    assert summary["nodes"]["plant-1"]["ticks"] == round(DURATION * TICK_HZ)  # its own
    # the foreign documents on plant-1's key carry no tag of the run's health key
    assert (f"ignored {len(FOREIGN_HEALTH)} forged health document(s) (failed "
            f"authentication): plant-1 {len(FOREIGN_HEALTH)}"
            in output_of(start_run.tmp, run.run_id))


def _sent(plan: list[tuple[str, bytes]], run_id: str, leaf: str, agent: int) -> int:
    k = kx.agent_key(run_id, agent, leaf)
    return sum(1 for key, _ in plan if key == k)


def check_counts(sc, nodes: dict, plan: list[tuple[str, bytes]],
                 meas: dict[int, Counter]) -> None:
    """Every bad payload counted by each of its receivers, with the expected reason."""
    run_id = kx.parse(plan[0][0]).run_id
    starts = sum(1 for k, _ in plan if k.endswith("/control/start"))
    for name, doc in nodes.items():
        assert doc["rejected"].get("start") == starts, (name, doc["rejected"])
        assert not doc.get("callback_errors"), (name, doc)
    needs_y = any(a.when != "time" for a in sc.attacks)
    n_u = sum(_sent(plan, run_id, "u", a) + (_sent(plan, run_id, "y", a) if needs_y else 0)
              for a in range(1, sc.n + 1))
    assert nodes["attacker"]["rejected"] == {"malformed": n_u, "command": N_CMD,
                                             "start": starts}
    assert nodes["recorder"]["rejected"] == {"start": starts}
    for a in range(1, sc.n + 1):
        assert nodes[f"plant-{a}"]["rejected"] == {"malformed": _sent(plan, run_id, "uc", a),
                                                   "start": starts}
        assert nodes[f"gateway-{a}"]["rejected"] == {"malformed": _sent(plan, run_id, "y", a),
                                                     "start": starts}
        yhat = sum(_sent(plan, run_id, "yhat", j + 1) for j in sc.graph.neighbours(a - 1))
        want = {**meas[a], "malformed_yhat": yhat, "start": starts}
        got = dict(nodes[f"controller-{a}"]["rejected"])
        late = got.get("stale", 0) - want["stale"]  # the gateway's own, see below
        assert late >= 0 and {**got, "stale": want["stale"]} == want, (a, got, want)
        check_accepted(nodes, a, late)


def check_accepted(nodes: dict, agent: int, late: int) -> None:
    """The controller accepted every measurement its gateway sent, except those it took
    up more than the freshness window late: a controller starved by the machine's load
    (seen at load average 30 on 2 cores, missing nearly every tick), not by the fuzzer."""
    ctl, events = nodes[f"controller-{agent}"], meas_sent(nodes[f"gateway-{agent}"])
    assert ctl["accepted"] + late == events > 0, (agent, ctl, events)
    assert late == 0 or ctl["deadline_misses"] > ctl["ticks"] / 2, (agent, ctl)


def check_valid_traffic(sc, nodes: dict) -> None:
    """The run's own traffic went on as without the fuzzer."""
    assert set(nodes) == {s.name for s in node_plan(sc.n)}  # every node's final health arrived
    ticks = sc.ticks(DURATION)
    for a in range(1, sc.n + 1):
        plant, ctl = nodes[f"plant-{a}"], nodes[f"controller-{a}"]
        assert plant["ticks"] == ticks and ctl["ticks"] == ticks, (plant, ctl)
        assert plant["deadline_misses"] <= MISS_BOUND * ticks, plant


def check_recorded(path: Path, run_id: str, plan: list[tuple[str, bytes]]) -> None:
    """The recorder kept every bad payload, byte for byte."""
    raw = read_recording(path, keep_raw=True).raw
    prefix = f"{kx.ROOT}/{run_id}/"
    for k, b in plan:
        if "/agent/" in k:
            topic = k.removeprefix(prefix)
            assert b in raw.get(topic, ()), (topic, b[:40])
