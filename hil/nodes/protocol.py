"""What nodes and the supervisor agree on: node names, the start message, health documents.

Start message (JSON on ``hil/<run>/control/start``), sent by the supervisor once every node
is live and repeated (every 0.5 s) for the whole run, so that a late subscription, and a
node restarted mid-run, still get it; a node takes the first one it sees. A node that
starts after t0 joins at the run's current tick index (hil.nodes.base.first_tick)::

    {"run_id": "r1", "t0_ns": 1765591200123456789, "duration_s": 10.0, "tick_hz": 1000.0,
     "scenario": "paper_case_a", "digest": "<sha256 of the scenario file, 16 hex>",
     "attack": true, "defense": true, "nodes": ["plant-1", ...]}

``t0_ns`` is a wall-clock time (ns since the epoch) slightly in the future; every node's
scenario time is ``(now_ns - t0_ns) / 1e9`` and every scenario time (attack windows, the
duration) counts from it. A node refuses a start whose digest or tick rate differs from its
own scenario file (hosts with different copies of the scenario would silently disagree).

Health (JSON on ``hil/<run>/node/<name>/health``, about once a second and once more with
``"final": true`` when the node stops): ``node``, ``kind``, ``agent``, ``t`` (scenario s),
``ticks``, ``lateness`` (``n``, ``p50_us``, ``p99_us``, ``max_us``), ``deadline_misses``,
``msgs_in``, ``msgs_out``, ``rejected`` (reason -> count), ``rx_latency`` (input key ->
the same percentile summary, send to receive), plus per-kind fields.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from dataclasses import asdict, dataclass, field

#: Process kinds in start order (the recorder first, so that it sees every message).
KINDS = ("recorder", "plant", "gateway", "controller", "attacker")
PER_AGENT = ("plant", "gateway", "controller")


def node_name(kind: str, agent: int | None = None) -> str:
    """``plant-3`` for per-agent kinds, ``attacker`` / ``recorder`` otherwise."""
    if kind in PER_AGENT:
        if agent is None:
            raise ValueError(f"a {kind} node needs --agent")
        return f"{kind}-{agent}"
    return kind


def scenario_digest(text: str) -> str:
    """A short fingerprint of a scenario file's text."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StartInfo:
    """The facts every node of a run starts from."""

    run_id: str
    t0_ns: int
    duration_s: float
    tick_hz: float
    scenario: str
    digest: str
    attack: bool = True
    defense: bool = True
    nodes: list[str] = field(default_factory=list)

    @property
    def end_ns(self) -> int:
        """Wall-clock ns at which the run's duration is over."""
        return self.t0_ns + round(self.duration_s * 1e9)

    def to_json(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @classmethod
    def from_json(cls, payload: bytes) -> StartInfo:
        """Parse a start message; a malformed one is a ValueError saying what is wrong."""
        try:
            d = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"start message is not JSON ({exc})") from None
        except RecursionError:
            raise ValueError("start message is nested too deeply to parse") from None
        if not isinstance(d, dict):
            raise ValueError("start message is not a JSON object")
        try:
            info = cls(run_id=str(d["run_id"]), t0_ns=int(d["t0_ns"]),
                       duration_s=float(d["duration_s"]), tick_hz=float(d["tick_hz"]),
                       scenario=str(d["scenario"]), digest=str(d["digest"]),
                       attack=bool(d.get("attack", True)), defense=bool(d.get("defense", True)),
                       nodes=[str(n) for n in d.get("nodes", [])])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"start message field missing or invalid ({exc})") from None
        if not (math.isfinite(info.duration_s) and info.duration_s > 0):
            raise ValueError(f"start message duration {info.duration_s} is not positive")
        return info


def command_hold_ticks(watchdog_s: float, tick_hz: float) -> int:
    """The plant's bound on a held command: it applies a command at most this many ticks
    after the one it was computed for, then the fail-safe zero (hil.nodes.plant). So every
    input a plant can apply is one its controller knows: a command of its own at most this
    old, or zero. The watchdog's period, and at most 253 ticks, the largest lag a slip's
    flags can name (hil.net.codec.LAG_OLDER - 1)."""
    return max(1, min(253, round(watchdog_s * tick_hz)))


def heartbeat_ticks(heartbeat_s: float, tick_hz: float) -> int:
    """A gateway's heartbeat period in plant samples (network.heartbeat_s), at least one."""
    return max(1, round(heartbeat_s * tick_hz))


def sent_log_len(freshness_s: float, tick_hz: float) -> int:
    """How many of its measurements a gateway keeps to put again on request: twice a
    freshness window's ticks (at most one a tick; older ones the verifier refuses anyway)."""
    return max(16, round(2 * freshness_s * tick_hz))


#: The attachment of a measurement a gateway puts again on a controller's request (a copy
#: of one it sent: the controller takes it if the first never came, and counts it else).
AGAIN = b"hil-again"
#: Sequence numbers one request may ask for (a larger request is cut to its first ones).
NACK_MAX = 16
_NACK = struct.Struct("<H")


def encode_nack(seqs: list[int]) -> bytes:
    """A controller's request for the measurements ``seqs`` again (``agent/<i>/nack``):
    a little-endian u16 count, then that many u64 sequence numbers."""
    seqs = seqs[:NACK_MAX]
    return _NACK.pack(len(seqs)) + struct.pack(f"<{len(seqs)}Q", *seqs)


def decode_nack(payload: bytes) -> list[int]:
    """The sequence numbers of a request; ValueError names what is wrong with it."""
    if len(payload) < _NACK.size:
        raise ValueError(f"a nack of {len(payload)} bytes has no count")
    (n,) = _NACK.unpack_from(payload)
    if n > NACK_MAX or len(payload) != _NACK.size + 8 * n:
        raise ValueError(f"a nack of {len(payload)} bytes does not hold its {n} numbers")
    return list(struct.unpack_from(f"<{n}Q", payload, _NACK.size))
