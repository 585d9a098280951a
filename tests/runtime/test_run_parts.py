"""The supervisor's parts, each without processes or a bus: the liveness watch, the
restart policy's decisions, the run's key files, the recorder's drain."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rich.console import Console

from hil.errors import UserError
from hil.net import keys as keyfiles
from hil.runtime.credentials import RunCredentials
from hil.runtime.drain import drain_recorder
from hil.runtime.failure import RunFailedError
from hil.runtime.liveness import LivenessWatch, health_doc
from hil.runtime.restarts import RESTART_MIN_LEFT_S, RestartPolicy, may_restart
from hil.scenario.schema import NetworkCfg

KEY = "hil/r1/node/plant-1/health"


def _doc(node: str = "plant-1", **more: object) -> bytes:
    return json.dumps({"node": node, **more}).encode()


def test_health_is_taken_only_from_the_node_it_names() -> None:
    assert health_doc(KEY, _doc(ticks=3)) == {"node": "plant-1", "ticks": 3}
    assert health_doc(KEY, _doc("plant-2")) is None  # another node's document
    assert health_doc(KEY, b"\xff not json") is None
    assert health_doc(KEY, b"[" * 100_000 + b"]" * 100_000) is None  # too deep
    assert health_doc(KEY, b"[1, 2]") is None
    assert health_doc("hil/r1/node/health", _doc()) is None  # no node in the key


def test_a_restarted_node_is_forgotten_and_its_old_process_ignored() -> None:
    w = LivenessWatch()
    w.take_health(KEY, _doc(pid=11, ticks=5))
    w.take_health("hil/r1/node/plant-1/alive", b"x")  # not a health key: foreign
    w.live.add("plant-1")
    w.forget("plant-1", 11)
    assert w.previous_health == {"plant-1": [{"node": "plant-1", "pid": 11, "ticks": 5}]}
    assert "plant-1" not in w.live and "plant-1" not in w.health
    w.take_health(KEY, _doc(pid=11, ticks=6))  # the dead process's last words
    assert "plant-1" not in w.health
    w.take_health(KEY, _doc(pid=12, ticks=1))
    assert w.health["plant-1"]["pid"] == 12 and w.foreign["health"] == 1


def test_restart_decisions_follow_the_scenarios_policy() -> None:
    net = NetworkCfg(restart=["plant", "attacker"], max_restarts=2)
    assert may_restart(net, "plant-3", 0, now=0.0, t_end=10.0)
    assert may_restart(net, "attacker", 1, now=0.0, t_end=10.0)
    assert not may_restart(net, "plant-3", 2, now=0.0, t_end=10.0)  # none left
    assert not may_restart(net, "controller-1", 0, now=0.0, t_end=10.0)  # kind not listed
    assert not may_restart(net, "plant-3", 0, now=10.0 - RESTART_MIN_LEFT_S, t_end=10.0)


class _Dead:
    """A child process that has exited with ``code``."""

    name, pid, restarts, started_at = "controller-2", 42, 0, 0.0

    def __init__(self, code: int) -> None:
        self.code = code

    def poll(self) -> int:
        return self.code

    def running(self) -> bool:
        return False

    def tail(self) -> str:
        return "Traceback: boom"

    def signal(self, _sig: int) -> None:
        raise AssertionError("an exited process is not signalled")


def test_a_dead_node_without_a_policy_fails_the_run_with_its_log_tail() -> None:
    policy = RestartPolicy(NetworkCfg(), 5.0, LivenessWatch(), print)
    with pytest.raises(RunFailedError, match=r"controller-2 \(pid 42\) exited with status 1 "
                                             r"before the start:\nTraceback: boom"):
        policy.check_children([_Dead(1)], None)  # type: ignore[list-item]


def test_the_drain_reports_a_recorder_that_failed() -> None:
    with pytest.raises(RunFailedError, match="recorder exited with status 3"):
        drain_recorder(_Dead(3), lambda: None)  # type: ignore[arg-type]
    drain_recorder(_Dead(0), lambda: None)  # type: ignore[arg-type]


def test_run_keys_are_the_given_ones_else_a_full_keys_dir_else_fresh(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    quiet = Console(file=open("/dev/null", "w"))  # noqa: SIM115 - closed with the process
    both = ("gateway", "controller", "plant")
    assert RunCredentials("r", 3, ("plant",), quiet).key_dir(None) is None  # no key user
    fresh = RunCredentials("r", 3, both, quiet)
    made = fresh.key_dir(None)  # no keys/ here: fresh ones, removed by close
    assert made is not None and len(list(Path(made).glob("*.key"))) == 3
    fresh.close()
    assert not Path(made).exists()
    keyfiles.generate(tmp_path / "keys", 3)
    assert RunCredentials("r", 3, both, quiet).key_dir(None) == str(keyfiles.DEFAULT_DIR)
    with pytest.raises(UserError, match="different hosts"):
        RunCredentials("r", 4, ("gateway",), quiet).key_dir(None)  # keys/ lacks agent 4
    (tmp_path / "keys" / "agent-2.key").write_text("not hex")
    with pytest.raises(UserError, match="agent-2"):
        RunCredentials("r", 3, both, quiet).key_dir("keys")


def test_start_up_counts_from_the_launch_not_from_the_pid() -> None:
    """A shell runs the last command of ``bash -c "a && b"`` in its own process: the
    launch is when hil was first imported, not when the pid was made."""
    import subprocess
    import sys

    probe = ("import time; import hil; print((time.time_ns() - hil.IMPORTED_NS) / 1e9)")
    out = subprocess.run(["bash", "-c", f"sleep 1.5 && {sys.executable} -c '{probe}'"],
                         capture_output=True, text=True, check=True, timeout=60).stdout
    assert 0.0 <= float(out) < 1.0  # the shell's second before it is not counted
