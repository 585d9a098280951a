"""A small on-disk cache of observer-gain designs (the penalised search takes ~1 s an agent).

The cache is an optimisation only: a missing, unreadable or stale entry is recomputed. Set
HIL_CACHE_DIR to move it, or HIL_NO_CACHE=1 to bypass it.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from hil.core.design import DESIGN_VERSION, Gains, GainSpec, design_gains
from hil.core.model import AgentModel


def _cache_dir() -> Path:
    root = os.environ.get("HIL_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hil")
    return Path(root) / "design"


def _key(model: AgentModel, spec: GainSpec) -> str:
    blob = json.dumps({
        "v": DESIGN_VERSION, "A": model.A.tolist(), "B": model.B.tolist(), "C": model.C.tolist(),
        "method": spec.method, "t_d": spec.t_d, "poles": list(spec.poles),
        "penalty": spec.penalty, "starts": spec.starts, "seed": spec.seed,
        "H": None if spec.H is None else np.asarray(spec.H).tolist(),
    }, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def cached_gains(model: AgentModel, spec: GainSpec) -> Gains:
    """design_gains with a disk cache for the expensive search method."""
    if spec.method != "paper-search" or os.environ.get("HIL_NO_CACHE"):
        return design_gains(model, spec)
    path = _cache_dir() / f"{_key(model, spec)}.npz"
    try:
        with np.load(path) as z:
            return Gains(z["H"], z["G_a"], float(z["t_d"]), str(z["method"]))
    except (OSError, KeyError, ValueError):
        pass
    gains = design_gains(model, spec)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, H=gains.H, G_a=gains.G_a, t_d=gains.t_d, method=gains.method)
        os.replace(tmp, path)
    except OSError:
        pass
    return gains
