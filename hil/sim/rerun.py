"""Rerun a recorded run's controllers offline: the recorded inputs, fresh controllers.

Each agent's controller is rebuilt from the scenario (the recorded one, or another file to
test a changed detector on an old run, at the run's tick) and driven tick by tick with
what its node received in the run: the measurements of ``agent/<i>/meas`` and the yhat of
its neighbours on ``agent/<j>/yhat``. The step is the node's own
(hil.nodes.control_loop.ControlLoop): the same use of measurements by their tick, the
same timing-fault bounds, the same consensus input and ControllerBank step; no bus, no
clock. The alarms and modes it produces are compared with the recorded ones
(``agent/<i>/status``, fields by hil.net.codec.STATUS_FIELDS).

Which input a tick uses. In the run, tick k of controller i used what had arrived by the
moment it ran; the recording has, per input, the recorder's receive time (``log_time``)
and the message's own t_sim and seq, and, per tick, the send time of the controller's own
u of that tick (its clock right after the step). Two readings:

* ``recorded`` (the default): an input is available at tick k when the recorder received
  it no later than controller i sent its u of tick k (without that u: the tick's due time
  t0 + (k + 1/2) / tick_hz; before the controller's first u, nothing: it was waiting for a
  first measurement, whatever had reached the recorder). Two records of the node's own view
  then correct what the recorder's receive time gets wrong, where an input reached the
  recorder and the controller on different sides of the controller's tick: its STATUS
  counts the measurements it had accepted by each tick (``accepted``), which pins each
  measurement's tick (``by_counts``); and in normal mode its u is u^n = -K L yhat exactly,
  which tells which of each neighbour's last few yhat it held (``NeighbourMatch``).
  Measurements then reach the loop as late as they reached the node, so a late
  measurement is late in the rerun too (its model error, its withdrawn tests).
* ``nominal``: every measurement at the tick it was taken (t_sim), every neighbour's yhat
  of tick k - 1 at tick k: the run as if no message had been late (what the simulator
  assumes); it cannot reproduce the handling of a late measurement.

Measured on case A at 100 Hz (2.5 s runs, 2-core development machine, the e2e test's).
With receive times alone, a first alarm came 5 ticks before the recorded one in 1 of 4
runs (the test's bound is one tick); with the counts but not the neighbour match, 2
ticks before in 2 of 7. With both, on 4 new runs and on the recording of one that had
failed: all 20 attacked agents' first alarms equal to the tick, agent 3 silent, modes
agreeing at 100% of the ticks, u reproduced (within U_TOL) at 63-100% of the ticks (a u
differs in defense mode, where the estimate is added, or where a yhat came that none of
the last few seqs explains; the observer then differs until the match finds the node's
inputs again).

What neither can reproduce: in defense mode, a yhat that reached the recorder and the
controller on different sides of the controller's tick (the receive paths differ by tens
of microseconds, and the u's send time is the end of the tick's work, not its start); the
measurement verification's freshness window (without ``keys`` a measurement is trusted
when it decodes, names the agent and has a newer seq; with the run's keys it is verified as
the node did, its freshness judged at the recorder's receive time); a controller restarted
mid-run (the rerun's is never restarted); and anything the recording lacks (a truncated
file reruns the ticks it holds inputs for).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.core.controller import NORMAL
from hil.errors import UserError
from hil.net.auth import Verifier
from hil.net.codec import STATUS_FIELDS, CodecError, Kind, Message, decode_expected
from hil.net.keyexpr import agent_channel
from hil.nodes.control_loop import ControlLoop
from hil.recording.raw import RawRecording
from hil.recording.reader import Recording
from hil.scenario.load import Scenario

Array = np.ndarray
READINGS = ("recorded", "nominal")
#: The controller's tick phase (hil.nodes.controller.ControllerNode.phase): tick k runs at
#: (k + PHASE) / tick_hz, the t_sim of its u, yhat and status.
PHASE = 0.5
#: A rerun's u "reproduces" the recorded one within this (relative and absolute): one input
#: taken a tick apart leaves an observer difference that decays, never exactly 0 again.
U_TOL = 1e-6


@dataclass
class Timed:
    """One recorded input: the recorder's receive time (ns) and the message."""

    log_time: int
    msg: Message
    source: int = 0  # the neighbour (0-based) of a yhat


@dataclass
class AgentInputs:
    """What agent i's controller received in the run, and when its ticks ran."""

    meas: list[Timed]
    yhat: list[Timed]
    #: tick -> send time (ns) of the controller's own u of that tick
    tick_ns: dict[int, int]


