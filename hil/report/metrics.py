"""Per-agent detection, event and consensus metrics from a run's channels.

Works on the channels of any run (``dict[topic, Series]``): read from an MCAP file, or
built in memory by the simulator. The same function therefore summarises ``hil sim`` and
``hil run``. Definitions:

* attack windows: the segments where the recorded true injection is non-zero, joined across
  gaps shorter than ``join_gap_s`` (a sine crosses zero);
* a detection is a rising edge of the controller's alarm (status field ``alarm``); it is
  true when it falls inside an attack window of that agent or within ``grace_s`` after its
  end, false otherwise; a window without a true detection is a missed detection. The grace
  is the agent's arming time (the time its observer needs to forget an initial error, from
  the design): an attack's end is itself a change of input the observer has to absorb, and
  without an attack the derived threshold never fires (hil.core.detector);
* the mode timeline is the list of defense-mode intervals (status field ``mode``); the return
  to normal is the end of the alarm interval (the switching law's belief that an attack is
  on, defense enabled or not) opened by the true detection;
* output spread: max over output channels of (max_i y_i - min_i y_i), sampled on the plant
  ticks, before the first onset, between first onset and last end, and after.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil.core.detector import SWITCHING, TESTS, test_names
from hil.net import keyexpr as kx
from hil.net.codec import FLAG_HEARTBEAT, STATUS_FIELDS
from hil.recording.reader import Series

Array = np.ndarray
F = {name: k for k, name in enumerate(STATUS_FIELDS)}


@dataclass
class AgentMetrics:
    id: int
    attacked: bool
    windows: list[tuple[float, float]]
    attack_onset_s: float | None
    detected_at_s: float | None
    detection_delay_s: float | None
    false_alarms: int
    false_alarm_times_s: list[float]
    alarms: list[tuple[float, float | None]]
    armed_at_s: float | None
    events: int
    min_inter_event_s: float | None
    sigma: float | None
    max_estimation_error: float | None
    defense_intervals: list[tuple[float, float | None]] = field(default_factory=list)
    returned_to_normal_s: float | None = None
    missed_windows: list[tuple[float, float]] = field(default_factory=list)
    #: one row per attack window: onset, end, flagged_at, delay_s, ua_at_flag (the injection's
    #: norm when flagged: a slow-starting attack is read fairly), returned_after_s (from the
    #: window's end to the end of the defense interval the flag opened)
    detections: list[dict] = field(default_factory=list)
    #: RMS(u^a - uahat) / RMS(u^a) over the attack windows, uahat as applied (0 outside
    #: defense mode)
    estimate_rms_ratio: float | None = None
    #: spans where the networked controller said its detector could not flag an attack in
    #: time (STATUS ``degraded``, docs/design.md note 16), and their total length
    degraded_intervals: list[tuple[float, float | None]] = field(default_factory=list)
    degraded_s: float = 0.0
    #: every test side by side (the switching ones and the baselines, hil.core.baseline),
    #: by name: per attack window the first violation in it and its delay, and the false
    #: alarms (violation episodes starting outside every window, joined within join_gap_s)
    detectors: dict[str, dict] = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["windows"] = [list(w) for w in self.windows]
        d["alarms"] = [list(a) for a in self.alarms]
        d["defense_intervals"] = [list(a) for a in self.defense_intervals]
        d["degraded_intervals"] = [list(a) for a in self.degraded_intervals]
        d["missed_windows"] = [list(w) for w in self.missed_windows]
        return d


def attack_windows(s: Series | None, join_gap_s: float = 0.25) -> list[tuple[float, float]]:
    """Segments of non-zero true injection, as (start, end) in scenario seconds."""
    if s is None or len(s) == 0:
        return []
    t = s.t_sim
    on = np.any(np.abs(np.nan_to_num(s.values)) > 0, axis=1)
    idx = np.flatnonzero(on)
    if idx.size == 0:
        return []
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    out: list[list[float]] = [[t[idx[0]], t[idx[0]] + dt]]
    for k in idx[1:]:
        if t[k] - out[-1][1] <= join_gap_s:
            out[-1][1] = t[k] + dt
        else:
            out.append([t[k], t[k] + dt])
    return [(float(a), float(b)) for a, b in out]


def _edges(t: Array, flag: Array) -> list[tuple[float, float | None]]:
    """(raise, release) pairs of a boolean signal; release None when still up at the end."""
    f = flag.astype(np.int8)
    d = np.diff(np.concatenate([[0], f]))
    ups = t[d == 1]
    downs = t[d == -1]
    out: list[tuple[float, float | None]] = []
    for k, u in enumerate(ups):
        out.append((float(u), float(downs[k]) if k < len(downs) else None))
    return out


def _total(spans: list[tuple[float, float | None]], end: float) -> float:
    """The total length of spans (an open one ends at ``end``)."""
    return float(sum((end if b is None else b) - a for a, b in spans))


def _inside(t: float, windows: list[tuple[float, float]]) -> tuple[float, float] | None:
    for w in windows:
        if w[0] <= t < w[1]:
            return w
    return None


def agent_metrics(i: int, ch: dict[str, Series], join_gap_s: float = 0.25,
                  grace_s: float = 0.0, switch: int = SWITCHING) -> AgentMetrics:
    """Metrics of agent i (1-based) from its channels (``grace_s``: the module docstring;
    ``switch``: the tests that raise the alarm, [detector] switch_on)."""
    windows = attack_windows(ch.get(kx.truth_channel(i, "ua")), join_gap_s)
    credit = [(a, b + grace_s) for a, b in windows]
    status = ch.get(kx.agent_channel(i, "status"))
    alarms: list[tuple[float, float | None]] = []
    defense: list[tuple[float, float | None]] = []
    degraded: list[tuple[float, float | None]] = []
    armed_at = None
    if status is not None and len(status):
        alarms = _edges(status.t_sim, status.values[:, F["alarm"]] > 0.5)
        defense = _edges(status.t_sim, status.values[:, F["mode"]] > 0.5)
        if status.values.shape[1] > F["degraded"]:
            degraded = _edges(status.t_sim, status.values[:, F["degraded"]] > 0.5)
        armed = np.flatnonzero(status.values[:, F["armed"]] > 0.5)
        armed_at = float(status.t_sim[armed[0]]) if armed.size else None
    onset = windows[0][0] if windows else None
    detected_at = next((a for a, _ in alarms if _inside(a, credit)), None)
    false_times = [a for a, _ in alarms if not _inside(a, credit)]
    times = event_times(ch, i)
    n_events = len(times)
    min_iet = None
    if n_events > 1:
        min_iet = float(np.min(np.diff(np.sort(times))))
    y = ch.get(kx.agent_channel(i, "y"))
    sigma = None
    if y is not None and len(y) > 1:
        dy = np.linalg.norm(np.diff(y.values, axis=0), axis=1) / np.maximum(np.diff(y.t_sim),
                                                                              1e-12)
        sigma = float(np.max(dy))
    return AgentMetrics(
        id=i, attacked=bool(windows), windows=windows, attack_onset_s=onset,
        detected_at_s=detected_at,
        detection_delay_s=None if detected_at is None or onset is None else detected_at - (
            _inside(detected_at, credit) or (onset, 0))[0],
        false_alarms=len(false_times), false_alarm_times_s=false_times, alarms=alarms,
        armed_at_s=armed_at, events=n_events, min_inter_event_s=min_iet, sigma=sigma,
        max_estimation_error=_estimation_error(ch.get(kx.truth_channel(i, "ua")), status),
        defense_intervals=defense, returned_to_normal_s=_return_to_normal(detected_at, alarms),
        missed_windows=[w for w, c in zip(windows, credit, strict=True)
                        if not any(_inside(a, [c]) for a, _ in alarms)
                        and not any(a < w[0] and (b is None or b > w[0]) for a, b in alarms)],
        detections=_per_window(windows, credit, alarms, ch.get(kx.truth_channel(i, "ua")),
                               status, switch),
        estimate_rms_ratio=_rms_ratio(ch.get(kx.truth_channel(i, "ua")), status, windows),
        degraded_intervals=degraded,
        detectors=_per_detector(status, windows, credit, join_gap_s),
        degraded_s=_total(degraded, float(status.t_sim[-1]) if status is not None
                          and len(status) else 0.0))


def _per_detector(status: Series | None, windows: list[tuple[float, float]],
                  credit: list[tuple[float, float]], join_gap_s: float) -> dict[str, dict]:
    """Each test's own verdicts from STATUS ``tests`` (AgentMetrics.detectors)."""
    if status is None or not len(status) or status.values.shape[1] <= F["tests"]:
        return {}
    t = status.t_sim
    bits = status.values[:, F["tests"]].astype(np.int64)
    out: dict[str, dict] = {}
    for name, b in TESTS:
        on = (bits & b) != 0
        first = []
        for (w0, _), (c0, c1) in zip(windows, credit, strict=True):
            k = np.flatnonzero(on & (t >= c0) & (t < c1))
            first.append(None if not k.size else float(t[k[0]]) - w0)
        starts: list[float] = []
        last_end = -np.inf
        for a, e in _edges(t, on):
            if a - last_end > join_gap_s and not _inside(a, credit):
                starts.append(a)
            last_end = np.inf if e is None else e
        out[name] = {"delays_s": first, "false_alarms": len(starts),
                     "false_alarm_times_s": starts}
    return out


