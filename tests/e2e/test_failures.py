"""The supervisor's failure paths, with real processes: a node dies, the user stops the run,
bad input. Nothing may be left running in any case."""

from __future__ import annotations

import json
import os
import secrets
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.e2e.conftest import (
    SCENARIO,
    LiveRun,
    alive,
    hil,
    node_pids,
    output_of,
    started,
)

pytestmark = pytest.mark.net


def test_a_dying_node_is_named_and_everything_stops(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"die{secrets.token_hex(2)}", 30.0, "--no-attack")
    started(run)
    victim = node_pids(run)["controller-3"]
    os.kill(victim, signal.SIGKILL)
    assert run.wait(60) == 1
    out = output_of(start_run.tmp, run.run_id)
    assert "node controller-3" in out and "exited with status -9" in out, out
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []


def test_sigterm_stops_the_run_cleanly(start_run: Callable[..., LiveRun]) -> None:
    run = start_run(f"term{secrets.token_hex(2)}", 30.0, "--no-attack")
    started(run)
    run.proc.send_signal(signal.SIGTERM)
    assert run.wait(60) == 130
    out = output_of(start_run.tmp, run.run_id)
    assert "interrupted" in out
    time.sleep(0.5)
    assert [p for p in run.pids if alive(p)] == []
    # what was recorded up to the stop is summarised
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["mode"] == "hil"


def test_bad_input_is_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "HIL_RUNTIME_DIR": str(tmp_path / "rt")}
    r = hil("run", SCENARIO, "-o", str(tmp_path / "o"), "--keys", str(tmp_path / "nokeys"),
            env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "key file missing" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ntick_hz = -1\n')
    r = hil("run", str(bad), "-o", str(tmp_path / "o"), env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "bad.toml" in r.stderr
    r = hil("run", SCENARIO, "-o", str(tmp_path / "o"), "--only", "plants,routers", env=env)
    assert r.returncode == 2 and "unknown node kind 'routers'" in r.stderr
    r = hil("attack", "list", env=env)
    assert r.returncode == 2 and "no live run found" in r.stderr
    r = hil("node", "gateway", "--scenario", SCENARIO, "--run-id", "x", "--agent", "1",
            "--connect", "tcp/127.0.0.1:9", "--keys", str(tmp_path / "nokeys"), env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "key file missing" in r.stderr
    r = hil("node", "plant", "--scenario", SCENARIO, "--run-id", "x", "--agent", "7",
            "--connect", "tcp/127.0.0.1:9", env=env)
    assert r.returncode == 2 and "not an agent of paper_case_a" in r.stderr
