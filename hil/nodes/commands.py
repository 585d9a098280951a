"""The attacker's book of attacks and its command language (``attacker/cmd``, JSON).

Every attack has an id: ``s1, s2, ...`` for the scenario's own attacks (in file order),
``c1, c2, ...`` for commanded ones. Commands (the JSON payload of a Zenoh query on
``hil/<run>/attacker/cmd``; the reply is one JSON object with ``"ok"``, and ``"error"``
when ``ok`` is false):

    {"op": "start", "agent": 4, "kind": "sine", "amplitude": 15, "frequency": 2,
     "duration": 3}
        optional: "omega" (rad/s, instead of "frequency" in Hz), "phase" (rad), "offset",
        "slope" (ramp), "rate" (decaying), "hold" (random, s), "seed" (random),
        "at" (scenario time s of the onset; default now; never in the past),
        "duration" (s; default until stopped). Reply: {"ok": true, "id": "c1",
        "attack": {...}, "t": now}.
    {"op": "stop", "id": "c1"} | {"op": "stop", "agent": 4} | {"op": "stop", "all": true}
        ends the matching attacks now (scenario ones too). Reply: {"ok": true,
        "stopped": ["c1"], "t": now}.
    {"op": "list"}
        Reply: {"ok": true, "t": now, "attacks": [{"id", "source", "agent", "kind",
        "amplitude", "omega", "frequency", "phase", "offset", "start_s", "stop_s", "active"}]}.

Attack kinds and their signals are hil.core.attacks (the simulator's); the book only keeps
the list and rebuilds the AttackSchedule (assemble.schedule) when it changes, carrying over
the onsets of condition-triggered attacks that have fired.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np

from hil.core.attacks import KINDS, AttackSchedule, AttackSpec
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray

START_FIELDS = {"op", "agent", "kind", "amplitude", "frequency", "omega", "phase", "offset",
                "slope", "rate", "hold", "seed", "at", "duration"}
#: Largest |value| of a level or rate field. Finite is not enough: a frequency of 1e308 Hz
#: makes omega infinite and a ramp of slope 1e308 overflows, and the attacker would then put
#: NaN or inf on u^c, which the plant refuses: the "attack" would silently become a loss of
#: the actuator link. Within this bound every injection stays finite for any run length.
MAX_MAGNITUDE = 1e9
#: Shortest hold of a random attack: (t - onset) / hold must stay a finite slot number.
MIN_HOLD_S = 1e-6
MAX_SEED = 2**63 - 1


class CommandError(ValueError):
    """A command the attacker refuses; the message is sent back as the reply's error."""


@dataclass
class Entry:
    id: str
    source: str
    spec: AttackSpec


