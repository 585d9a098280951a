"""Drive the core objects of every agent on a virtual clock.

One tick k (t = k dt) mirrors the networked data flow (docs/design.md):
plant output y_k -> gateway trigger (event: ybar <- y_k) -> controller (observer, detector,
estimator, switching law, u_k) -> attacker (u^c_k = u_k + u^a(t_k)) -> the plant applies
u^c_k over tick k + 1, as the networked plant does with the command that reaches it after its
tick k (one tick of computation delay; before the first command it holds zero, the
fail-safe). Neighbours' yhat are those of the same tick (no network delay in the
reference).

Two paths run the same compiled core kernels: a compiled loop over chunks of ticks (fast;
every schedule that depends on time alone), and a Python loop over ticks through the core
classes (condition-triggered attacks, which need the outputs tick by tick).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from hil.core.controller import Consensus, consensus_apply, controller_step
from hil.core.jit import jit, mv
from hil.core.noise import noise_rows
from hil.core.plant import plant_step
from hil.core.trigger import trigger_step
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray
CHUNK = 2000

BOOLS = ("event", "alarm", "flag", "armed", "violation")


class PlantArrays(NamedTuple):
    Ad: Array
    Bd: Array
    C: Array
    x: Array


class TriggerState(NamedTuple):
    ybar: Array
    eta: Array
    primed: Array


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
    flag: Array
    armed: Array
    violation: Array
    S: Array
    dS: Array
    supply: Array
    statistic: Array
    threshold: Array
    #: the drift test's statistic and bound, and which tests violated (hil.core.detector)
    drift: Array
    drift_threshold: Array
    tests: Array
    meta: dict = field(default_factory=dict)


#: The rows of a chunk of the trace that run_ticks writes, by name: Trace's arrays.
TraceRows = NamedTuple("TraceRows", [(f.name, Array) for f in fields(Trace)
                                     if f.name not in ("t", "meta")])


@jit
def run_ticks(k0, ua, wn, quantum, plant, uc_held, trig, trig_state, cons, ctrl, ctrl_out,
              buf, record):
    """Ticks k0 .. k0 + len(ua) - 1 of the closed loop (see the module docstring).

    wn: the sensors' noise of these ticks, (ticks, n, p), and quantum: each agent's
    reading step (hil.core.noise: the reading is Q(y + w)); plant: PlantArrays; trig:
    TriggerParams; trig_state: TriggerState; cons: ConsensusArgs; ctrl: ControllerArgs;
    ctrl_out: ControllerOut; buf: a TraceRows, written at row k - k0 when ``record``.
    """
    Ad, Bd, C, x = plant.Ad, plant.Bd, plant.C, plant.x
    ybar, eta, primed = trig_state.ybar, trig_state.eta, trig_state.primed
    K, indptr, indices, data = cons.K, cons.indptr, cons.indices, cons.data
    xhat, alarm = ctrl.xhat, ctrl.law_state.alarm
    u, yhat, uahat_used, mode = ctrl_out.u, ctrl_out.yhat, ctrl_out.uahat_used, ctrl_out.mode
    tm = ctrl_out.terms
    n, P = ybar.shape
    y = np.empty((n, P))
    fired = np.empty(n, dtype=np.bool_)
    yhat_all = np.empty((n, P))
    un = np.empty((n, P))
    uc = np.empty((n, P))
    Co = ctrl.obs.C
    for r in range(ua.shape[0]):
        mv(C, x, y)
        for i in range(n):
            q = quantum[i]
            for j in range(P):
                v = y[i, j] + wn[r, i, j]
                y[i, j] = q * np.floor(v / q + 0.5) if q > 0.0 else v
        trigger_step(y, ybar, eta, primed, trig.lhs_gain, trig.omega, trig.dc1, trig.decay,
                     trig.inflow, fired)
        mv(Co, xhat, yhat_all)
        consensus_apply(K, indptr, indices, data, yhat_all, un)
        if record:
            buf.x[r, :, :] = x
        controller_step(ybar, un, ctrl, ctrl_out)
        for i in range(n):
            for j in range(P):
                uc[i, j] = u[i, j] + ua[r, i, j]
        if record:
            buf.y[r, :, :] = y
            buf.yhat[r, :, :] = yhat
            buf.u[r, :, :] = u
            buf.uc[r, :, :] = uc
            buf.ua[r, :, :] = ua[r]
            buf.uahat[r, :, :] = uahat_used
            buf.S[r, :] = tm.S
            buf.dS[r, :] = tm.dS
            buf.supply[r, :] = tm.supply
            buf.statistic[r, :] = tm.statistic
            buf.threshold[r, :] = tm.threshold
            buf.drift[r, :] = tm.drift
            buf.drift_threshold[r, :] = tm.drift_threshold
            buf.tests[r, :] = tm.tests
            buf.event[r, :] = fired
            buf.alarm[r, :] = alarm
            buf.flag[r, :] = tm.flag
            buf.armed[r, :] = tm.armed
            buf.violation[r, :] = tm.violation
            buf.mode[r, :] = mode
        plant_step(Ad, Bd, x, uc_held)
        for i in range(n):
            for j in range(P):
                uc_held[i, j] = uc[i, j]


class Simulation:
    """A run of a scenario with all its agents; ``trace=False`` keeps no history (benches)."""

    def __init__(self, sc: Scenario, attacks: bool = True, defense: bool = True) -> None:
        self.sc = sc
        everyone = list(range(sc.n))
        self.plants = assemble.plants(sc, everyone)
        self.triggers = assemble.triggers(sc, everyone)
        self.sensors = assemble.sensors(sc, everyone)
        self.bank = assemble.controllers(sc, everyone, defense)
        self.schedule = assemble.schedule(sc, None if attacks else [])
        self.consensus = Consensus(sc.cfg.control.K, sc.graph.laplacian)
        #: the command the plants apply over the current tick (the previous tick's u^c)
        self.uc_held = np.zeros((sc.n, sc.p))
        self.stepwise = False  # force the Python loop (tests compare the two paths)

    def run(self, duration: float | None = None, trace: bool = True) -> Trace | None:
        sc = self.sc
        T = sc.ticks(duration)
        n, p, M = sc.n, sc.p, self.plants.M
        buf = _alloc(T if trace else 0, n, p, M)
        if self.schedule.time_only and not self.stepwise:
            self._compiled(T, buf, trace)
        else:
            self._stepwise(T, buf, trace)
        if not trace:
            return None
        return Trace(t=np.arange(T) * sc.dt, **buf, meta={"dt": sc.dt, "ticks": T})

    def _compiled(self, T: int, buf: dict[str, Array], trace: bool) -> None:
        pl, tr = self.plants, self.triggers
        plant = PlantArrays(pl.Ad, pl.Bd, pl.C, pl.x)
        ctrl = self.bank.kernel_args()
        out = self.bank.new_out()
        quantum = np.array([r.noise.quantum for r in self.sensors])
        for k0 in range(0, T, CHUNK):
            k1 = min(T, k0 + CHUNK)
            ua = self.schedule.inject_many(np.arange(k0, k1) * self.sc.dt)
            wn = noise_rows([r.noise for r in self.sensors], self.sc.seed, k0, k1, self.sc.p)
            rows = _rows(buf, k0, k1) if trace else _rows(buf, 0, 0)
            run_ticks(k0, ua, wn, quantum, plant, self.uc_held, tr.params(),
                      TriggerState(tr.ybar, tr.eta, tr.primed),
                      self.consensus.args(), ctrl, out, rows, trace)

    def _stepwise(self, T: int, buf: dict[str, Array], trace: bool) -> None:
        sc = self.sc
        for k in range(T):
            t = k * sc.dt
            x = self.plants.x.copy()
            y = assemble.read_all(self.sensors, k, self.plants.output())
            fired = self.triggers.step(y)
            un = self.consensus.apply(self.bank.observer.output())
            step = self.bank.step(self.triggers.ybar, un)
            ua = self.schedule.inject(t, y)
            uc = step.u + ua
            if trace:
                _store(buf, k, y, x, step, uc, ua, fired)
            self.plants.step(self.uc_held)
            self.uc_held = uc


def _alloc(T: int, n: int, p: int, M: int) -> dict[str, Array]:
    shapes = {"y": (T, n, p), "x": (T, n, M), "yhat": (T, n, p), "u": (T, n, p),
              "uc": (T, n, p), "ua": (T, n, p), "uahat": (T, n, p), "S": (T, n),
              "dS": (T, n), "supply": (T, n), "statistic": (T, n), "threshold": (T, n),
              "drift": (T, n), "drift_threshold": (T, n)}
    b: dict[str, Array] = {k: np.zeros(s) for k, s in shapes.items()}
    for k in BOOLS:
        b[k] = np.zeros((T, n), dtype=np.bool_)
    b["mode"] = np.zeros((T, n), dtype=np.int64)
    b["tests"] = np.zeros((T, n), dtype=np.int64)
    return b


def _rows(b: dict[str, Array], k0: int, k1: int) -> TraceRows:
    return TraceRows(**{k: b[k][k0:k1] for k in TraceRows._fields})


def _store(b: dict[str, Array], k: int, y: Array, x: Array, step, uc: Array, ua: Array,
           fired: Array) -> None:
    b["y"][k], b["x"][k], b["yhat"][k], b["u"][k] = y, x, step.yhat, step.u
    b["uc"][k], b["ua"][k], b["uahat"][k], b["event"][k] = uc, ua, step.uahat, fired
    b["mode"][k], b["alarm"][k] = step.mode, step.alarm
    tm = step.terms
    b["flag"][k], b["armed"][k], b["violation"][k] = tm.flag, tm.armed, tm.violation
    b["S"][k], b["dS"][k], b["supply"][k], b["statistic"][k] = tm.S, tm.dS, tm.supply, tm.statistic
    b["threshold"][k] = tm.threshold
    b["drift"][k], b["drift_threshold"][k], b["tests"][k] = tm.drift, tm.drift_threshold, \
        tm.tests