@dataclass
class Trace:
    """What a controller did at each tick (ticks it did not step: mode -1)."""

    ticks: Array
    mode: Array
    alarm: Array
    flag: Array
    u: Array


@dataclass
class Status:
    """A controller's recorded status per tick."""

    ticks: Array
    mode: Array
    alarm: Array
    flag: Array
    #: measurements the node had accepted by each tick's step (its verifier's count)
    accepted: Array


def _decoded(rec: RawRecording, topic: str, kind: Kind, agent: int, size: int
             ) -> list[Timed]:
    """The topic's messages of the expected kind, agent and size, in recorded order."""
    r = rec.channels.get(topic)
    if r is None:
        return []
    out = []
    for t, d in zip(r.log, r.data, strict=True):
        try:
            out.append(Timed(t, decode_expected(d, kind, agent, size)))
        except CodecError:
            continue  # a foreign payload the recorder kept as evidence: no node used it
    return out


def trusted(meas: list[Timed]) -> list[Timed]:
    """Measurements as a verifier without the key would accept them: a strictly
    increasing seq (a replayed one is refused, as the replay guard does)."""
    out, last = [], -1
    for m in meas:
        if m.msg.seq > last:
            out.append(m)
            last = m.msg.seq
    return out


def verified(rec: RawRecording, agent: int, key: bytes, run_id: str, freshness_s: float,
             size: int) -> list[Timed]:
    """Measurements the node's verifier accepts (tag, agent, size, replay, freshness), the
    receive time standing for the node's clock."""
    now = [0]
    v = Verifier(key, run_id, agent, freshness_s, clock=lambda: now[0], n_values=size)
    r = rec.channels.get(agent_channel(agent, "meas"))
    out = []
    for t, d in zip(r.log, r.data, strict=True) if r is not None else ():
        now[0] = t
        msg, _ = v.check(d)
        if msg is not None:
            out.append(Timed(t, msg))
    return out


def inputs_of(rec: RawRecording, sc: Scenario, i0: int,
              key: bytes | None = None) -> AgentInputs:
    """Agent i0's recorded inputs: its measurements, its neighbours' yhat (merged by
    receive time) and the send times of its own u."""
    a, p = i0 + 1, sc.p
    if key is None:
        meas = trusted(_decoded(rec, agent_channel(a, "meas"), Kind.MEAS, a, p))
    else:
        meas = verified(rec, a, key, rec.run_id or "", sc.cfg.network.freshness_s, p)
    yhat = []
    for j in sc.graph.neighbours(i0):
        for m in _decoded(rec, agent_channel(j + 1, "yhat"), Kind.YHAT, j + 1, p):
            m.source = j
            yhat.append(m)
    yhat.sort(key=lambda m: m.log_time)  # stable: each neighbour's own order kept
    u = _decoded(rec, agent_channel(a, "u"), Kind.U, a, p)
    return AgentInputs(meas, yhat, {m.msg.seq: m.msg.t_send_ns for m in u})


def tick_times(inputs: AgentInputs, n_ticks: int, t0_ns: int, tick_hz: float) -> Array:
    """When each tick ran (ns): its u's send time, else its due time; never earlier than
    the tick before (a clock read after a late tick's work can be later than the next).
    The ticks before the controller's first u waited for a first measurement: none had
    reached it, whatever reached the recorder (time 0: nothing is available)."""
    due = t0_ns + np.round((np.arange(n_ticks) + PHASE) * 1e9 / tick_hz).astype(np.int64)
    t = np.array([inputs.tick_ns.get(k, int(due[k])) for k in range(n_ticks)], dtype=np.int64)
    t[: min(inputs.tick_ns, default=0)] = 0
    return np.maximum.accumulate(t) if n_ticks else t


def available_at(inputs: AgentInputs, reading: str, times: Array, tick_hz: float,
                 status: Status | None = None) -> tuple[Array, Array]:
    """The tick at which each measurement and each yhat reaches the loop (by ``reading``,
    module docstring); an input after the last tick gets ``len(times)``. ``recorded``
    with the recorded ``status``: each measurement's tick is held to what the node's own
    count of accepted measurements says (``by_counts``)."""
    if reading == "recorded":
        at = lambda ms: np.searchsorted(times, [m.log_time for m in ms], "left")  # noqa: E731
        m_at = at(inputs.meas)
        if status is not None:
            m_at = by_counts(m_at, status, len(times))
        return m_at, at(inputs.yhat)
    if reading == "nominal":
        return (np.array([round(m.msg.t_sim * tick_hz) for m in inputs.meas], dtype=int),
                np.array([m.msg.seq + 1 for m in inputs.yhat], dtype=int))
    raise ValueError(f"unknown reading {reading!r}: expected one of {', '.join(READINGS)}")


