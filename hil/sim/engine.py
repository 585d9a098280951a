"""Drive the core objects of every agent on a virtual clock, one tick at a time.

One tick k (t = k dt) mirrors the networked data flow of DESIGN.md:
plant output y_k -> gateway trigger (event: ybar <- y_k) -> controller (observer, detector,
estimator, switching law, u_k) -> attacker (u^c_k = u_k + u^a(t_k)) -> plant step with u^c_k.
Neighbours' yhat are those of the same tick (no network delay in the reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil.core.controller import consensus_input
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray


@dataclass
class Trace:
    """Per-tick arrays of a run, shape (T, N, ...); what the recorder would have seen."""

    t: Array
    y: Array
    x: Array
    yhat: Array
    u: Array
    uc: Array
    ua: Array
    uahat: Array
    event: Array
    mode: Array
    alarm: Array
    detected: Array
    armed: Array
    violation: Array
    S: Array
    dS: Array
    supply: Array
    statistic: Array
    meta: dict = field(default_factory=dict)


class Simulation:
    """A run of a scenario with all its agents; ``trace=False`` keeps no history (benches)."""

    def __init__(self, sc: Scenario, attacks: bool = True, defense: bool = True) -> None:
        self.sc = sc
        everyone = list(range(sc.n))
        self.plants = assemble.plants(sc, everyone)
        self.triggers = assemble.triggers(sc, everyone)
        self.bank = assemble.controllers(sc, everyone, defense)
        self.schedule = assemble.schedule(sc, None if attacks else [])
        self.L = sc.graph.laplacian
        self.K = sc.cfg.control.K

    def run(self, duration: float | None = None, trace: bool = True) -> Trace | None:
        sc = self.sc
        T = sc.ticks(duration)
        n, p, M = sc.n, sc.p, self.plants.M
        buf = _alloc(T, n, p, M) if trace else None
        for k in range(T):
            t = k * sc.dt
            y = self.plants.output()
            fired = self.triggers.step(y)
            un = consensus_input(self.K, self.L, self.bank.observer.output())
            step = self.bank.step(self.triggers.ybar, un)
            ua = self.schedule.inject(t, y)
            uc = step.u + ua
            if buf is not None:
                _store(buf, k, t, y, self.plants.x, step, uc, ua, fired)
            self.plants.step(uc)
        if buf is None:
            return None
        return Trace(**buf, meta={"dt": sc.dt, "ticks": T})


def _alloc(T: int, n: int, p: int, M: int) -> dict[str, Array]:
    f = {"t": (T,), "y": (T, n, p), "x": (T, n, M), "yhat": (T, n, p), "u": (T, n, p),
         "uc": (T, n, p), "ua": (T, n, p), "uahat": (T, n, p), "S": (T, n), "dS": (T, n),
         "supply": (T, n), "statistic": (T, n)}
    b = {k: np.zeros(s) for k, s in f.items()}
    for k in ("event", "alarm", "detected", "armed", "violation"):
        b[k] = np.zeros((T, n), dtype=bool)
    b["mode"] = np.zeros((T, n), dtype=np.int8)
    return b


def _store(b: dict[str, Array], k: int, t: float, y: Array, x: Array, step, uc: Array,
           ua: Array, fired: Array) -> None:
    b["t"][k] = t
    b["y"][k], b["x"][k], b["yhat"][k], b["u"][k] = y, x, step.yhat, step.u
    b["uc"][k], b["ua"][k], b["uahat"][k], b["event"][k] = uc, ua, step.uahat, fired
    b["mode"][k], b["alarm"][k] = step.mode, step.alarm
    tm = step.terms
    b["detected"][k], b["armed"][k], b["violation"][k] = tm.flag, tm.armed, tm.violation
    b["S"][k], b["dS"][k], b["supply"][k], b["statistic"][k] = tm.S, tm.dS, tm.supply, tm.statistic
