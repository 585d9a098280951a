"""``hil nodes``, ``hil echo`` and ``hil hz`` against a live ``hil run`` (read only)."""

from __future__ import annotations

import json
import secrets
from collections.abc import Callable

import pytest

from hil.net.codec import STATUS_FIELDS
from tests.e2e.conftest import TICK_HZ, LiveRun, output_of, wait_for

NODES = {"attacker", "recorder", *(f"{k}-{i}" for k in ("plant", "gateway", "controller")
                                   for i in range(1, 6))}


def _nodes(run: LiveRun) -> list[dict]:
    r = run.cli("nodes", "--json", timeout=60)
    return json.loads(r.stdout) if r.returncode == 0 else []


@pytest.mark.net
def test_nodes_echo_and_hz_of_a_live_run(start_run: Callable[..., LiveRun]) -> None:
    # long enough for every query below (each a fresh interpreter, 2-3 s to start beside
    # the run's real-time threads on 2 cores); the test stops the run when it is done
    run = start_run(f"ins{secrets.token_hex(3)}", 90.0, "--no-attack")
    try:
        # every node is listed alive, with its pid and scenario time once it has started
        started = wait_for(lambda: (lambda ns: ns if {n["node"] for n in ns if n["alive"]
                                                      and n["t"] is not None} >= NODES
                                    else None)(_nodes(run)) or run.proc.poll() is not None,
                           90, "every node live and started")
        assert run.proc.poll() is None, output_of(start_run.tmp, run.run_id)
        assert all(isinstance(n["pid"], int) for n in started if n["node"] in NODES)
        assert {n["kind"] for n in started} >= {"plant", "gateway", "controller", "attacker"}

        # echo: measurements decoded, their tags verified with the run's keys
        r = run.cli("echo", "agent/2/meas", "-n", "3", "--json", "--timeout", "20",
                    "--keys", str(start_run.keys))
        assert r.returncode == 0, r.stderr
        meas = [json.loads(x) for x in r.stdout.splitlines()]
        assert len(meas) == 3 and {m["kind"] for m in meas} == {"MEAS"}
        assert {m["agent"] for m in meas} == {2} and {m["tag"] for m in meas} == {"ok"}
        assert [m["seq"] for m in meas] == sorted(m["seq"] for m in meas)
        # ... without the keys they are shown, never claimed authentic
        r = run.cli("echo", "agent/2/meas", "-n", "1", "--json", "--timeout", "20",
                    "--keys", str(start_run.tmp / "nowhere"))
        assert r.returncode == 0 and json.loads(r.stdout)["tag"] == "no key", r.stderr
        # a packed key (status) comes out one message per line, fields by name
        r = run.cli("echo", "agent/1/status", "-n", "4", "--json", "--timeout", "20")
        status = [json.loads(x) for x in r.stdout.splitlines()]
        assert len(status) == 4 and set(status[0]["fields"]) == set(STATUS_FIELDS)
        assert [s["seq"] for s in status] == list(range(status[0]["seq"], status[0]["seq"] + 4))

        # hz: a plant's y at the tick rate, no sequence gap
        r = run.cli("hz", "agent/1/y", "--window", "2", "--json")
        assert r.returncode == 0, r.stderr
        rate = json.loads(r.stdout)
        assert rate["seq_gaps"] == 0 and rate["malformed"] == 0
        # paced at TICK_HZ: 2 s of ticks, give or take the worst lateness of a loaded 2-core
        # machine (0.25 s measured: 12.5% of the window), doubled
        assert 0.75 * TICK_HZ <= rate["rate_hz"] <= 1.25 * TICK_HZ, rate
        r = run.cli("hz", "agent/9/nothing", "--window", "0.5")
        assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    finally:
        run.stop()
