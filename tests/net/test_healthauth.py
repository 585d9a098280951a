"""Signed health documents (hil.net.healthauth) and those who check them without a bus:
the supervisor's liveness watch, ``hil nodes``, the recorder and the report."""

from __future__ import annotations

import json
import os
import secrets
import stat
import time
from pathlib import Path

import pytest

from hil.net import healthauth
from hil.net.auth import Signer
from hil.net.healthauth import HealthKeyError, HealthSigner, HealthVerifier
from hil.nodes.options import NodeArgs
from hil.runtime.inspect import health_verifier
from hil.runtime.liveness import LivenessWatch
from tests.e2e.conftest import SCENARIO

KEY = secrets.token_bytes(32)
DOC = json.dumps({"node": "plant-1", "kind": "plant", "pid": 7, "ticks": 5,
                  "final": False}).encode()
HEALTH_KEY = "hil/r1/node/plant-1/health"


def test_a_signed_document_verifies_and_any_change_fails() -> None:
    tag = HealthSigner(KEY, "r1").tag(DOC)
    v = HealthVerifier(KEY, "r1")
    assert len(tag) == 32 and v.check(DOC, tag, "plant-1") == "ok"
    for i in (0, len(DOC) // 2, len(DOC) - 1):  # one byte of the payload changed
        bad = bytearray(DOC)
        bad[i] ^= 0x01
        assert v.check(bytes(bad), tag, "plant-1") == "tag"
    flipped = bytes([tag[0] ^ 0x80]) + tag[1:]
    assert v.check(DOC, flipped, "plant-1") == "tag"  # a tampered tag
    assert v.check(DOC, tag[:16], "plant-1") == "tag"  # a short attachment
    assert v.check(DOC, None, "plant-1") == "missing"  # unsigned
    assert v.check(DOC, HealthSigner(KEY, "r2").tag(DOC), "plant-1") == "tag"  # another run
    assert v.check(DOC, HealthSigner(secrets.token_bytes(32), "r1").tag(DOC), "x") == "tag"
    assert v.forged() == {"plant-1": 7, "x": 1}


def test_a_measurement_tag_never_passes_as_a_health_tag() -> None:
    """Same key, same run, same bytes: the domains differ, so do the tags."""
    assert Signer(KEY, "r1", 1).tag(DOC) != HealthSigner(KEY, "r1").tag(DOC)


def test_key_files_are_private_and_bad_ones_are_one_line(tmp_path: Path) -> None:
    path = healthauth.make_key(tmp_path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    key, loose = healthauth.load_key(path)
    assert len(key) == 32 and loose is None
    assert healthauth.key_from_env({}) == (None, None)
    assert healthauth.key_from_env({healthauth.KEY_ENV: str(path)})[0] == key
    with pytest.raises(HealthKeyError, match=r"nokey\.key: key file missing"):
        healthauth.load_key(tmp_path / "nokey.key")
    (tmp_path / "bad.key").write_text("zz\n")
    with pytest.raises(HealthKeyError, match=r"bad\.key: not a hex key"):
        healthauth.load_key(tmp_path / "bad.key")
    os.chmod(path, 0o644)
    assert "readable by group or others" in (healthauth.load_key(path)[1] or "")


def test_hil_keys_health_writes_a_fresh_private_key(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from hil.cli.keys import keys

    first = CliRunner().invoke(keys, ["health", "--dir", str(tmp_path / "k")])
    path = tmp_path / "k" / healthauth.KEY_FILE
    assert first.exit_code == 0 and f"wrote {path} (mode 0600)" in first.output
    old = healthauth.load_key(path)[0]
    assert CliRunner().invoke(keys, ["health", "--dir", str(tmp_path / "k")]).exit_code == 0
    assert healthauth.load_key(path)[0] != old and stat.S_IMODE(path.stat().st_mode) == 0o600


def test_the_watch_believes_only_authentic_documents() -> None:
    """A forged final document, tick count or pid changes nothing the supervisor knows."""
    signer = HealthSigner(KEY, "r1")
    w = LivenessWatch(HealthVerifier(KEY, "r1"))
    w.take_health(HEALTH_KEY, DOC, signer.tag(DOC))
    forged = json.dumps({"node": "plant-1", "kind": "plant", "pid": 99, "ticks": 10**6,
                         "final": True}).encode()
    w.take_health(HEALTH_KEY, forged)  # unsigned
    w.take_health(HEALTH_KEY, forged, signer.tag(DOC))  # another document's tag
    w.take_health(HEALTH_KEY, forged, secrets.token_bytes(32))
    assert w.health["plant-1"] == json.loads(DOC)
    assert w.forged() == {"plant-1": 3} and not w.foreign
    assert LivenessWatch().forged() == {}  # no key: nothing is called forged


def test_hil_nodes_finds_the_runs_key_on_this_host(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(healthauth.KEY_ENV, raising=False)
    assert health_verifier("r1", tmp_path) is None  # no key here: unverified
    healthauth.make_key(tmp_path)
    v = health_verifier("r1", tmp_path)
    assert v is not None
    key = healthauth.load_key(tmp_path / healthauth.KEY_FILE)[0]
    assert v.check(DOC, HealthSigner(key, "r1").tag(DOC)) == "ok"


def test_the_recorder_sets_forged_documents_apart_and_the_report_counts_them(
        sc, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hil.nodes import node_class
    from hil.recording.reader import read_recording
    from hil.report.jitter import health_auth, read_health

    path = healthauth.make_key(tmp_path)
    monkeypatch.setenv(healthauth.KEY_ENV, str(path))
    signer = HealthSigner(healthauth.load_key(path)[0], "r")
    out = tmp_path / "r.mcap"
    rec = node_class("recorder")(NodeArgs("recorder", SCENARIO, "r", None, out=str(out)), sc)
    key = "hil/r/node/plant-1/health"
    good = json.dumps({"node": "plant-1", "seq": 0, "t_send_ns": time.time_ns()}).encode()
    rec._write(key, good, 5, signer.tag(good))
    rec._write(key, DOC, 6)  # unsigned
    rec._write(key, DOC, 7, signer.tag(good))  # tag of another document
    rec.finish()
    got = read_recording(out)
    assert [j.data for j in got.json["node/plant-1/health"]] == [good]
    assert [j.data for j in got.json["node/plant-1/health_unauthenticated"]] == [DOC, DOC]
    assert health_auth(got) == {"verified": True, "unauthenticated": {"plant-1": 2}}
    assert [r.log_time for r in read_health(got)[0]] == [5]
    assert json.loads(got.metadata["health"]["plant-1"]) == json.loads(good)
