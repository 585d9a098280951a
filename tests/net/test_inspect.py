"""The pure parts of ``hil nodes``/``echo``/``hz`` (the live test: tests/e2e/test_inspect.py)."""

from __future__ import annotations

import numpy as np

from hil.net.auth import Signer
from hil.net.codec import STATUS_FIELDS, Kind, encode, pack, slip_flags
from hil.runtime.inspect import RateMeter, describe, full_key, line, merge_nodes, verifier_from

KEY = bytes(range(32))


def test_keys_of_a_run() -> None:
    assert full_key("r1", "agent/1/y") == "hil/r1/agent/1/y"
    assert full_key("r1", "/agent/*/y/") == "hil/r1/agent/*/y"
    assert full_key("r1", "hil/r1/truth/2/x") == "hil/r1/truth/2/x"


def test_nodes_merge_liveliness_and_health() -> None:
    out = merge_nodes(["plant-1", "gateway-1"],
                      {"plant-1": {"kind": "plant", "agent": 1, "pid": 42, "t": 3.2},
                       "controller-1": {"kind": "controller", "pid": 7}})
    assert [(n.name, n.alive, n.kind, n.pid) for n in out] == [
        ("controller-1", False, "controller", 7), ("gateway-1", True, "gateway", None),
        ("plant-1", True, "plant", 42)]


def test_describe_names_fields_splits_packs_and_verifies_tags() -> None:
    good = Signer(KEY, "r", 2).sign(5, 10, 0.05, [1.5])
    forged = Signer(bytes(32), "r", 2).sign(6, 11, 0.06, [9.0])
    verify = verifier_from(lambda a: KEY if a == 2 else None, "r")
    (d,) = describe("hil/r/agent/2/meas", good, verify)
    assert (d["kind"], d["agent"], d["seq"], d["values"], d["tag"]) == ("MEAS", 2, 5, [1.5], "ok")
    assert describe("k", forged, verify)[0]["tag"] == "tag"
    assert describe("k", good)[0]["tag"] == "unverified"
    assert describe("k", Signer(KEY, "r", 3).sign(0, 0, 0.0, [1.0]), verify)[0]["tag"] == "no key"
    status = [encode(Kind.STATUS, 1, s, 0, 0.01 * s, np.arange(len(STATUS_FIELDS) + 1.0))
              for s in range(3)]
    ds = describe("k", pack(status))
    assert [x["seq"] for x in ds] == [0, 1, 2] and ds[0]["fields"]["alarm"] == 1.0
    assert ds[0]["uahat"] == [float(len(STATUS_FIELDS))] and "alarm=1" in line(ds[0])
    (y,) = describe("k", encode(Kind.Y, 1, 3, 0, 0.03, [2.0], slip_flags(2)))
    assert y["slip_lag"] == 2 and "slip_lag=2" in line(y)
    (bad,) = describe("k", b"junk")
    assert "error" in bad and "not a message" in line(bad)


def test_rate_meter_reports_rate_jitter_and_gaps() -> None:
    m = RateMeter()
    for k, s in enumerate((0, 1, 2, 4, 5)):  # seq 3 lost
        m.add(encode(Kind.Y, 1, s, 0, 0.0, [0.0]), k * 10_000_000)
    m.add(b"junk", 0)
    out = m.summary(0.05)
    assert out["messages"] == 5 and out["rate_hz"] == 100.0 and out["seq_gaps"] == 1
    assert out["period_ms"] == 10.0 and out["jitter_ms"] == 0.0 and out["malformed"] == 1


def test_nodes_prints_a_table(monkeypatch) -> None:
    from click.testing import CliRunner

    from hil.cli import inspect as cli
    from hil.runtime import inspect as rt
    from hil.runtime.inspect import NodeInfo

    class _S:
        def close(self) -> None:
            pass

    monkeypatch.setattr(cli, "_session", lambda run_id, connect: ("r1", _S()))
    monkeypatch.setattr(rt, "list_nodes", lambda s, rid, wait, verifier: [
        NodeInfo("plant-1", True, "plant", 1, 42, 3.25, 0.5), NodeInfo("gateway-1", False)])
    res = CliRunner().invoke(cli.nodes, [])
    assert res.exit_code == 0, res.output
    assert "plant-1" in res.output and "42" in res.output and "NO" in res.output
