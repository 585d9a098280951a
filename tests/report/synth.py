"""A synthetic networked recording whose every latency, loss and detection time is known.

Two agents at 1 kHz for 1 s, on the wall clock t0 + k ms. Per tick k of agent i:

* y: published by the plant 50 us after its deadline, received 200 us later; agent 1 loses
  the y of ticks LOST_Y;
* meas (an event every 10 ticks): sent 100 us after y, received 300 + j us later (j the
  event's index); agent 2 loses the event of tick LOST_MEAS;
* u: sent 600 us after the deadline, received 400 us later; agent 2 loses LOST_U;
* uc: sent 50 us after u arrives, received 250 us later (1.2 ms on ticks k % 100 == 0);
  agent 2's of tick SLOW_UC takes 1.5 ms and arrives after the next one (one reordering);
* yhat: sent with u, received 600 us later; agent 1's is duplicated once.

So an event's response is applied 2 ticks later (3 on the slow uc ticks). Agent 1 is
attacked on [0.4, 0.8) s and flagged at 0.47 s (defense until 0.95 s); agent 2 raises a
false alarm at 0.2 s. Health messages come from five nodes, one restarting.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.net.codec import FLAG_UNSIGNED, STATUS_FIELDS, TAG_SIZE, Kind, encode
from hil.recording.writer import RecordingWriter

SCENARIO = Path(__file__).with_name("synthetic_pair.toml")
T0 = 1_700_000_000_000_000_000
TICKS = 1000
DT_NS = 1_000_000
US = 1_000
EVENT_EVERY = 10
LOST_Y = {1: {15, 16, 57}}
LOST_MEAS = {2: {500}}
LOST_U = {2: {5, 6, 7}}
DUP_YHAT = {1: 100}
SLOW_UC = {2: 303}
ATTACK = (0.4, 0.8)
DETECTED = {1: (0.47, 0.9), 2: (0.2, 0.25)}
DEFENSE = {1: (0.47, 0.95)}
ARMED_AT = 0.1
HEALTH_EVERY = 250
F = {n: k for k, n in enumerate(STATUS_FIELDS)}


@dataclass
class Msg:
    topic: str
    kind: Kind
    seq: int
    t_sim: float
    publish: int
    log: int
    values: list[float]


@dataclass
class Expected:
    """What the report must find: latencies in ms per link key, losses, e2e ticks."""

    latency_ms: dict[str, list[float]] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    duplicates: dict[str, int] = field(default_factory=dict)
    reordered: dict[str, int] = field(default_factory=dict)
    e2e_ticks: list[int] = field(default_factory=list)
    plant_lateness_ms: list[float] = field(default_factory=list)
    messages: int = 0


def _deadline(k: int) -> int:
    return T0 + k * DT_NS


def _status(i: int, t: float) -> list[float]:
    v = [0.0] * len(STATUS_FIELDS) + [0.0]
    det = DETECTED.get(i)
    dfn = DEFENSE.get(i)
    v[F["armed"]] = float(t >= ARMED_AT)
    v[F["alarm"]] = float(det is not None and det[0] <= t < det[1])
    v[F["mode"]] = float(dfn is not None and dfn[0] <= t < dfn[1])
    v[F["S"]] = 0.5 + 0.1 * np.sin(20 * t)
    v[F["dS"]] = 2.0 * np.cos(20 * t)
    v[F["supply"]] = 1.5 * np.cos(20 * t) - (3.0 if ATTACK[0] <= t < ATTACK[1] else 0.0)
    v[F["violation"]] = float(v[F["supply"]] < v[F["dS"]])
    v[-1] = 4.5 if v[F["mode"]] and ATTACK[0] <= t < ATTACK[1] else 0.0
    return v


def _agent_messages(i: int, exp: Expected) -> list[Msg]:
    out: list[Msg] = []
    lat: dict[str, list[float]] = {k: [] for k in ("y", "meas", "u", "uc", "yhat")}
    seq = {k: 0 for k in ("y", "meas", "u", "uc", "yhat", "status", "ua")}
    event_j = 0
    for k in range(TICKS):
        t = k / 1000
        y_pub = _deadline(k) + 50 * US
        y_log = y_pub + 200 * US
        yval = [np.sin(2 * np.pi * t) / i]
        if k not in LOST_Y.get(i, set()):
            out.append(Msg(f"agent/{i}/y", Kind.Y, seq["y"], t, y_pub, y_log, yval))
            lat["y"].append(0.2)
            exp.plant_lateness_ms.append(0.05)
        seq["y"] += 1
        if k % EVENT_EVERY == 0:
            m_pub = y_pub + 100 * US
            m_log = m_pub + (300 + event_j) * US
            if k not in LOST_MEAS.get(i, set()):
                out.append(Msg(f"agent/{i}/meas", Kind.MEAS, seq["meas"], t, m_pub, m_log, yval))
                lat["meas"].append((300 + event_j) / 1000)
                exp.e2e_ticks.append(3 if k % 100 == 0 else 2)
            seq["meas"] += 1
            event_j += 1
        u_pub = _deadline(k) + 600 * US
        u_log = u_pub + 400 * US
        if k not in LOST_U.get(i, set()):
            out.append(Msg(f"agent/{i}/u", Kind.U, seq["u"], t, u_pub, u_log, [0.1]))
            lat["u"].append(0.4)
            uc_pub = u_log + 50 * US
            uc_lat = 1500 if SLOW_UC.get(i) == k else (1200 if k % 100 == 0 else 250)
            out.append(Msg(f"agent/{i}/uc", Kind.UC, seq["uc"], t, uc_pub, uc_pub + uc_lat * US,
                           [0.1]))
            lat["uc"].append(uc_lat / 1000)
            seq["uc"] += 1
        seq["u"] += 1
        yh = Msg(f"agent/{i}/yhat", Kind.YHAT, seq["yhat"], t, u_pub, u_pub + 600 * US, yval)
        out.append(yh)
        lat["yhat"].append(0.6)
        if DUP_YHAT.get(i) == seq["yhat"]:
            out.append(Msg(yh.topic, yh.kind, yh.seq, t, yh.publish, yh.log + 10 * US, yval))
            lat["yhat"].append(0.61)
        seq["yhat"] += 1
        out.append(Msg(f"agent/{i}/status", Kind.STATUS, seq["status"], t, u_pub, u_pub + 300 * US,
                       _status(i, t)))
        seq["status"] += 1
        ua = 5.0 if i == 1 and ATTACK[0] <= t < ATTACK[1] else 0.0
        out.append(Msg(f"truth/{i}/ua", Kind.TRUTH_UA, seq["ua"], t, u_log, u_log + 100 * US,
                       [ua]))
        seq["ua"] += 1
    for key, v in lat.items():
        exp.latency_ms.setdefault(key, []).extend(v)
    return out


def health_docs() -> list[tuple[str, int, bytes]]:
    """(node, receive time, payload) of every health message, one of them not JSON."""
    out: list[tuple[str, int, bytes]] = []
    nodes = ["plant_1", "plant_2", "gateway_1", "controller_1", "attacker"]
    for n_k, node in enumerate(nodes):
        for w, k in enumerate(range(HEALTH_EVERY, TICKS + 1, HEALTH_EVERY)):
            ticks = k if not (node == "plant_2" and w >= 2) else k - 500  # restarted at 0.5 s
            doc = {"kind": node.split("_")[0], "ticks": ticks,
                   "tick_lateness": {"p50_us": 50 + n_k, "p99_us": 120 + 10 * w,
                                     "max_us": 300 + 100 * w},
                   "deadline_misses": w + 1 if node != "plant_2" else (w + 1 if w < 2 else w - 1),
                   "messages_in": 10 * k, "messages_out": 20 * k,
                   "rejected": {"tag": 1, "replay": w}}
            if node == "attacker":
                doc = {"ticks": ticks}  # a node that reports almost nothing
            out.append((node, _deadline(k) + 5 * US, json.dumps(doc).encode()))
    out.append(("gateway_1", _deadline(TICKS) + 9 * US, b"not json"))
    return out


def write(path: Path, scenario_text: str | None = None, chunk_size: int = 1 << 20,
          defense: bool = True) -> Expected:
    """Write the synthetic recording; returns what the report must find in it."""
    exp = Expected()
    msgs: list[Msg] = []
    for i in (1, 2):
        msgs += _agent_messages(i, exp)
    msgs.sort(key=lambda m: m.log)
    exp.lost = {"y": 3, "meas": 1, "u": 3, "uc": 0, "yhat": 0}
    exp.duplicates = {"yhat": 1}
    exp.reordered = {"uc": 1}
    text = SCENARIO.read_text() if scenario_text is None else scenario_text
    with RecordingWriter(str(path), chunk_size=chunk_size) as w:
        w.metadata("scenario", {"name": "synthetic_pair", "path": str(SCENARIO), "toml": text})
        w.metadata("run", {"mode": "hil", "seed": "3", "duration_s": "1.0", "tick_hz": "1000",
                           "attacks": "True", "defense": str(defense), "t0_ns": str(T0),
                           "run_id": "synthetic"})
        w.attachment("scenario.toml", "application/toml", text.encode())
        for m in msgs:
            flags, tag = (FLAG_UNSIGNED, bytes(TAG_SIZE)) if m.kind is Kind.MEAS else (0, b"")
            payload = encode(m.kind, int(m.topic.split("/")[1]), m.seq, m.publish, m.t_sim,
                             np.asarray(m.values, dtype=float), flags, tag)
            w.write(m.topic, m.kind, payload, m.log, m.publish, m.seq)
        _write_health(w)
    exp.messages = len(msgs) + sum(1 for *_x, p in health_docs() if p.startswith(b"{"))
    return exp


def _write_health(w: RecordingWriter) -> None:
    """Health is JSON on its own channels (RecordingWriter only knows codec kinds)."""
    mcap = w._w  # the underlying mcap Writer
    schema = mcap.register_schema("hil.health", "jsonschema", b'{"type": "object"}')
    channels: dict[str, int] = {}
    for seq, (node, t, payload) in enumerate(health_docs()):
        if node not in channels:
            channels[node] = mcap.register_channel(f"node/{node}/health", "json", schema)
        mcap.add_message(channels[node], t, payload, t - 3 * US, seq)
