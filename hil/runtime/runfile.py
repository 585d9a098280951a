"""Run files: how ``hil attack`` finds a live run without being told its id or endpoint.

While a run is live, its supervisor keeps ``<runtime dir>/runs/<run-id>.json`` with
``{"run_id", "endpoint", "pid", "scenario", "started"}``; the runtime dir is
``$HIL_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/hil``, else ``/tmp/hil-<uid>`` (mode 0700).
A file whose supervisor pid is gone is stale and ignored (and removed when seen).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from hil.runtime.procs import pid_alive


@dataclass(frozen=True)
class RunFile:
    run_id: str
    endpoint: str
    pid: int
    scenario: str
    started: float


def runtime_dir() -> Path:
    env = os.environ.get("HIL_RUNTIME_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    return Path(xdg) / "hil" if xdg else Path(f"/tmp/hil-{os.getuid()}")


def _runs() -> Path:
    return runtime_dir() / "runs"


def secrets_dir(run_id: str) -> Path:
    """Where a secure or TLS run keeps its credentials and CA while it is live (the
    supervisor makes and removes it; ``hil attack`` reads its ``cli`` user from it)."""
    return _runs() / f"{run_id}.secrets"


def attack_journal(run_id: str, t0_ns: int) -> Path:
    """The attacker's journal of the commands it accepted in the run that started at t0:
    a restarted attacker replays it, so attacks started with ``hil attack`` survive a
    crash of the actuator hop (hil.nodes.attacker)."""
    return _runs() / f"{run_id}-{t0_ns}.attacks.jsonl"


def plant_checkpoint(run_id: str, t0_ns: int, agent: int) -> Path:
    """Plant ``agent``'s last checkpoint in the run that started at t0 (hil.nodes.plant):
    a restarted plant carries its state on from it instead of starting over."""
    return _runs() / f"{run_id}-{t0_ns}.plant-{agent}.json"


def remove_run_state(run_id: str) -> None:
    """Every attack journal and plant checkpoint of ``run_id`` (the run is over)."""
    d = _runs()
    if d.is_dir():
        for pattern in (f"{run_id}-*.attacks.jsonl", f"{run_id}-*.plant-*.json"):
            for p in d.glob(pattern):
                p.unlink(missing_ok=True)


def write(run_id: str, endpoint: str, scenario: str) -> Path:
    """Announce a live run of this process; returns the file to remove at the end."""
    d = _runs()
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = d / f"{run_id}.json"
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(asdict(RunFile(run_id, endpoint, os.getpid(), scenario,
                                              time.time()))))
    os.replace(tmp, path)
    return path


def live_runs() -> list[RunFile]:
    """Every run whose supervisor is still alive, newest first."""
    out = []
    d = _runs()
    if not d.is_dir():
        return out
    for p in d.glob("*.json"):
        try:
            rf = RunFile(**json.loads(p.read_text()))
        except (OSError, ValueError, TypeError):
            continue
        if pid_alive(rf.pid):
            out.append(rf)
        else:
            p.unlink(missing_ok=True)
    return sorted(out, key=lambda r: -r.started)
