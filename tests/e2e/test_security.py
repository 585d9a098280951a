"""Security of a live run: the attacker's sensor-forging mode is refused by the controllers,
reason by reason, and never touches a valid measurement."""

from __future__ import annotations

import json
import secrets
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.e2e.conftest import LiveRun, alive, meas_sent, output_of

pytestmark = pytest.mark.net

#: agent -> (forge mode, the controller's rejection reason)
FORGED = {1: ("forge", "tag"), 2: ("tamper", "tag"), 3: ("replay", "replay"),
          4: ("misroute", "agent")}
#: the run's length: the commands' start (up to ~6 s for five interpreters at once on a
#: loaded 2-core machine), their 1 s jobs, and the stop
RUN_S = 12.0


def test_forged_sensor_messages_are_refused_by_reason(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"forge{secrets.token_hex(2)}", RUN_S, "--no-attack", "--no-defense")
    run.wait_attacker_started()
    # the commands go at once: each is a fresh interpreter, which the run's real-time
    # threads leave 2-3 s of a loaded 2-core machine to start (sequential, five of them
    # outlasted the run); the run lasts long enough for one such start and the 1 s jobs
    stale = ("forge", "--agent", "1", "--mode", "stale")
    jobs = [("forge", "--agent", str(agent), "--mode", mode, "--duration", "1", "--rate",
             "20") for agent, (mode, _) in FORGED.items()]
    with ThreadPoolExecutor(len(jobs) + 1) as pool:
        results = list(pool.map(lambda a: run.attack(*a), [stale, *jobs]))
    r = results[0]
    assert r.returncode == 2 and "is not one of" in r.stderr, r.stderr
    for (agent, (mode, _)), r in zip(FORGED.items(), results[1:], strict=True):
        assert r.returncode == 0 and f"{mode} on agent {agent}" in r.stdout, r.stderr
    run.snapshot_pids()
    assert run.wait(120) == 0, output_of(run.out.parent, run.run_id)
    assert [p for p in run.pids if alive(p)] == []
    nodes = json.loads((run.out / "summary.json").read_text())["nodes"]
    jobs = {j["agent"]: j for j in nodes["attacker"]["forge_jobs"]}
    for agent, (_, reason) in FORGED.items():
        ctl, gw = nodes[f"controller-{agent}"], nodes[f"gateway-{agent}"]
        sent = jobs[agent]["sent"]
        assert not jobs[agent]["active"], jobs[agent]  # finished before the run's end
        assert sent >= 15, jobs[agent]  # 20/s for 1 s (fewer only if nothing was captured)
        assert ctl["rejected"] == {reason: sent}, (agent, ctl["rejected"], jobs[agent])
        assert ctl["accepted"] == meas_sent(gw)  # every valid measurement accepted
    assert nodes["controller-5"]["rejected"] == {}