def by_counts(m_at: Array, status: Status, n_ticks: int) -> Array:
    """Measurement j (in the order received) reached the node's loop by the first status
    tick whose accepted count exceeds j, and not by the last one whose count does not: the
    node's own view, where the recorder's receive time (``m_at``) can fall on the other side
    of a tick. Those after the node's last count (arrived after its last tick) are held
    to after it. Used only where the counts can be these measurements' (the node did not
    accept more than are fed): else ``m_at`` unchanged."""
    acc = np.maximum.accumulate(status.accepted) if status.accepted.size else status.accepted
    if not acc.size or int(acc[-1]) > len(m_at):
        return m_at
    j = np.arange(1, len(m_at) + 1)
    s = np.searchsorted(acc, j, "left")  # the first status counting at least j of them
    ticks = np.append(status.ticks, n_ticks)
    hi = ticks[s]
    lo = np.where(s > 0, ticks[np.maximum(s - 1, 0)] + 1, 0)
    return np.minimum(np.maximum(m_at, lo), hi)


class NeighbourMatch:
    """Which neighbours' yhat a tick of the node used, told by the u it sent.

    In normal mode the node's u is u^n = -K L yhat exactly (hil.core.controller), with its
    own row its observer's output: so of the few yhat of each neighbour that could have
    been the newest at tick k (seq k-2..k, not older than the one used at the tick before),
    the set whose u^n equals the recorded u (within U_TOL) is the one the node held, where
    the recorder's receive time can fall on the other side of the tick. No set matches once
    the rerun's observer has drifted from the node's (or in defense mode, which adds the
    estimate): the receive-time reading stands then."""

    #: yhat seqs tried per neighbour: the newest few up to the tick
    DEPTH = 3

    def __init__(self, loop: ControlLoop, inputs: AgentInputs) -> None:
        self.loop = loop
        self.by_seq: dict[int, dict[int, Message]] = {}
        for m in inputs.yhat:
            self.by_seq.setdefault(m.source, {})[m.msg.seq] = m.msg
        self.used = dict.fromkeys(loop.neighbours, -1)
        #: per neighbour, the newest yhat handed over by receive time
        self.fed: dict[int, Message] = {}

    def fed_by_time(self, j: int, msg: Message) -> None:
        if j not in self.fed or msg.seq > self.fed[j].seq:
            self.fed[j] = msg

    def apply(self, k: int, u: Array | None) -> None:
        """Before tick k's step: hold the neighbours' yhat the node's u of tick k says,
        else the newest handed over by receive time."""
        if not self._match(k, u):
            loop = self.loop
            for j, msg in self.fed.items():
                if msg.seq > loop.yhat_seq[j]:
                    loop.yhat_all[j], loop.yhat_seq[j] = msg.values, msg.seq

    def _match(self, k: int, u: Array | None) -> bool:
        loop = self.loop
        if u is None or loop.ybar is None or loop.last is None or loop.last.mode[0] != NORMAL:
            return False
        options = [[(s, self.by_seq[j][s]) for s in range(k, k - self.DEPTH, -1)
                    if s >= self.used[j] and s in self.by_seq.get(j, {})]
                   for j in loop.neighbours]
        if not all(options):
            return False
        yhat = loop.yhat_all.copy()
        for choice in itertools.product(*options):
            for j, (_, msg) in zip(loop.neighbours, choice, strict=True):
                yhat[j] = msg.values
            if np.allclose(loop.consensus(yhat)[0], u, rtol=U_TOL, atol=U_TOL):
                for j, (seq, msg) in zip(loop.neighbours, choice, strict=True):
                    loop.yhat_all[j], loop.yhat_seq[j], self.used[j] = msg.values, seq, seq
                return True
        return False