def _tests_at(status: Series | None, t: float, switch: int) -> list[str]:
    """Which tests' violations raised the alarm at ``t`` (STATUS ``tests``, hil.core.detector):
    the switching tests' bits of the raising tick, or of the ticks just before it (a
    confirmed detection); a baseline that violated too did not raise it."""
    if status is None or not len(status) or status.values.shape[1] <= F["tests"]:
        return []
    k = int(np.searchsorted(status.t_sim, t))
    bits = 0
    for j in range(max(0, k - 3), min(k + 1, len(status))):
        bits |= int(status.values[j, F["tests"]])
    return test_names(bits & switch)


def _per_window(windows: list[tuple[float, float]], credit: list[tuple[float, float]],
                alarms: list[tuple[float, float | None]], ua: Series | None,
                status: Series | None = None, switch: int = SWITCHING) -> list[dict]:
    rows = []
    for w, c in zip(windows, credit, strict=True):
        flag = next((a for a, _ in alarms if _inside(a, [c])), None)
        # an attack that starts while the alarm of an earlier one is still up cannot raise
        # a new one: the agent is in defense already (covered, neither flagged nor missed)
        covered = flag is None and any(a < w[0] and (b is None or b > w[0]) for a, b in alarms)
        row: dict = {"onset": w[0], "end": w[1], "flagged_at": flag,
                     "delay_s": None if flag is None else flag - w[0], "ua_at_flag": None,
                     "returned_after_s": None, "covered": covered,
                     "tests": [] if flag is None else _tests_at(status, flag, switch)}
        if flag is not None and ua is not None and len(ua):
            k = min(int(np.searchsorted(ua.t_sim, min(flag, w[1] - 1e-12))), len(ua) - 1)
            row["ua_at_flag"] = float(np.linalg.norm(ua.values[k]))
            back = _return_to_normal(flag, alarms)
            row["returned_after_s"] = None if back is None else max(0.0, back - w[1])
        rows.append(row)
    return rows


