"""A secure run (``hil run --secure``): every process logs in with its own user and the
router enforces the run's ACL. The run completes with every valid message recorded, while
measurements put by anyone but the gateways never reach a controller: not a foreign client
holding the attacker's credentials (exact key, wildcard keys), not the attacker node's own
sensor forging, and a client without valid credentials cannot even connect. (Without
--secure the same forgeries arrive and are counted as rejected: tests/e2e/test_security.py.)
"""

from __future__ import annotations

import json
import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from hil.net import keyexpr as kx
from hil.net.acl import RunSecrets
from hil.net.session import Security, make_config
from hil.recording.reader import read_recording
from tests.e2e.conftest import SCENARIO, LiveRun, alive, hil, meas_sent, output_of

pytestmark = pytest.mark.net

#: The test acts during the run: four ``hil attack`` subprocesses (2-3 s each on a loaded
#: 2-core machine: interpreter, imports, a query) and three Zenoh sessions, about 15 s;
#: with 6 s a clean-clone CI run found the attacker already gone at the third command.
DURATION = 20.0
#: keys the foreign client puts "measurements" on, and how many times each
FOREIGN_KEYS = ("agent/1/meas", "agent/*/meas", "agent/**", "**")
FOREIGN_PUTS = 20


def _open(endpoint: str, security: Security | None) -> zenoh.Session:
    return zenoh.open(make_config("client", connect=[endpoint], security=security))


def _forge_as_attacker(endpoint: str, run_id: str, login: Security) -> None:
    """Put garbage (a controller would count it malformed) on measurement keys."""
    session = _open(endpoint, login)
    try:
        time.sleep(0.3)
        for k in range(FOREIGN_PUTS):
            for key in FOREIGN_KEYS:
                session.put(f"{kx.ROOT}/{run_id}/{key}", b"HL-forged-" + bytes([k]))
            time.sleep(0.01)
    finally:
        session.close()


def _refused(endpoint: str, security: Security | None) -> bool:
    try:
        _open(endpoint, security).close()
    except zenoh.ZError:
        return True
    return False


def test_secure_mode_needs_clients() -> None:
    r = hil("run", SCENARIO, "-o", "/nonexistent/never", "--secure", "--mode", "peer",
            env=dict(os.environ))
    assert r.returncode == 2
    assert "--secure and --tls need every message to cross the router" in r.stderr
    assert "Traceback" not in r.stderr


def test_only_gateways_reach_the_controllers(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"sec{secrets.token_hex(2)}", DURATION, "--secure", "--no-attack",
                    "--no-defense")
    run.wait_attacker_started()
    store = RunSecrets(Path(run.env["HIL_RUNTIME_DIR"]) / "runs" / f"{run.run_id}.secrets")
    assert store.dir.stat().st_mode & 0o777 == 0o700
    assert {p.stat().st_mode & 0o777 for p in store.dir.iterdir()} == {0o600}
    endpoint = run.endpoint()
    assert endpoint is not None
    # hil nodes and hil echo: the observer's rights, on this host and from "another host"
    r = run.cli("nodes", "--json", "--wait", "1.5")
    assert r.returncode == 0, r.stderr
    live = {n["node"] for n in json.loads(r.stdout) if n["alive"]}
    assert {"recorder", "attacker", "controller-1", "gateway-5"} <= live, live
    obs = run.out.parent / "observer.cred"
    obs.write_text(store.user_file("observer").read_text())
    r = run.cli("echo", "agent/1/y", "-n", "3", "--json", "--credentials", str(obs),
                "--connect", endpoint, "--timeout", "20")
    assert r.returncode == 0, r.stderr
    assert [json.loads(line)["agent"] for line in r.stdout.splitlines()] == [1, 1, 1]
    attacker = store.security("attacker")
    assert attacker is not None and attacker.user == "attacker"

    _forge_as_attacker(endpoint, run.run_id, attacker)
    r = run.attack("forge", "--agent", "2", "--mode", "replay", "--duration", "1",
                   "--rate", "20")
    assert r.returncode == 0 and "replay on agent 2" in r.stdout, r.stderr
    assert _refused(endpoint, None)  # no credentials
    # hil attack from "another host": its credentials given, not found in the run's secrets
    cli = run.out.parent / "cli.cred"
    cli.write_text(store.user_file("cli").read_text())
    r = run.attack("list", "--credentials", str(cli), "--connect", endpoint)
    assert r.returncode == 0 and "attacks at t" in r.stdout, r.stderr
    cli.write_text("cli:guessed\n")
    r = run.attack("list", "--credentials", str(cli), "--connect", endpoint, timeout=60)
    assert r.returncode != 0 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, \
        r.stderr
    assert _refused(endpoint, Security(user="gateway-1", password="guessed"))

    run.snapshot_pids()
    assert run.wait(120) == 0, output_of(run.out.parent, run.run_id)
    assert [p for p in run.pids if alive(p)] == []
    assert not store.dir.exists()  # the run's passwords are gone with it
    assert "nodes are Zenoh clients of the router" in output_of(run.out.parent, run.run_id)

    summary = json.loads((run.out / "summary.json").read_text())
    nodes = summary["nodes"]
    jobs = nodes["attacker"]["forge_jobs"]
    assert [j["agent"] for j in jobs] == [2] and jobs[0]["sent"] >= 15, jobs
    for i in range(1, 6):
        ctl, gw = nodes[f"controller-{i}"], nodes[f"gateway-{i}"]
        assert ctl["rejected"] == {}, (i, ctl["rejected"])  # nothing forged arrived
        assert ctl["accepted"] == meas_sent(gw) > 0, i  # every valid measurement did
    forged = nodes["attacker"]["sent"].get("meas", 0)
    assert forged == jobs[0]["sent"]  # put by the attacker node, dropped by the router
    for key, link in summary["links"].items():  # every valid message recorded, no gap
        valid = link["sent"] - (forged if key == "meas" else 0)
        assert link["count"] == valid > 0 and link["lost"] == 0, (key, link)
    rec = read_recording(run.out / "run.mcap")
    for i in range(1, 6):
        assert len(rec.series[f"truth/{i}/x"].seq) > 0 and f"truth/{i}/ua" in rec.series
    assert not [t for t in rec.series if "*" in t]  # no wildcard put reached the recorder
