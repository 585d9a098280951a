"""Did a networked run keep real time? One verdict for ``hil run`` and ``hil report``.

Read from the nodes' final health (node/<name>/health): a run kept real time when no paced
node (plant, controller) missed more than MISS_LIMIT of its deadlines or woke later than
LATE_P99 of a period at the 99th percentile (the targets of the networked runtime), no
message went unrecorded, the recorder never stalled, and every command reached its plant
for the tick it was computed for and every measurement reached its controller for the tick
it was taken at (plant health ``slips``, controller health ``late_meas``). Every such
fault is corrected exactly by the controller, which re-runs its bank on the data it now has
(``reruns``, hil.core.history); measurements older than its history are refused
(``refused``) and lost ones counted (``lost_meas``). A run that did not keep real time is
not wrong, but it ran a late loop: its controllers' degraded ticks and timing alarms
(``detector_health``) say whether the detectors could see through it.
"""

from __future__ import annotations

#: Real time is kept when no paced node misses more than this share of its deadlines and
#: none wakes later than LATE_P99 of a period at the 99th percentile (issue 3's targets).
MISS_LIMIT = 0.001
LATE_P99 = 0.2


def _miss_ratio(doc: dict) -> float:
    return doc.get("deadline_misses", 0) / doc["ticks"]


def _late_periods(doc: dict, period_us: float) -> float:
    """p99 wake-up lateness in periods."""
    return ((doc.get("lateness") or {}).get("p99_us") or 0.0) / period_us


def timing(nodes: dict[str, dict], links: dict[str, dict], tick_hz: float) -> dict:
    """Did the run keep real time? The worst paced node, its misses and lateness, and the
    messages the recorder did not get; ``kept`` is False when any limit is exceeded."""
    period_us = 1e6 / tick_hz
    paced = {n: d for n, d in nodes.items() if d.get("ticks")}
    worst = max(paced, key=lambda n: (_miss_ratio(paced[n]),
                                      _late_periods(paced[n], period_us)), default=None)
    missing = sum(int(v.get("missing", 0)) for v in links.values())
    stalls = int((nodes.get("recorder") or {}).get("stalls", 0) or 0)
    slips = sum(int(d.get("slips", 0) or 0) for d in nodes.values())
    total = lambda f: sum(int(d.get(f, 0) or 0) for d in nodes.values())  # noqa: E731
    # a process restarted mid-run begins after t0 by design; a first one should not
    late_starts = {n: int(d["first_tick"]) for n, d in nodes.items()
                   if (d.get("first_tick") or 0) > 0 and not d.get("restarts")}
    late = sum(int(d.get("late_meas", 0) or 0) for d in nodes.values())
    out = {"kept": False, "period_us": period_us, "miss_limit": MISS_LIMIT,
           "late_p99_limit": LATE_P99, "missing_messages": missing,
           "recorder_stalls": stalls, "command_slips": slips, "late_measurements": late,
           "reruns": total("reruns"), "rerun_ticks": total("rerun_ticks"),
           "refused_measurements": total("refused"), "lost_measurements": total("lost_meas"),
           "late_starts": late_starts,
           "worst_node": worst}
    if worst is None:
        return out
    d = paced[worst]
    on_time = all(_late_periods(v, period_us) <= LATE_P99 for v in paced.values())
    out.update(worst_miss_ratio=_miss_ratio(d),
               worst_late_p99_periods=_late_periods(d, period_us),
               kept=(_miss_ratio(d) <= MISS_LIMIT and on_time and missing == 0 and stalls == 0
                     and slips == 0 and late == 0 and not late_starts))
    return out


def timing_line(t: dict) -> str:
    """One line for the end of ``hil run``: kept, or what broke real time."""
    if t.get("worst_node") is None:
        return "timing: no paced node reported its ticks"
    head = (f"worst {t['worst_node']}: {t['worst_miss_ratio']:.2%} of deadlines missed, "
            f"p99 lateness {t['worst_late_p99_periods']:.0%} of the {t['period_us']:g} us "
            f"period; {t['missing_messages']} messages not recorded"
            + (f"; the recorder stalled {t['recorder_stalls']} time(s)"
               if t.get("recorder_stalls") else "")
            + _loop_faults(t) + _late_starts(t))
    if t["kept"]:
        return f"timing: real time kept ({head})"
    return (f"warning: the run did NOT keep real time ({head}); its detection figures are "
            "those of a late loop, not of the scenario: see README 'Timing on a small "
            "machine' (--tick-hz, --realtime, more cores or hosts)")


def _late_starts(t: dict) -> str:
    late = t.get("late_starts") or {}
    if not late:
        return ""
    return "; started after t0: " + ", ".join(f"{n} (tick {k})" for n, k in sorted(late.items()))


def _loop_faults(t: dict) -> str:
    slips, late = t.get("command_slips", 0), t.get("late_measurements", 0)
    if not (slips or late):
        return ""
    return (f"; {slips} commands reached their plant and {late} measurements their "
            f"controller after their tick (corrected exactly: {t.get('reruns', 0)} re-runs of "
            f"{t.get('rerun_ticks', 0)} ticks; {t.get('refused_measurements', 0)} refused as "
            f"older than the history, {t.get('lost_measurements', 0)} lost)")


def detector_health(nodes: dict[str, dict], tick_hz: float) -> dict[str, dict]:
    """Per controller: the time its detector was degraded, by reason, and its timing
    alarm (hil.nodes.control_loop; a blind detector is never reported as silent)."""
    out: dict[str, dict] = {}
    for name, d in sorted(nodes.items()):
        if d.get("kind") != "controller":
            continue
        deg = {r: int(v) / tick_hz for r, v in (d.get("degraded") or {}).items()}
        out[name] = {"degraded_s": deg.get("any", 0.0),
                     "degraded_by_reason_s": {r: v for r, v in deg.items() if r != "any"},
                     "timing_alarm": bool(d.get("timing_alarm")),
                     "timing_alarm_s": (None if d.get("timing_alarm_tick") is None
                                        else int(d["timing_alarm_tick"]) / tick_hz),
                     "timing_peak": int(d.get("timing_peak", 0) or 0),
                     "timing_bound": int(d.get("timing_bound", 0) or 0),
                     "timing_calibration": d.get("timing_calibration")}
    return out


def detector_health_lines(h: dict[str, dict]) -> list[str]:
    """The closing lines of ``hil run``: every controller whose detector was degraded or
    raised its timing alarm (one line each), or one line saying none was."""
    lines = []
    for name, d in h.items():
        if not d["degraded_s"] and not d["timing_alarm"]:
            continue
        why = ", ".join(f"{r} {v:.2f} s" for r, v in sorted(d["degraded_by_reason_s"].items())
                        if v)
        cal = d.get("timing_calibration") or [0, 0]
        alarm = (f"; TIMING ALARM at {d['timing_alarm_s']:.2f} s ({d['timing_peak']} faulty "
                 f"ticks in a window, bound {d['timing_bound']}; {cal[0]} of {cal[1]} ticks "
                 "faulty while it measured the platform)" if d["timing_alarm"] else "")
        lines.append(f"detector {name}: degraded {d['degraded_s']:.2f} s"
                     + (f" ({why})" if why else "") + alarm)
    if not lines and h:
        lines.append(f"detectors: none degraded, no timing alarm ({len(h)} controllers)")
    return lines