def _rms_ratio(ua: Series | None, status: Series | None,
               windows: list[tuple[float, float]]) -> float | None:
    """RMS of the compensation error over the attack windows, relative to the attack's."""
    if ua is None or status is None or not windows or len(status) == 0:
        return None
    nf = len(STATUS_FIELDS)
    t = status.t_sim
    inside = np.zeros(len(t), dtype=bool)
    for a, b in windows:
        inside |= (t >= a) & (t < b)
    if not inside.any():
        return None
    true = np.stack([np.interp(t, ua.t_sim, ua.values[:, c]) for c in range(ua.values.shape[1])],
                    axis=1)[inside]
    # the compensation applied: the estimate where the agent was in defense mode (the ESO's
    # estimate runs in both modes, hil.core.eso; the paper's is 0 outside defense)
    applied = status.values[inside, nf:] * (status.values[inside, F["mode"]] > 0.5)[:, None]
    err = true - applied
    den = float(np.sqrt(np.mean(np.sum(true * true, axis=1))))
    return None if den == 0 else float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) / den


def _return_to_normal(detected_at: float | None,
                      alarms: list[tuple[float, float | None]]) -> float | None:
    """End of the alarm interval the true detection opened (None: never left, or none)."""
    if detected_at is None:
        return None
    ends = [end for _start, end in alarms if end is None or end > detected_at]
    return ends[0] if ends else None


