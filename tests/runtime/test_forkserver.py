"""The fork server: a node forked from it is the supervisor's own child, in its own
session, named in ps, with its own log and exit status; without a server, a node starts
afresh and its log says why."""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.runtime.forkserver import CHILD_ENV, ForkServer, become_subreaper, title
from hil.runtime.procs import Child, node_of, pid_alive
from hil.scenario.shipped import find
from hil.scenario.tick import load_for_run, preload

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the fork server adopts nodes with a Linux prctl")

CASE_A = str(find("paper_case_a"))


@pytest.fixture
def server(tmp_path: Path) -> Iterator[ForkServer]:
    assert become_subreaper()
    # A small environment, as in CI: a forked node's title can only reuse the server's
    # argv and environment area, so a long title is cut there.
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **CHILD_ENV}
    fs = ForkServer(CASE_A, 100.0, env, tmp_path / "logs" / "forkserver.log")
    try:
        yield fs
    finally:
        fs.close()
        assert not pid_alive(fs.proc.pid)


def _plant(tmp_path: Path, forker: ForkServer | None) -> Child:
    # A node with no router to reach: it waits for a start message that never comes.
    argv = [sys.executable, "-m", "hil.cli.node", "plant", "--scenario", CASE_A, "--run-id",
            "forktest", "--agent", "1", "--connect", "tcp/127.0.0.1:9", "--tick-hz", "100.0"]
    return Child("plant-1", argv, tmp_path / "logs" / "plant-1.log", forker=forker)


def _catches_sigterm(pid: int, timeout_s: float = 20.0) -> None:
    """Wait until the node has installed its SIGTERM handler (a clean stop from then on)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with open(f"/proc/{pid}/status") as f:
            caught = next(int(ln.split()[1], 16) for ln in f if ln.startswith("SigCgt:"))
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.02)
    raise AssertionError(f"pid {pid} did not handle SIGTERM within {timeout_s} s")


def _stop(child: Child) -> int:
    assert child.pid is not None
    _catches_sigterm(child.pid)
    child.signal(signal.SIGTERM)
    assert child.proc is not None
    try:
        return child.proc.wait(timeout=10.0)
    finally:
        if child.poll() is None:
            child.signal(signal.SIGKILL)
            child.proc.wait(timeout=5.0)


def _wait_for(text: str, path: Path, timeout_s: float = 20.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = path.read_text(errors="replace") if path.exists() else ""
        if text in got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {path} after {timeout_s} s: {got!r}")


def test_a_forked_node_is_our_child_in_its_own_session_named_in_ps(
        tmp_path: Path, server: ForkServer) -> None:
    server.wait_ready()
    child = _plant(tmp_path, server)
    child.start()
    pid = child.pid
    assert pid is not None and child.poll() is None
    _wait_for("health documents unsigned", child.log_path)  # the node itself is running
    with open(f"/proc/{pid}/stat") as f:
        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
    assert ppid == os.getpid()  # adopted: the middle process is gone
    assert os.getsid(pid) == pid  # its own session: Ctrl-C reaches only the supervisor
    assert node_of(pid) == "plant-1"
    assert _stop(child) == 0  # SIGTERM: a clean stop, its status ours to read
    assert not pid_alive(pid)


def test_a_restarted_node_is_forked_again_and_its_log_continues(
        tmp_path: Path, server: ForkServer) -> None:
    child = _plant(tmp_path, server)
    child.start()
    first = child.pid
    _wait_for("health documents unsigned", child.log_path)
    child.restart()  # kills the running one first, as for a frozen node
    assert child.pid != first and child.previous_pids == [first]
    assert not pid_alive(first or 0)
    assert "not forked" not in _wait_for("--- restart 1", child.log_path)
    assert _stop(child) == 0


def test_without_a_live_server_a_node_starts_afresh_and_says_why(
        tmp_path: Path, server: ForkServer) -> None:
    server.close()
    child = _plant(tmp_path, server)
    child.start()
    try:
        log = _wait_for("health documents unsigned", child.log_path, 60.0)
        assert "--- not forked (it is gone): a fresh interpreter ---" in log
        assert child.forker is None
    finally:
        _stop(child)


def test_a_preloaded_scenario_is_shared_until_its_file_changes(tmp_path: Path) -> None:
    path = tmp_path / "case.toml"
    shutil.copy(CASE_A, path)
    sc = preload(str(path), 200.0)
    assert load_for_run(str(path), 200.0) is sc
    assert load_for_run(str(path)) is not sc  # another tick is another scenario
    path.write_text(path.read_text().replace("seed =", "# edited\nseed =", 1))
    assert load_for_run(str(path), 200.0) is not sc


def test_a_forked_nodes_title_names_it_before_anything_else() -> None:
    """The title reuses the server's own argv area, which can be short (in CI's venv a
    full command line was cut after ``--r``): what names the node comes first, the long
    options (the scenario's path, the endpoints) not at all."""
    argv = ["controller", "--scenario", "/a/long/path/to/the/scenario.toml", "--run-id",
            "r1", "--agent", "3", "--connect", "tcp/127.0.0.1:7447", "--tick-hz", "100.0"]
    words = title(argv).split()
    assert words[1:7] == ["-m", "hil.cli.node", "controller", "--agent", "3", "--run-id"]
    assert "--scenario" not in words and "--connect" not in words
