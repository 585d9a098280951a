"""Forged health documents during a live run: counted and ignored (hil.net.healthauth).

A plain (not ``--secure``) run, where anyone on the bus may put on a node's health key: a
foreign client puts well-formed documents for plant-2 that claim the node has finished
(``final``), a billion ticks and another pid, unsigned, with a random tag, with a tag made
with the run's key for another run, and an authentic document of plant-2 with its real
tag but a changed tick count. The run must end as it would have (exit 0), the supervisor
must count every forgery and believe none (summary.json), ``hil nodes`` must show the real
plant-2, the recorder must set them apart and the report read only authentic documents.
"""

from __future__ import annotations

import json
import secrets
import stat
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from hil.net import healthauth
from hil.net import keyexpr as kx
from hil.net.healthauth import HealthSigner, attachment_bytes
from hil.net.session import make_config
from hil.recording.reader import read_recording
from hil.report.analysis import analyse
from hil.runtime.inspect import health_verifier, list_nodes
from tests.e2e.conftest import LiveRun, node_pids, output_of, started, wait_for

pytestmark = pytest.mark.net

DURATION = 3.0
#: Forging lasts from about t0 - 1 s to t0 + 2 s: every forgery reaches the supervisor and
#: the recorder (both subscribed before t0) well before the run's end.
FORGE_S = 3.0
VICTIM = "plant-2"
BIG = 10**9


class Forger:
    """A foreign client that puts forged health documents on the victim's key."""

    def __init__(self, endpoint: str, run_id: str, key: bytes) -> None:
        self.session = zenoh.open(make_config("client", connect=[endpoint]))
        self.key = kx.node_key(run_id, VICTIM, "health")
        # remote only: our own subscriber below must see plant-2's documents, not ours
        self.pub = self.session.declare_publisher(self.key,
                                                  allowed_destination=zenoh.Locality.REMOTE)
        self.other_run = HealthSigner(key, run_id + "x")
        self.real: list[tuple[bytes, bytes | None]] = []
        self.sub = self.session.declare_subscriber(
            self.key, lambda s: self.real.append((s.payload.to_bytes(), attachment_bytes(s))))
        self.put = self.tampered = 0

    def forgeries(self) -> list[tuple[bytes, bytes | None]]:
        """One of each kind of forgery (payload, attachment)."""
        claim = json.dumps({"node": VICTIM, "kind": "plant", "pid": 1, "agent": 2, "seq": 0,
                            "t_send_ns": time.time_ns(), "t": 99.0, "final": True,
                            "ticks": BIG, "deadline_misses": BIG}).encode()
        out = [(claim, None), (claim, secrets.token_bytes(32)),
               (claim, self.other_run.tag(claim))]
        authentic = [(p, a) for p, a in self.real if a is not None]
        if authentic:  # the real tag on a changed document
            payload, tag = authentic[-1]
            doc = json.loads(payload)
            doc["ticks"] = BIG
            out.append((json.dumps(doc).encode(), tag))
        return out

    def run(self, until: float) -> None:
        """Forge every 50 ms until the monotonic time ``until``."""
        while time.monotonic() < until:
            forged = self.forgeries()
            for payload, tag in forged:
                self.pub.put(payload, attachment=tag)
            self.put += len(forged)
            self.tampered += len(forged) == 4
            time.sleep(0.05)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def test_forged_health_is_counted_and_ignored(start_run: Callable[..., LiveRun]) -> None:
    rid = f"hf{secrets.token_hex(3)}"
    run = start_run(rid, DURATION, "--no-attack")
    forger: Forger | None = None
    try:
        endpoint = wait_for(lambda: run.endpoint() or run.proc.poll() is not None, 60,
                            "the run's endpoint")
        assert run.proc.poll() is None, output_of(start_run.tmp, rid)
        key_file = Path(run.env["HIL_RUNTIME_DIR"]) / "runs" / f"{rid}.secrets" / "health.key"
        assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
        key = healthauth.load_key(key_file)[0]
        started(run)  # about lead_s (1 s) before t0: the run ends DURATION after t0
        forger = Forger(str(endpoint), rid, key)
        worker = threading.Thread(target=forger.run, args=(time.monotonic() + FORGE_S,),
                                  daemon=True)
        worker.start()
        pids = node_pids(run)
        for pid in pids.values():  # the key reaches the nodes by file (its path in their
            # environment), never by argv or environment; that they all had it, the
            # summary's verified documents say below (a forked node's /proc environ is
            # the fork server's: hil.runtime.forkserver)
            for what in ("cmdline", "environ"):
                with open(f"/proc/{pid}/{what}", "rb") as f:
                    assert key.hex().encode() not in f.read()
        # hil nodes' reading, in this process (a CLI process starts too slowly for a 3 s
        # run on a loaded machine; its table is tests/net/test_inspect.py's)
        time.sleep(1.0)  # the nodes' first health documents
        with zenoh.open(make_config("client", connect=[str(endpoint)])) as reader:
            listed = list_nodes(reader, rid, 1.2, health_verifier(rid, key_file.parent))
        worker.join(FORGE_S + 5)
        code = run.wait(120)
    finally:
        if forger is not None:  # its session's thread would keep pytest from exiting
            forger.close()
        run.stop()
    log = output_of(start_run.tmp, rid)
    assert code == 0, log
    assert not key_file.parent.exists()  # the run's secrets are removed with it
    assert "forged health document" in log

    # hil nodes: the real plant-2 (its pid), forgeries counted, never shown
    row = next(n for n in listed if n.name == VICTIM)
    assert row.pid == pids[VICTIM] and row.forged and row.forged >= 1, row

    # summary.json: every forgery counted by the supervisor and the recorder, no other
    # node's document refused, plant-2's totals its own
    summary = json.loads((run.out / "summary.json").read_text())
    auth = summary["health_auth"]
    assert auth["signed"] and auth["recorder_verified"]
    assert auth["forged"] == {VICTIM: forger.put}, (auth, forger.put)
    assert auth["recorded_unauthenticated"] == {VICTIM: forger.put}
    plant = summary["nodes"][VICTIM]
    assert plant["pid"] == pids[VICTIM] and 0 < plant["ticks"] <= DURATION * 100 + 1
    assert plant["deadline_misses"] < BIG

    # the report reads only the authentic documents, and says how many were not
    a = analyse(run.out / "run.mcap")
    mine = [h for h in a.health if h.node == VICTIM]
    assert mine and all(h.fields["ticks"] < BIG for h in mine)
    assert a.recording["health_auth"]["unauthenticated"] == {VICTIM: forger.put}
    assert any("failed authentication" in n for n in a.notes)
    rec = read_recording(run.out / "run.mcap")
    assert all(json.loads(j.data)["pid"] == pids[VICTIM]
               for j in rec.json[f"node/{VICTIM}/health"])
    assert len(rec.json[f"node/{VICTIM}/{healthauth.UNAUTHENTICATED_LEAF}"]) == forger.put
    assert forger.tampered >= 1  # the real tag on a changed document was tried too
    print(f"forged health documents: {forger.put} ({forger.tampered} tampered authentic)")