def rerun_agent(sc: Scenario, i0: int, inputs: AgentInputs, n_ticks: int, t0_ns: int,
                defense: bool = True, reading: str = "recorded",
                status: Status | None = None,
                recorded_u: dict[int, Array] | None = None) -> Trace:
    """Drive a fresh ControlLoop of agent i0 over ticks 0..n_ticks-1 with its recorded
    inputs, each handed over at the tick ``available_at`` says, in recorded order; with
    the ``recorded`` reading and the recorded u, the neighbours' yhat are those that u
    says (NeighbourMatch)."""
    loop = ControlLoop(sc, i0, defense)
    match = NeighbourMatch(loop, inputs) if reading == "recorded" and recorded_u else None
    hz = sc.cfg.tick_hz
    m_at, y_at = available_at(inputs, reading, tick_times(inputs, n_ticks, t0_ns, hz), hz,
                              status)
    m_order, y_order = np.argsort(m_at, kind="stable"), np.argsort(y_at, kind="stable")
    mode = np.full(n_ticks, -1, dtype=np.int64)
    alarm = np.zeros(n_ticks, dtype=bool)
    flag = np.zeros(n_ticks, dtype=bool)
    u = np.full((n_ticks, sc.p), np.nan)
    mi = yi = 0
    for k in range(n_ticks):
        while mi < len(m_order) and m_at[m_order[mi]] <= k:
            loop.measurement(inputs.meas[m_order[mi]].msg)
            mi += 1
        while yi < len(y_order) and y_at[y_order[yi]] <= k:
            y = inputs.yhat[y_order[yi]]
            loop.neighbour(y.source, y.msg)
            if match is not None:
                match.fed_by_time(y.source, y.msg)
            yi += 1
        if match is not None:
            match.apply(k, recorded_u.get(k) if recorded_u else None)
        step = loop.step(k)
        if step is not None:
            mode[k], alarm[k] = int(step.mode[0]), bool(step.alarm[0])
            flag[k], u[k] = bool(step.terms.flag[0]), step.u[0]
    return Trace(np.arange(n_ticks), mode, alarm, flag, u)


def recorded_status(rec: RawRecording, sc: Scenario, i0: int) -> Status:
    """Agent i0's recorded status by tick (STATUS_FIELDS by name)."""
    a = i0 + 1
    every = sc.cfg.record.status_every
    ms = _decoded(rec, agent_channel(a, "status"), Kind.STATUS, a, len(STATUS_FIELDS) + sc.p)
    col = lambda f: np.array([m.msg.values[STATUS_FIELDS.index(f)] for m in ms])  # noqa: E731
    ticks = np.array([m.msg.seq * every for m in ms], dtype=np.int64)
    return Status(ticks, col("mode").astype(np.int64), col("alarm") > 0.5, col("flag") > 0.5,
                  col("accepted").astype(np.int64))


def _first(ticks: Array, where: Array, tick_hz: float) -> float | None:
    hit = np.flatnonzero(where)
    return None if hit.size == 0 else round((int(ticks[hit[0]]) + PHASE) / tick_hz, 6)


def _switches(mode: Array) -> int:
    m = mode[mode >= 0]
    return int(np.count_nonzero(np.diff(m))) if m.size > 1 else 0


def compare(trace: Trace, status: Status, tick_hz: float,
            recorded_u: dict[int, Array] | None = None) -> dict[str, object]:
    """One agent, rerun against recorded: first alarm (scenario s), mode switches, the
    fraction of recorded ticks whose mode agrees, and (given the recorded u by tick) the
    fraction of ticks whose u the rerun reproduced (within U_TOL)."""
    ks = status.ticks[(status.ticks >= 0) & (status.ticks < len(trace.ticks))]
    rec_mode = status.mode[: len(ks)]
    doc: dict[str, object] = {
        "recorded_first_alarm_t": _first(status.ticks, status.alarm, tick_hz),
        "rerun_first_alarm_t": _first(trace.ticks, trace.alarm, tick_hz),
        "recorded_mode_switches": _switches(status.mode),
        "rerun_mode_switches": _switches(trace.mode),
        "ticks_compared": int(ks.size),
        "mode_agreement": (float(np.mean(trace.mode[ks] == rec_mode)) if ks.size else None),
        "alarm_agreement": (float(np.mean(trace.alarm[ks] == status.alarm[: len(ks)]))
                            if ks.size else None),
    }
    a, b = doc["recorded_first_alarm_t"], doc["rerun_first_alarm_t"]
    doc["first_alarm_diff_s"] = (None if a is None or b is None
                                 else round(float(b) - float(a), 6))  # type: ignore[arg-type]
    if recorded_u:
        ku = [k for k in recorded_u if 0 <= k < len(trace.ticks)]
        same = [bool(np.allclose(trace.u[k], recorded_u[k], rtol=U_TOL, atol=U_TOL)) for k in ku]
        doc["u_reproduced"] = float(np.mean(same)) if same else None
    return doc


def scenario_recording(rec: RawRecording) -> Recording:
    """The recording's metadata and attachments as a Recording (no series), for the
    report's scenario loader (hil.report.analysis.scenario_of)."""
    return Recording(rec.path, rec.metadata, rec.attachments, {}, rec.truncated, 0, 0)


