"""The sensor-link jammer: windows in which the medium drops, delays or replaces an agent's
measurements. Pure: no I/O, no clock.

The attacker node owns the jam book (``hil attack jam``, the scenario's ``kind = "jam"``
attacks) and publishes each agent's windows as one JSON state document on
``agent/<i>/jam`` whenever they change; the receiving end of that agent's sensor link (the
controller's link layer, hil.nodes.link) obeys it: a jammer acts on the medium, which in
this emulation is the receiver's link layer. A window's modes:

    drop     every measurement that arrives in the window is lost
    delay    every measurement that arrives in the window is held ``delay_ms`` more
    replay   the authentic measurements sent in the window are lost and the attacker
             replays old ones (sent before the window, hil.nodes.forgery's replay): only
             those reach the controller, which refuses them (``rejected_replay``)

The state document: ``{"agent": 2, "windows": [{"id": "j1", "mode": "drop",
"start_s": 3.0, "stop_s": 4.0, "delay_ms": 0.0}, ...]}`` (scenario seconds).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

MODES = ("drop", "delay", "replay")
JAM_FIELDS = {"op", "agent", "mode", "delay_ms", "duration", "at"}
#: A jam is bounded like a forge job: a forgotten command cannot cut a sensor off for good.
MAX_DURATION_S = 60.0
MAX_DELAY_MS = 10_000.0


class JamError(ValueError):
    """A jam command or state document that is refused (its message is the reply)."""


@dataclass(frozen=True)
class JamWindow:
    id: str
    agent: int
    mode: str
    start_s: float
    stop_s: float
    delay_ms: float = 0.0

    def covers(self, t: float) -> bool:
        return self.start_s <= t < self.stop_s

    def describe(self, t: float) -> dict[str, object]:
        return {**asdict(self), "active": self.covers(t)}


def _positive(cmd: dict, name: str, default: float, most: float) -> float:
    v = cmd.get(name, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= most:
        raise JamError(f"{name} must be a number in (0, {most:g}], got {v!r}")
    return float(v)


def window_of(cmd: dict, n: int, t: float, ident: str) -> JamWindow:
    """The window a jam command asks for at scenario time t (JamError if refused)."""
    unknown = sorted(set(cmd) - JAM_FIELDS)
    if unknown:
        raise JamError(f"unknown field {unknown[0]!r} in jam")
    agent = cmd.get("agent")
    if isinstance(agent, bool) or not isinstance(agent, int) or not 1 <= agent <= n:
        raise JamError(f"agent must be an integer 1..{n}, got {agent!r}")
    mode = cmd.get("mode", "drop")
    if mode not in MODES:
        raise JamError(f"unknown jam mode {mode!r}: use one of {', '.join(MODES)}")
    delay = _positive(cmd, "delay_ms", 50.0, MAX_DELAY_MS) if mode == "delay" else 0.0
    if mode != "delay" and "delay_ms" in cmd:
        raise JamError("delay_ms goes with mode delay only")
    duration = _positive(cmd, "duration", 1.0, MAX_DURATION_S)
    at = cmd.get("at", t)
    if isinstance(at, bool) or not isinstance(at, int | float) or not math.isfinite(at):
        raise JamError(f"at must be a finite number of scenario seconds, got {at!r}")
    start = max(float(at), t)
    return JamWindow(ident, agent, mode, start, start + duration, delay)


def state(agent: int, windows: list[JamWindow]) -> bytes:
    """The state document of one agent's windows."""
    return json.dumps({"agent": agent, "windows": [asdict(w) for w in windows
                                                   if w.agent == agent]}).encode()


def parse_state(payload: bytes, agent: int) -> tuple[JamWindow, ...]:
    """The windows of a state document for ``agent`` (JamError if it is not one)."""
    try:
        doc = json.loads(payload)
        if doc["agent"] != agent:
            raise JamError(f"a jam state for agent {doc['agent']}, not {agent}")
        out = tuple(JamWindow(str(w["id"]), agent, str(w["mode"]), float(w["start_s"]),
                              float(w["stop_s"]), float(w.get("delay_ms", 0.0)))
                    for w in doc["windows"])
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        raise JamError(f"not a jam state document: {exc}") from None
    if any(w.mode not in MODES or not w.start_s < w.stop_s for w in out):
        raise JamError("a jam window with an unknown mode or an empty span")
    return out


@dataclass
class JamGate:
    """The receiver's side: what the windows do to a measurement arriving at scenario
    time ``t`` that was sent at scenario time ``t_send`` (both from the message and the
    receiver's clock). Counters per mode: messages the jam dropped or delayed."""

    windows: tuple[JamWindow, ...] = ()
    dropped: int = 0
    delayed: int = 0

    def active(self, t: float) -> JamWindow | None:
        return next((w for w in self.windows if w.covers(t)), None)

    def extra_ns(self, t: float, t_send: float) -> int | None:
        """Added delay (ns) for the message; None: the jam drops it."""
        w = self.active(t)
        if w is None:
            return 0
        if w.mode == "delay":
            self.delayed += 1
            return round(w.delay_ms * 1e6)
        if w.mode == "replay" and t_send < w.start_s:
            return 0  # an old message on the medium: the attacker's replay passes
        self.dropped += 1
        return None
