"""Turn a simulator trace into the channels and the MCAP file a networked run would write.

Messages carry virtual time: t_send = log_time = k dt in ns (no network in the reference).
Measurements are flagged UNSIGNED with an all-zero tag: the simulator holds no keys.
Payloads are the codec's bytes (hil.net.codec), built per channel with numpy.
"""

from __future__ import annotations

import numpy as np

from hil.net import keyexpr as kx
from hil.net.codec import CARRIES, FLAG_UNSIGNED, MAGIC, STATUS_STATE, VERSION, Kind, status_rows
from hil.recording.reader import Series
from hil.recording.writer import RecordingWriter
from hil.scenario.load import Scenario
from hil.sim.engine import Trace

Array = np.ndarray


def status_values(tr: Trace, i: int) -> Array:
    """STATUS values of agent i (0-based) for every tick: STATUS_FIELDS then uahat."""
    return status_rows({f: getattr(tr, f)[:, i] for f in STATUS_STATE}, tr.uahat[:, i])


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
        events = np.flatnonzero(tr.event[:, i])
        for topic, leaf, ticks, values in [
                ("truth", "x", truth, tr.x[truth, i, :m]),
                ("truth", "ua", truth, tr.ua[truth, i]),
                ("agent", "y", every_tick, tr.y[:, i]),
                ("agent", "meas", events, tr.y[events, i]),
                ("agent", "yhat", every_tick, tr.yhat[:, i]),
                ("agent", "u", every_tick, tr.u[:, i]),
                ("agent", "uc", every_tick, tr.uc[:, i]),
                ("agent", "status", stat, status_values(tr, i)[stat])]:
            out.append((kx.channel(topic, a, leaf), CARRIES[topic, leaf], ticks, values))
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


def payloads(topic: str, kind: Kind, ticks: Array, t: Array, vals: Array) -> list[bytes]:
    """Codec payloads of one channel, built in one vectorised pass (same bytes as encode)."""
    vals = np.asarray(vals, dtype="<f8").reshape(len(ticks), -1)
    n = vals.shape[1]
    fields = [("magic", "S2"), ("ver", "u1"), ("kind", "u1"), ("agent", "<u2"),
              ("flags", "<u2"), ("seq", "<u8"), ("t_send", "<i8"), ("t_sim", "<f8"),
              ("n", "<u2"), ("v", "<f8", (n,))]
    if kind is Kind.MEAS:
        fields.append(("tag", "S32"))
    arr = np.zeros(len(ticks), dtype=np.dtype(fields))
    arr["magic"], arr["ver"], arr["kind"] = MAGIC, VERSION, int(kind)
    arr["agent"] = int(topic.split("/")[1])
    arr["flags"] = FLAG_UNSIGNED if kind is Kind.MEAS else 0
    arr["seq"] = np.arange(len(ticks))
    arr["t_send"] = np.round(t[ticks] * 1e9).astype(np.int64)
    arr["t_sim"] = t[ticks]
    arr["n"] = n
    arr["v"] = vals
    buf, size = arr.tobytes(), arr.dtype.itemsize
    return [buf[k * size:(k + 1) * size] for k in range(len(ticks))]


def write_mcap(path: str, tr: Trace, sc: Scenario, run_meta: dict[str, str]) -> int:
    """Write the run to MCAP in tick order (data-flow order within a tick)."""
    chans = channels(tr, sc)
    with RecordingWriter(path) as w:
        w.metadata("scenario", {"name": sc.name, "path": sc.path, "toml": sc.text})
        w.metadata("run", {k: str(v) for k, v in run_meta.items()})
        w.attachment("scenario.toml", "application/toml", sc.text.encode())
        ids = [w.channel(topic, kind) for topic, kind, _, _ in chans]
        data = [payloads(topic, kind, ticks, tr.t, vals) for topic, kind, ticks, vals in chans]
        tick = np.concatenate([c[2] for c in chans])
        chan = np.concatenate([np.full(len(c[2]), k) for k, c in enumerate(chans)])
        seq = np.concatenate([np.arange(len(c[2])) for c in chans])
        order = np.lexsort((chan, tick))
        ns = np.round(tr.t * 1e9).astype(np.int64)
        for k in order.tolist():
            c, j = int(chan[k]), int(seq[k])
            t_ns = int(ns[tick[k]])
            w.write_raw(ids[c], data[c][j], t_ns, t_ns, j)
        return w.count
