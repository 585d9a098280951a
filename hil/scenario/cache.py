"""A small on-disk cache of the expensive design steps: the gain search (about 1 s an agent
and tick) and the storage LMI (about 0.1-1 s an agent, plus 1 s to import cvxpy).

The cache is an optimisation only: a missing, unreadable or stale entry is recomputed. Set
HIL_CACHE_DIR to move it, or HIL_NO_CACHE=1 to bypass it. Entries are keyed by everything
they depend on (the agent's matrices, the spec, the tick) and by DESIGN_VERSION.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hil.core.design import DESIGN_VERSION, Gains, GainSpec, design_gains
from hil.core.eso import EsoDesign, design_eso
from hil.core.model import AgentModel
from hil.core.storage import Storage, find_storage
from hil.files import write_atomic


def cache_root() -> Path:
    """hil's cache directory (HIL_CACHE_DIR, else the XDG cache home's hil/)."""
    return Path(os.environ.get("HIL_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hil"))


def _cache_dir() -> Path:
    return cache_root() / "design"


def _key(kind: str, model: AgentModel, **facts: object) -> str:
    blob = json.dumps({"v": DESIGN_VERSION, "kind": kind, "A": model.A.tolist(),
                       "B": model.B.tolist(), "C": model.C.tolist(), **facts},
                      sort_keys=True, default=lambda o: np.asarray(o).tolist())
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _cached(key: str, load: Callable[[dict], object], compute: Callable[[], object],
            dump: Callable[[object], dict]) -> object:
    if os.environ.get("HIL_NO_CACHE"):
        return compute()
    path = _cache_dir() / f"{key}.npz"
    try:
        with np.load(path) as z:
            return load(dict(z))
    except (OSError, KeyError, ValueError):
        pass
    value = compute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = io.BytesIO()
        np.savez(blob, **dump(value))
        write_atomic(path, blob.getvalue())
    except OSError:
        pass
    return value


def cached_gains(model: AgentModel, spec: GainSpec, dt: float) -> Gains:
    """design_gains with a disk cache for the search method."""
    if spec.method != "paper-search":
        return design_gains(model, spec, dt)
    key = _key("gains", model, method=spec.method, kappa=spec.kappa, starts=spec.starts,
               seed=spec.seed, estimator=spec.estimator,
               arm_weight=round(spec.arm_weight, 6), arm_within=spec.arm_within_s,
               r0=spec.r0, min_attack=spec.min_attack, within=spec.within_s, dt=dt)
    return _cached(  # type: ignore[return-value]
        key, lambda z: Gains(z["H"], z["G"], float(z["dt"]), str(z["method"]),
                             float(z["h_bound"]), bool(z["defense"])),
        lambda: design_gains(model, spec, dt),
        lambda g: {"H": g.H, "G": g.G, "dt": g.dt, "method": g.method, "h_bound": g.h_bound,
                   "defense": g.defense})


def cached_storage(model: AgentModel, mode: str) -> Storage:
    """find_storage with a disk cache (the LMI needs cvxpy)."""
    if mode != "kyp":
        return find_storage(model, mode)
    return _cached(  # type: ignore[return-value]
        _key("storage", model, mode=mode),
        lambda z: Storage(z["P"], float(z["nu"]), float(z["nu_max"]), str(z["mode"]),
                          bool(z["identity_ok"]), float(z["residual"])),
        lambda: find_storage(model, mode),
        lambda s: {"P": s.P, "nu": s.nu, "nu_max": s.nu_max, "mode": s.mode,
                   "identity_ok": s.identity_ok, "residual": s.residual})


def cached_eso(Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, dt: float, e_max: float,
               min_attack: float) -> EsoDesign:
    """design_eso with a disk cache (its q search takes ~0.4 s an agent)."""
    model = AgentModel(Ad, Bd, C)  # the key's matrices: the sampled ones
    key = _key("eso", model, dt=dt, e_max=float(e_max).hex(), min_attack=min_attack)

    def load(z: dict) -> EsoDesign:
        L = z["L"] if z["L"].size else None
        return EsoDesign(bool(z["available"]), str(z["reason"]), float(z["omega"]),
                         float(z["radius"]), L, float(z["noise_gain"]), float(z["noise"]),
                         float(z["level"]), str(z["bound_by"]), int(z["rank"]), float(z["q"]),
                         float(z["peak"]))

    def dump(e: EsoDesign) -> dict:
        return {"available": e.available, "reason": e.reason, "omega": e.omega,
                "radius": e.radius, "L": np.zeros(0) if e.L is None else e.L,
                "noise_gain": e.noise_gain, "noise": e.noise, "level": e.level,
                "bound_by": e.bound_by, "rank": e.rank, "q": e.q, "peak": e.peak}

    return _cached(key, load, lambda: design_eso(Ad, Bd, C, dt, e_max, min_attack),  # type: ignore[return-value]
                   dump)
