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

from hil.files import write_atomic
from hil.nodes.state import (
    attack_journal,
    plant_checkpoint,
    remove_run_state,
    runs_dir,
    runtime_dir,
)
from hil.runtime.procs import pid_alive

__all__ = ["RunFile", "attack_journal", "live_runs", "plant_checkpoint", "remove_run_state",
           "runtime_dir", "secrets_dir", "write"]


@dataclass(frozen=True)
class RunFile:
    run_id: str
    endpoint: str
    pid: int
    scenario: str
    started: float


def secrets_dir(run_id: str) -> Path:
    """Where a secure or TLS run keeps its credentials and CA while it is live (the
    supervisor makes and removes it; ``hil attack`` reads its ``cli`` user from it)."""
    return runs_dir() / f"{run_id}.secrets"


def write(run_id: str, endpoint: str, scenario: str) -> Path:
    """Announce a live run of this process; returns the file to remove at the end."""
    d = runs_dir()
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = d / f"{run_id}.json"
    write_atomic(path, json.dumps(asdict(RunFile(run_id, endpoint, os.getpid(), scenario,
                                                  time.time()))))
    return path


def live_runs() -> list[RunFile]:
    """Every run whose supervisor is still alive, newest first."""
    out = []
    d = runs_dir()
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
