"""A run's state on disk that outlives a node process: the attacker's journal of accepted
commands and the plants' checkpoints, which a restarted node reads back (hil.nodes.attacker,
hil.nodes.plant), in the runtime dir beside the run files (hil.runtime.runfile).

The runtime dir is ``$HIL_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/hil``, else
``/tmp/hil-<uid>``. Here, below the runtime layer, because the nodes write these files.
"""

from __future__ import annotations

import os
from pathlib import Path


def runtime_dir() -> Path:
    """hil's runtime dir (see above)."""
    env = os.environ.get("HIL_RUNTIME_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    return Path(xdg) / "hil" if xdg else Path(f"/tmp/hil-{os.getuid()}")


def runs_dir() -> Path:
    """Where the run files and each run's state live."""
    return runtime_dir() / "runs"


def attack_journal(run_id: str, t0_ns: int) -> Path:
    """The attacker's journal of the commands it accepted in the run that started at t0:
    a restarted attacker replays it, so attacks started with ``hil attack`` survive a
    crash of the actuator hop (hil.nodes.attacker)."""
    return runs_dir() / f"{run_id}-{t0_ns}.attacks.jsonl"


def plant_checkpoint(run_id: str, t0_ns: int, agent: int) -> Path:
    """Plant ``agent``'s last checkpoint in the run that started at t0 (hil.nodes.plant):
    a restarted plant carries its state on from it instead of starting over."""
    return runs_dir() / f"{run_id}-{t0_ns}.plant-{agent}.json"


def remove_run_state(run_id: str) -> None:
    """Every attack journal and plant checkpoint of ``run_id`` (the run is over)."""
    d = runs_dir()
    if d.is_dir():
        for pattern in (f"{run_id}-*.attacks.jsonl", f"{run_id}-*.plant-*.json"):
            for p in d.glob(pattern):
                p.unlink(missing_ok=True)
