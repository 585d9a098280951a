"""Turn a simulator trace into the channels and the MCAP file a networked run would write.

Messages carry virtual time: t_send = log_time = epoch + k dt in ns (no network in the
reference), where the epoch is a real wall-clock time (by default when ``hil sim`` ran,
recorded as the run's ``t0_ns``) so that a viewer shows real dates rather than 1970.
Measurements are flagged UNSIGNED with an all-zero tag: the simulator holds no keys.
Payloads are the codec's bytes (hil.net.codec), built per channel with numpy.
"""

from __future__ import annotations

import numpy as np

from hil.net import keyexpr as kx
from hil.net.codec import CARRIES, FLAG_UNSIGNED, STATUS_STATE, Kind, encode_many, status_rows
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


def _ns(t: Array, epoch_ns: int) -> Array:
    """Virtual clock readings of scenario times t: ns since the Unix epoch."""
    return np.round(t * 1e9).astype(np.int64) + epoch_ns


def to_series(tr: Trace, sc: Scenario, epoch_ns: int = 0) -> dict[str, Series]:
    """In-memory channels, identical to what reading the MCAP file back gives."""
    out = {}
    for topic, kind, ticks, vals in channels(tr, sc):
        ns = _ns(tr.t[ticks], epoch_ns)
        agent = int(topic.split("/")[1])
        flags = np.full(len(ticks), FLAG_UNSIGNED if kind is Kind.MEAS else 0, dtype=np.int64)
        out[topic] = Series(kind, agent, ns, ns, np.arange(len(ticks), dtype=np.int64),
                            tr.t[ticks], np.asarray(vals, dtype=float), flags)
    return out


def payloads(topic: str, kind: Kind, ticks: Array, t: Array, vals: Array,
             epoch_ns: int = 0) -> list[bytes]:
    """Codec payloads of one channel, built in one vectorised pass (same bytes as encode)."""
    ns = _ns(t[ticks], epoch_ns)
    return encode_many(kind, int(topic.split("/")[1]), np.arange(len(ticks)), ns, t[ticks],
                       vals, FLAG_UNSIGNED if kind is Kind.MEAS else 0)


def write_mcap(path: str, tr: Trace, sc: Scenario, run_meta: dict[str, object],
               epoch_ns: int = 0) -> int:
    """Write the run to MCAP in tick order (data-flow order within a tick); scenario time
    t is recorded at ``epoch_ns`` + t (the run's ``t0_ns``)."""
    chans = channels(tr, sc)
    with RecordingWriter(path) as w:
        w.metadata("scenario", {"name": sc.name, "path": sc.path, "toml": sc.text})
        w.metadata("run", {k: str(v) for k, v in {**run_meta, "t0_ns": epoch_ns}.items()})
        w.attachment("scenario.toml", "application/toml", sc.text.encode())
        ids = [w.channel(topic, kind) for topic, kind, _, _ in chans]
        data = [payloads(topic, kind, ticks, tr.t, vals, epoch_ns)
                for topic, kind, ticks, vals in chans]
        tick = np.concatenate([c[2] for c in chans])
        chan = np.concatenate([np.full(len(c[2]), k) for k, c in enumerate(chans)])
        seq = np.concatenate([np.arange(len(c[2])) for c in chans])
        order = np.lexsort((chan, tick))
        ns = _ns(tr.t, epoch_ns)
        for k in order.tolist():
            c, j = int(chan[k]), int(seq[k])
            t_ns = int(ns[tick[k]])
            w.write_raw(ids[c], data[c][j], t_ns, t_ns, j)
        return w.count