def run_facts(rec: RawRecording) -> tuple[int, float | None, float | None, bool, int | None]:
    """(t0 ns, duration s, tick Hz, defense, seed) of the recorded run (metadata ``run``)."""
    run = rec.metadata.get("run", {})
    try:
        t0 = int(run["t0_ns"])
    except (KeyError, ValueError):
        raise UserError(f"{rec.path}: the recording has no run start (metadata run.t0_ns): "
                        "not a recording of hil run") from None

    def num(name: str) -> float | None:
        try:
            x = float(run[name])
        except (KeyError, ValueError):
            return None
        return x if math.isfinite(x) and x > 0 else None

    defense = run.get("defense", "True").strip().lower() in ("1", "true", "yes", "on")
    seed = run.get("seed")
    return t0, num("duration_s"), num("tick_hz"), defense, (
        int(seed) if seed and seed.lstrip("-").isdigit() else None)


def ticks_held(rec: RawRecording, sc: Scenario, duration_s: float | None) -> int:
    """Ticks to rerun: the run's, but no more than the recording holds inputs for."""
    last = -1
    for i0 in range(sc.n):
        for m in _decoded(rec, agent_channel(i0 + 1, "meas"), Kind.MEAS, i0 + 1, sc.p):
            last = max(last, round(m.msg.t_sim * sc.cfg.tick_hz))
    n = last + 1
    return min(n, sc.ticks(duration_s)) if duration_s else n


def rerun(rec: RawRecording, sc: Scenario, reading: str = "recorded",
          key_of: Callable[[int], bytes | None] = lambda _a: None,
          agents: Sequence[int] | None = None) -> dict[str, object]:
    """Every agent rerun and compared; the document hil rerun writes (rerun.json), with the
    per-tick rows of each agent under ``ticks``."""
    t0, duration, _hz, defense, _seed = run_facts(rec)
    n_ticks = ticks_held(rec, sc, duration)
    hz = sc.cfg.tick_hz
    out: dict[str, object] = {"recording": rec.path, "scenario": sc.path, "tick_hz": hz,
                              "ticks": n_ticks, "reading": reading, "defense": defense,
                              "truncated": rec.truncated, "agents": []}
    for i0 in agents if agents is not None else range(sc.n):
        inputs = inputs_of(rec, sc, i0, key_of(i0 + 1))
        status = recorded_status(rec, sc, i0)
        u = {m.msg.seq: m.msg.values for m in
             _decoded(rec, agent_channel(i0 + 1, "u"), Kind.U, i0 + 1, sc.p)}
        trace = rerun_agent(sc, i0, inputs, n_ticks, t0, defense, reading, status, u)
        doc = {"agent": i0 + 1, "measurements": len(inputs.meas),
               **compare(trace, status, hz, u), "rows": _rows(trace, status, hz)}
        out["agents"].append(doc)  # type: ignore[attr-defined]
    return out


def _rows(trace: Trace, status: Status, tick_hz: float) -> list[dict[str, object]]:
    """Per tick: recorded and rerun mode, alarm and flag (None where a side has none)."""
    by_tick = {int(k): j for j, k in enumerate(status.ticks)}
    rows = []
    for k in trace.ticks:
        j = by_tick.get(int(k))
        stepped = trace.mode[k] >= 0
        rows.append({"tick": int(k), "t": round((int(k) + PHASE) / tick_hz, 6),
                     "recorded_mode": None if j is None else int(status.mode[j]),
                     "rerun_mode": int(trace.mode[k]) if stepped else None,
                     "recorded_alarm": None if j is None else bool(status.alarm[j]),
                     "rerun_alarm": bool(trace.alarm[k]) if stepped else None,
                     "recorded_flag": None if j is None else bool(status.flag[j]),
                     "rerun_flag": bool(trace.flag[k]) if stepped else None})
    return rows


def write_csv(doc: dict[str, object], path: Path) -> None:
    """One row per agent and tick: recorded and rerun mode, alarm and flag."""
    import csv

    cols = ["agent", "tick", "t", "recorded_mode", "rerun_mode", "recorded_alarm",
            "rerun_alarm", "recorded_flag", "rerun_flag"]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, cols)
        w.writeheader()
        for a in doc["agents"]:  # type: ignore[attr-defined]
            for row in a["rows"]:
                w.writerow({"agent": a["agent"], **{c: ("" if v is None else v)
                                                     for c, v in row.items()}})
