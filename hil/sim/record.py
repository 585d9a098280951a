"""Turn a simulator trace into the channels and the MCAP file a networked run would write.

Messages carry virtual time: t_send = log_time = k dt in ns (no network in the reference).
Measurements are flagged UNSIGNED with an all-zero tag: the simulator holds no keys.
"""

from __future__ import annotations

import json

import numpy as np

from hil.net.codec import FLAG_UNSIGNED, STATUS_FIELDS, TAG_SIZE, Kind, encode
from hil.recording.reader import Series
from hil.recording.writer import RecordingWriter
from hil.scenario.load import Scenario
from hil.sim.engine import Trace

Array = np.ndarray
ZERO_TAG = bytes(TAG_SIZE)


def status_values(tr: Trace, i: int) -> Array:
    """STATUS values of agent i (0-based) for every tick: STATUS_FIELDS then uahat."""
    T = len(tr.t)
    z = np.zeros(T)
    cols = {"mode": tr.mode[:, i], "detected": tr.alarm[:, i], "armed": tr.armed[:, i],
            "violation": tr.violation[:, i], "S": tr.S[:, i], "dS": tr.dS[:, i],
            "supply": tr.supply[:, i], "statistic": tr.statistic[:, i]}
    lead = np.stack([np.asarray(cols.get(f, z), dtype=float) for f in STATUS_FIELDS], axis=1)
    return np.hstack([lead, tr.uahat[:, i]])


def channels(tr: Trace, sc: Scenario) -> list[tuple[str, Kind, Array, Array]]:
    """(topic, kind, tick indices, values) of every channel, in the order of the data flow."""
    T = len(tr.t)
    every_tick = np.arange(T)
    rec = sc.cfg.record
    truth = every_tick[:: rec.truth_every]
    stat = every_tick[:: rec.status_every]
    out = []
    for i in range(sc.n):
        a, m = i + 1, sc.models[i].m
        out += [
            (f"truth/{a}/x", Kind.TRUTH_X, truth, tr.x[truth, i, :m]),
            (f"truth/{a}/ua", Kind.TRUTH_UA, truth, tr.ua[truth, i]),
            (f"agent/{a}/y", Kind.Y, every_tick, tr.y[:, i]),
            (f"agent/{a}/meas", Kind.MEAS, np.flatnonzero(tr.event[:, i]), tr.y[tr.event[:, i], i]),
            (f"agent/{a}/yhat", Kind.YHAT, every_tick, tr.yhat[:, i]),
            (f"agent/{a}/u", Kind.U, every_tick, tr.u[:, i]),
            (f"agent/{a}/uc", Kind.UC, every_tick, tr.uc[:, i]),
            (f"agent/{a}/status", Kind.STATUS, stat, status_values(tr, i)[stat]),
        ]
    return out


def to_series(tr: Trace, sc: Scenario) -> dict[str, Series]:
    """In-memory channels, identical to what reading the MCAP file back gives."""
    out = {}
    for topic, kind, ticks, vals in channels(tr, sc):
        ns = np.round(tr.t[ticks] * 1e9).astype(np.int64)
        agent = int(topic.split("/")[1])
        flags = np.full(len(ticks), FLAG_UNSIGNED if kind is Kind.MEAS else 0, dtype=np.int64)
        out[topic] = Series(kind, agent, ns, ns, np.arange(len(ticks), dtype=np.int64),
                            tr.t[ticks], np.asarray(vals, dtype=float), flags)
    return out


def write_mcap(path: str, tr: Trace, sc: Scenario, run_meta: dict[str, str]) -> int:
    """Write the run to MCAP in tick order; returns the number of messages."""
    chans = channels(tr, sc)
    with RecordingWriter(path) as w:
        w.metadata("scenario", {"name": sc.name, "path": sc.path, "toml": sc.text})
        w.metadata("run", {k: str(v) for k, v in run_meta.items()})
        w.attachment("scenario.toml", "application/toml", sc.text.encode())
        cursors = [0] * len(chans)
        seqs = [0] * len(chans)
        for k in range(len(tr.t)):
            t = float(tr.t[k])
            ns = int(round(t * 1e9))
            for c, (topic, kind, ticks, vals) in enumerate(chans):
                j = cursors[c]
                if j < len(ticks) and ticks[j] == k:
                    flags, tag = (FLAG_UNSIGNED, ZERO_TAG) if kind is Kind.MEAS else (0, b"")
                    agent = int(topic.split("/")[1])
                    payload = encode(kind, agent, seqs[c], ns, t, vals[j], flags, tag)
                    w.write(topic, kind, payload, ns, ns, seqs[c])
                    cursors[c] += 1
                    seqs[c] += 1
        w.metadata("summary-channels", {"channels": json.dumps([c[0] for c in chans])})
        return w.count