def _number(cmd: dict, name: str, default: float, positive: bool = False,
            bounded: bool = True) -> float:
    """A numeric field; ``bounded``: at most MAX_MAGNITUDE in absolute value."""
    v = cmd.get(name, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise CommandError(f"{name} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise CommandError(f"{name} must be positive, got {v!r}")
    if bounded and abs(v) > MAX_MAGNITUDE:
        raise CommandError(f"{name} must be at most {MAX_MAGNITUDE:g} in size, got {v!r}")
    return float(v)


class AttackBook:
    """The attacks of a run (scenario + commanded) and the schedule that injects them."""

    def __init__(self, sc: Scenario, scenario_attacks: list[AttackSpec]) -> None:
        self.sc = sc
        self.entries = [Entry(f"s{k + 1}", "scenario", a) for k, a in enumerate(scenario_attacks)]
        self._commanded = 0
        self.schedule: AttackSchedule = assemble.schedule(sc, [e.spec for e in self.entries])

    def inject(self, t: float, y: Array | None = None) -> Array:
        """u^a of every agent at scenario time t, shape (n, p)."""
        return self.schedule.inject(t, y)

    def _rebuild(self) -> None:
        old = dict(zip([e.id for e in self.entries], self.schedule.onset, strict=False))
        new = assemble.schedule(self.sc, [e.spec for e in self.entries])
        for k, e in enumerate(self.entries):
            if e.spec.when != "time" and old.get(e.id) is not None:
                new.onset[k] = old[e.id]
        self.schedule = new

    def handle(self, payload: bytes, t: float) -> dict:
        """Execute one command (JSON bytes) at scenario time t; never raises."""
        try:
            cmd = json.loads(payload) if payload else None
            if not isinstance(cmd, dict):
                raise CommandError('a command is a JSON object such as {"op": "list"}')
            op = cmd.get("op")
            if op == "start":
                out = self.start(cmd, t)
            elif op == "stop":
                out = self.stop(cmd, t)
            elif op == "list":
                out = {"attacks": [self.describe(e, t) for e in self.entries]}
            else:
                raise CommandError(f"unknown op {op!r}: use start, stop or list")
        except (CommandError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            return {"ok": False, "error": str(exc), "t": t}
        except RecursionError:  # json.loads of deeply nested arrays: hostile, not a bug
            return {"ok": False, "error": "a command nested too deeply to parse", "t": t}
        return {"ok": True, **out, "t": t}

    def start(self, cmd: dict, t: float) -> dict:
        unknown = sorted(set(cmd) - START_FIELDS)
        if unknown:
            raise CommandError(f"unknown field {unknown[0]!r} in start")
        n = self.sc.n
        agent = cmd.get("agent")
        if isinstance(agent, bool) or not isinstance(agent, int) or not 1 <= agent <= n:
            raise CommandError(f"agent must be an integer 1..{n}, got {agent!r}")
        kind = cmd.get("kind", "sine")
        if kind not in KINDS:
            raise CommandError(f"unknown kind {kind!r}: use one of {', '.join(KINDS)}")
        if "frequency" in cmd and "omega" in cmd:
            raise CommandError("give frequency (Hz) or omega (rad/s), not both")
        omega = (2 * math.pi * _number(cmd, "frequency", 1.0) if "frequency" in cmd
                 else _number(cmd, "omega", 2 * math.pi))
        at = max(_number(cmd, "at", t, bounded=False), t)
        duration = _number(cmd, "duration", math.inf, positive=True, bounded=False) \
            if "duration" in cmd else math.inf
        seed = cmd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise CommandError(f"seed must be an integer 0..{MAX_SEED}, got {seed!r}")
        hold = _number(cmd, "hold", 0.1, positive=True)
        if hold < MIN_HOLD_S:
            raise CommandError(f"hold must be at least {MIN_HOLD_S:g} s, got {hold!r}")
        spec = AttackSpec(agent=agent - 1, kind=kind, amplitude=_number(cmd, "amplitude", 10.0),
                          omega=omega, phase=_number(cmd, "phase", 0.0),
                          offset=_number(cmd, "offset", 0.0), slope=_number(cmd, "slope", 1.0),
                          rate=_number(cmd, "rate", 1.0, positive=True),
                          hold=hold, seed=seed,
                          start=at, stop=at + duration)
        self._commanded += 1
        entry = Entry(f"c{self._commanded}", "command", spec)
        self.entries.append(entry)
        self._rebuild()
        return {"id": entry.id, "attack": self.describe(entry, t)}

    def stop(self, cmd: dict, t: float) -> dict:
        if "id" in cmd:
            chosen = [e for e in self.entries if e.id == cmd["id"]]
            if not chosen:
                raise CommandError(f"no attack with id {cmd['id']!r} (see: list)")
        elif "agent" in cmd:
            chosen = [e for e in self.entries if e.spec.agent + 1 == cmd["agent"]]
        elif cmd.get("all") is True:
            chosen = list(self.entries)
        else:
            raise CommandError('stop needs "id", "agent" or "all": true')
        stopped = []
        for e in chosen:
            if self._end(e, t):
                stopped.append(e.id)
        self._rebuild()
        return {"stopped": stopped}

    def _end(self, e: Entry, t: float) -> bool:
        """End attack e at t; False if it was already over."""
        s = e.spec
        window = self.schedule.window(self.entries.index(e))
        if s.when == "time":
            if s.stop <= t:
                return False
            e.spec = replace(s, stop=max(s.start, t))
            return True
        if window is not None and window[1] <= t:
            return False
        onset = window[0] if window is not None else None
        # never fired: make it fire never (start in the infinite future is refused by
        # AttackSpec, so give it an empty duration instead); fired: cut its duration.
        e.spec = replace(s, duration=max(t - onset, 0.0) if onset is not None else 0.0)
        return True

    def describe(self, e: Entry, t: float) -> dict:
        s = e.spec
        k = self.entries.index(e)
        w = self.schedule.window(k)
        start, stop = (w if w is not None else (s.start, None))
        return {"id": e.id, "source": e.source, "agent": s.agent + 1, "kind": s.kind,
                "amplitude": s.amplitude, "omega": s.omega, "frequency": s.omega / (2 * math.pi),
                "phase": s.phase, "offset": s.offset, "when": s.when,
                "start_s": start, "stop_s": stop if stop is not None and math.isfinite(stop)
                else None, "active": w is not None and w[0] <= t < w[1]}