def _estimation_error(ua: Series | None, status: Series | None) -> float | None:
    """max ||u^a - uahat|| over the ticks spent in defense mode while under attack."""
    if ua is None or status is None or len(ua) == 0 or len(status) == 0:
        return None
    nf = len(STATUS_FIELDS)
    uahat = status.values[:, nf:]
    defense = status.values[:, F["mode"]] > 0.5
    if not defense.any():
        return None
    cols = [np.interp(status.t_sim, ua.t_sim, ua.values[:, c]) for c in range(uahat.shape[1])]
    true = np.stack(cols, axis=1)
    mask = defense & np.any(np.abs(true) > 0, axis=1)
    if not mask.any():
        return None
    return float(np.max(np.linalg.norm(true[mask] - uahat[mask], axis=1)))


def spread_series(ch: dict[str, Series], agents: list[int]) -> tuple[Array, Array] | None:
    """(t, spread(t)) on agent 1's plant ticks; None when an agent has no output at all."""
    ys = [ch.get(kx.agent_channel(i, "y")) for i in agents]
    if not ys or any(y is None or len(y) == 0 for y in ys):
        return None
    t = ys[0].t_sim
    Y = np.stack([np.stack([np.interp(t, y.t_sim, y.values[:, c])
                            for c in range(y.values.shape[1])], axis=1) for y in ys])
    return t, np.max(Y.max(axis=0) - Y.min(axis=0), axis=1)


def output_spread(ch: dict[str, Series], agents: list[int],
                  phases: dict[str, tuple[float, float]]) -> dict[str, dict | None]:
    """Spread of the outputs per phase: max, mean and value at the phase's end."""
    ts = spread_series(ch, agents)
    if ts is None:
        return {k: None for k in phases}
    t, spread = ts
    out: dict[str, dict | None] = {}
    for name, (a, b) in phases.items():
        m = (t >= a) & (t < b)
        out[name] = None if not m.any() else {
            "max": float(spread[m].max()), "mean": float(spread[m].mean()),
            "end": float(spread[m][-1])}
    out["initial"] = {"max": float(spread[0]), "mean": float(spread[0]), "end": float(spread[0])}
    out["final"] = {"max": float(spread[-1]), "mean": float(spread[-1]), "end": float(spread[-1])}
    return out


def phases_of(metrics: list[AgentMetrics], t_end: float) -> dict[str, tuple[float, float]]:
    windows = [w for m in metrics for w in m.windows]
    if not windows:
        return {"before_attack": (0.0, t_end), "during_attack": (t_end, t_end),
                "after_attack": (t_end, t_end)}
    a = min(w[0] for w in windows)
    b = max(w[1] for w in windows)
    return {"before_attack": (0.0, a), "during_attack": (a, b), "after_attack": (b, t_end)}


def event_times(ch: dict[str, Series], i: int) -> Array:
    """The sample times of agent i's events: its measurements, less the gateway's
    heartbeats (FLAG_HEARTBEAT: ybar sent again, no event)."""
    meas = ch.get(kx.agent_channel(i, "meas"))
    if meas is None:
        return np.zeros(0)
    return meas.t_sim[(meas.flags & FLAG_HEARTBEAT) == 0]


def event_rates(ch: dict[str, Series], agents: list[int],
                phases: dict[str, tuple[float, float]]) -> dict[str, float | None]:
    """Events per second per agent in each phase (all agents pooled)."""
    times = np.concatenate([event_times(ch, i) for i in agents] or [np.zeros(0)])
    out: dict[str, float | None] = {}
    for name, (a, b) in phases.items():
        out[name] = None if b <= a else float(
            np.sum((times >= a) & (times < b)) / (b - a) / max(1, len(agents)))
    return out
