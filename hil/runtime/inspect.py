"""Inspecting a live run from outside it: its nodes, a key's messages, a key's rate.

What ``hil nodes``, ``hil echo`` and ``hil hz`` print (in the manner of ``ros2 node list``,
``ros2 topic echo`` and ``ros2 topic hz``). Everything here reads the bus as any Zenoh
client could: liveliness tokens (``node/<name>/alive``), health documents
(``node/<name>/health``, JSON, once a second after the start) and codec messages
(hil.net.codec; packs are split into their messages). A measurement's tag is verified
when the agent's key is at hand, a health document's when the run's health key is
(hil.net.healthauth; one that fails is counted as forged and not shown); nothing is ever
published.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.net import keyexpr as kx
from hil.net.auth import Verifier
from hil.net.codec import STATUS_FIELDS, CodecError, Kind, decode, slip_lag, split
from hil.net.healthauth import KEY_FILE, HealthVerifier, attachment_bytes, key_from_env, load_key

#: A printout judges no message stale: a window longer than any run.
NO_FRESHNESS_S = 1e12


def full_key(run_id: str, key: str) -> str:
    """``agent/1/y`` (or a pattern such as ``agent/*/y``) of a run, as a Zenoh key."""
    key = key.strip("/")
    prefix = f"{kx.ROOT}/{run_id}/"
    return key if key.startswith(prefix) else prefix + key


@dataclass
class NodeInfo:
    """A node of a live run: alive from its liveliness token, the rest from its health."""

    name: str
    alive: bool
    kind: str | None = None
    agent: int | None = None
    pid: int | None = None
    t: float | None = None
    cpu_s: float | None = None
    #: health documents on its key that failed authentication (not shown); None: the
    #: run's health was not verified (no health key at hand)
    forged: int | None = None

    def row(self) -> dict[str, object]:
        return {"node": self.name, "alive": self.alive, "kind": self.kind,
                "agent": self.agent, "pid": self.pid, "t": self.t, "cpu_s": self.cpu_s,
                "forged_health": self.forged}


def merge_nodes(alive: list[str], health: dict[str, dict],
                forged: dict[str, int] | None = None) -> list[NodeInfo]:
    """Nodes by name: every live token and every node that sent health (or forged one)."""
    out: list[NodeInfo] = []
    for name in sorted({*alive, *health, *(forged or {})}):
        doc = health.get(name, {})
        out.append(NodeInfo(name, name in alive, doc.get("kind") or name.split("-")[0],
                            doc.get("agent"), doc.get("pid"), doc.get("t"), doc.get("cpu_s"),
                            None if forged is None else forged.get(name, 0)))
    return out


def list_nodes(session: object, run_id: str, wait_s: float = 1.2,
               verifier: HealthVerifier | None = None) -> list[NodeInfo]:
    """Query the run's liveliness tokens and listen to its health for ``wait_s``; with
    the run's health key (``verifier``) only authentic documents are believed."""
    health: dict[str, dict] = {}

    def on_health(sample: object) -> None:
        payload = sample.payload.to_bytes()  # type: ignore[attr-defined]
        if verifier is not None:
            try:
                node = kx.parse(str(sample.key_expr)).node or ""  # type: ignore[attr-defined]
            except ValueError:
                return
            if verifier.check(payload, attachment_bytes(sample), node) != "ok":
                return
        try:
            doc = json.loads(payload)
        except ValueError:
            return
        if isinstance(doc, dict) and isinstance(doc.get("node"), str):
            health[doc["node"]] = doc

    sub = session.declare_subscriber(kx.nodes_pattern(run_id, "health"), on_health)  # type: ignore[attr-defined]
    try:
        alive = []
        for reply in session.liveliness().get(kx.nodes_pattern(run_id),  # type: ignore[attr-defined]
                                              timeout=wait_s):
            if reply.ok is not None:
                alive.append(kx.parse(str(reply.ok.key_expr)).node or "")
        time.sleep(max(0.0, wait_s))
    finally:
        sub.undeclare()
    return merge_nodes([a for a in alive if a], dict(health),
                       None if verifier is None else verifier.forged())


def health_verifier(run_id: str, secrets_dir: Path) -> HealthVerifier | None:
    """The run's health verifier from its key: in the run's secrets on this host (the
    supervisor made it), else the file ``HIL_HEALTH_KEY_FILE`` names (a shared key); None:
    neither, documents stay unverified."""
    own = secrets_dir / KEY_FILE
    key = load_key(own)[0] if own.exists() else key_from_env()[0]
    return None if key is None else HealthVerifier(key, run_id)


def describe(key: str, payload: bytes, verify: Callable[[int, bytes], str] | None = None
             ) -> list[dict[str, object]]:
    """The messages of one payload, each as a plain dict (fields named; packs split).

    ``verify(agent, payload)`` names a measurement's verdict ("ok", "tag", ...); without it
    a measurement is "unverified". A payload that is no message is one dict with its error.
    """
    try:
        parts = split(payload)
        messages = [decode(p) for p in parts]
    except CodecError as exc:
        return [{"key": key, "error": str(exc), "bytes": len(payload)}]
    out = []
    for raw, m in zip(parts, messages, strict=True):
        d: dict[str, object] = {"key": key, "kind": m.kind.name, "agent": m.agent, "seq": m.seq,
                                "t_send_ns": m.t_send_ns, "t_sim": m.t_sim,
                                "values": [float(v) for v in m.values]}
        if m.flags:
            d["flags"] = m.flags
            lag = slip_lag(m.flags)
            if lag != 0:
                d["slip_lag"] = lag  # None: no command applied (fail-safe zero)
        if m.kind is Kind.STATUS:
            n = len(STATUS_FIELDS)
            d["fields"] = dict(zip(STATUS_FIELDS, d["values"][:n], strict=False))  # type: ignore[index]
            d["uahat"] = d["values"][n:]  # type: ignore[index]
        if m.kind is Kind.MEAS:
            d["tag"] = verify(m.agent, raw) if verify is not None else "unverified"
        out.append(d)
    return out


def verifier_from(keys: Callable[[int], bytes | None], run_id: str, n_values: int | None = None
                  ) -> Callable[[int, bytes], str]:
    """A verdict function for ``describe``: the run's verifier per agent, keys on demand
    (``keys(agent)`` None: "no key"). Freshness is not judged (a printout, not a controller)."""
    verifiers: dict[int, Verifier | None] = {}

    def verify(agent: int, payload: bytes) -> str:
        if agent not in verifiers:
            key = keys(agent)
            verifiers[agent] = None if key is None else Verifier(key, run_id, agent,
                                                                  NO_FRESHNESS_S, n_values=n_values)
        v = verifiers[agent]
        return "no key" if v is None else v.check(payload)[1]

    return verify


def line(d: dict[str, object]) -> str:
    """One message as one terminal line."""
    if "error" in d:
        return f"{d['key']}: not a message ({d['error']}; {d['bytes']} bytes)"
    vals = d.get("fields") or d["values"]
    if isinstance(vals, dict):
        shown = " ".join(f"{k}={v:.6g}" for k, v in vals.items())
    else:
        shown = "[" + ", ".join(f"{v:.6g}" for v in vals) + "]"  # type: ignore[union-attr]
    extra = "".join(f" {k}={d[k]}" for k in ("tag", "slip_lag") if k in d)
    return f"{d['kind']} agent {d['agent']} seq {d['seq']} t {d['t_sim']:.3f} {shown}{extra}"


@dataclass
class RateMeter:
    """Rate, period jitter and sequence gaps of one key's messages (``hil hz``)."""

    rx_ns: list[int] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    malformed: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, payload: bytes, rx_ns: int) -> None:
        try:
            seqs = [decode(p).seq for p in split(payload)]
        except CodecError:
            with self.lock:
                self.malformed += 1
            return
        with self.lock:
            for s in seqs:
                self.rx_ns.append(rx_ns)
                self.seqs.append(s)

    def summary(self, window_s: float) -> dict[str, object]:
        with self.lock:
            rx, seqs = np.array(self.rx_ns, dtype=np.int64), np.array(self.seqs, dtype=np.int64)
            malformed = self.malformed
        out: dict[str, object] = {"messages": int(rx.size), "window_s": window_s,
                                  "rate_hz": rx.size / window_s if window_s > 0 else None,
                                  "malformed": malformed}
        if rx.size >= 2:
            gaps = np.diff(rx) / 1e6
            out.update(period_ms=float(gaps.mean()), jitter_ms=float(gaps.std()),
                       max_gap_ms=float(gaps.max()))
        if seqs.size:
            s = np.unique(seqs)
            out["seq_gaps"] = int(s[-1] - s[0] + 1 - s.size)
        return out
