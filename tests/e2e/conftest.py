"""Helpers for end-to-end tests: real ``hil run`` processes on loopback, cleaned up always."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hil.runtime.procs import descendants, node_of

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = str(ROOT / "scenarios" / "paper_case_a.toml")
#: The tick of the e2e runs. 1 kHz does not hold on the 2-core development machine with
#: the full recording (17 processes, ~35 messages a tick); the tests must pass on a shared,
#: loaded machine, so they run at 250 Hz, where the simulator detects the test's attack on
#: agent 4 within 50-72 ms and raises no other alarm. Runs use --no-defense: below 1 kHz
#: case A's defense mode (estimator stepped every tick instead of every t_d = 1 ms)
#: diverges, in the simulator as well.
TICK_HZ = 100.0


def hil(*args: str, env: dict[str, str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil.cli.main", *args], capture_output=True,
                          text=True, env=env, timeout=timeout, cwd=ROOT)


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_for(pred: Callable[[], object], timeout: float, what: str, step: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


@dataclass
class LiveRun:
    """A ``hil run`` started by a test; ``stop()`` always leaves nothing behind."""

    proc: subprocess.Popen
    run_id: str
    out: Path
    env: dict[str, str]
    pids: set[int] = field(default_factory=set)

    def attack(self, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
        return hil("attack", *args, "--run", self.run_id, env=self.env, timeout=timeout)

    def cli(self, verb: str, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
        """``hil VERB ARGS --run <this run>`` (nodes, echo, hz, ...)."""
        return hil(verb, *args, "--run", self.run_id, env=self.env, timeout=timeout)

    def endpoint(self) -> str | None:
        """The run's endpoint from its run file (None until the supervisor wrote it)."""
        rt = Path(self.env["HIL_RUNTIME_DIR"]) / "runs" / f"{self.run_id}.json"
        try:
            return json.loads(rt.read_text())["endpoint"]
        except (OSError, ValueError, KeyError):
            return None

    def wait_attacker_started(self) -> None:
        """Wait until the attacker answers ``hil attack list`` after t0 (the run started),
        then note the run's processes."""
        def started() -> bool:
            r = self.attack("list", "--json", timeout=30)
            return r.returncode == 0 and json.loads(r.stdout).get("started", False)
        wait_for(lambda: self.proc.poll() is not None or started(), 120, "the run to start")
        assert self.proc.poll() is None, output_of(self.out.parent, self.run_id)
        self.snapshot_pids()

    def snapshot_pids(self) -> None:
        self.pids |= descendants(self.proc.pid)

    def wait(self, timeout: float = 120.0) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        for pid in self.pids:  # belt and braces: a failing test must not leak processes
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture
def start_run(tmp_path: Path) -> Iterator[Callable[..., LiveRun]]:
    """Start ``hil run`` in its own process group with private keys and run files."""
    runs: list[LiveRun] = []
    keys = tmp_path / "keys"
    env = {**os.environ, "HIL_RUNTIME_DIR": str(tmp_path / "rt"), "PYTHONUNBUFFERED": "1"}
    subprocess.run([sys.executable, "-m", "hil.cli.main", "keys", "gen", "--agents", "5",
                    "--dir", str(keys)], check=True, capture_output=True, env=env)

    def start(run_id: str, duration: float, *extra: str, scenario: str = SCENARIO) -> LiveRun:
        out = tmp_path / run_id
        log = open(tmp_path / f"{run_id}.out", "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli.main", "run", scenario, "-o", str(out),
             "--duration", str(duration), "--tick-hz", str(TICK_HZ), "--run-id", run_id,
             "--keys", str(keys), *extra],
            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT, start_new_session=True)
        r = LiveRun(proc, run_id, out, env)
        runs.append(r)
        return r

    start.keys = keys  # type: ignore[attr-defined]
    start.tmp = tmp_path  # type: ignore[attr-defined]
    yield start
    for r in runs:
        r.stop()


def output_of(tmp: Path, run_id: str) -> str:
    return (tmp / f"{run_id}.out").read_text(errors="replace")


def node_pids(run: LiveRun) -> dict[str, int]:
    """name -> pid of the run's node processes (from their command lines)."""
    return {name: pid for pid in run.pids if (name := node_of(pid)) is not None}


def started(run: LiveRun) -> None:
    wait_for(lambda: "t = " in output_of(run.out.parent, run.run_id) or run.proc.poll()
             is not None, 120, "the run to start")
    assert run.proc.poll() is None, output_of(run.out.parent, run.run_id)
    run.snapshot_pids()


def meas_sent(gateway: dict) -> int:
    """Measurements a gateway's health says it sent: its events and its heartbeats."""
    return int(gateway["events"]) + int(gateway.get("heartbeats", 0))
