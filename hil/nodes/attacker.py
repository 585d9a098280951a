"""The attacker: the actuator network hop u -> u^c of (attack_ip), a man in the middle.

For every controller output u_i on ``agent/i/u`` it computes, at the current scenario time
t, the injection u^a_i(t) of the attack book (the scenario's attacks unless --no-attack,
plus commanded ones), publishes u^c_i = u_i + u^a_i on ``agent/i/uc`` and the true u^a_i on
``truth/i/ua`` (every ``record.truth_every`` messages, a pack every ``record.pack_s``;
only the recorder reads it). It
also applies the actuator link's impairments (``[network.links.actuator]``, or the older
``[network]`` latency_ms / jitter_ms / loss: hil.nodes.link, one seeded link per agent):
a lost u^c still spends its sequence number, so the recorder sees the loss as a gap; a
delayed one is sent by the link's delay-line thread when due (jitter may reorder, the plant
keeps the newest).
The sequence number of u^c_i (and of u^a_i) is that of the u_i it carries (the controller's
tick index), so that an attacker restarted mid-run continues above its predecessor's and
the plant, which keeps only the newest u^c, accepts it at once.

Commands arrive on the queryable ``attacker/cmd`` (see hil.nodes.commands); each query gets
exactly one JSON reply and a bad command an error reply, never a crash. ``{"op": "forge"}``
starts a bounded sensor-forging job instead (hil.nodes.forgery): bad measurements on
``agent/i/meas`` that the controller must refuse, to demonstrate the authentication.
``{"op": "jam"}`` (and the scenario's ``kind = "jam"`` attacks) jams an agent's sensor link
for a window (hil.net.jam): the attacker publishes the agent's windows on ``agent/i/jam``,
which the controller's link layer obeys, and for mode replay puts old measurements on the
medium with the forger's replay, from what it had captured before the window.

Forwarding runs in the Zenoh callback (a few microseconds; a thread hand-over would add
latency to every actuator message); a lock serialises the callbacks of the five u keys, the
command handler and the delay line.
"""

from __future__ import annotations

import copy
import json
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from zenoh.handlers import Callback

from hil.net import keyexpr as kx
from hil.net.codec import CodecError, Kind, Message, decode_expected, encode
from hil.net.jam import JamError, JamWindow, window_of
from hil.net.jam import state as jam_state
from hil.nodes import state
from hil.nodes.base import Node, NodeArgs
from hil.nodes.commands import AttackBook
from hil.nodes.forgery import ForgeError, Forger
from hil.nodes.link import ImpairedLink, spec_for
from hil.nodes.protocol import StartInfo
from hil.scenario.load import Scenario

Array = np.ndarray
#: Old measurements a replay jam puts per second (the forger's default rate).
REPLAY_RATE = 20.0
#: The jam state is put again this often while a window is open or to come: a put made as
#: the run starts can precede the attacker's knowledge of a controller's subscription (a
#: scenario jam was lost that way), and a restarted controller learns it within this.
JAM_REPEAT_S = 0.5


class AttackerNode(Node):
    kind = "attacker"
    zenoh_rt_priority = 15

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        self.book = AttackBook(sc, list(sc.attacks) if args.attack else [])
        self.lock = threading.Lock()
        self.truth_every = sc.cfg.record.truth_every
        self.commands = 0
        self.t0_ns = 0
        self.end_ns = 0
        self.journal: Path | None = None  # accepted start/stop commands (hil.nodes.state)
        self.restored = 0
        needs_y = any(e.spec.when != "time" for e in self.book.entries)
        self.y_last: Array | None = np.zeros((sc.n, sc.p)) if needs_y else None
        #: per agent, the actuator link's impairments (None: forwarded in the callback)
        self.links: list[ImpairedLink | None] = [None] * sc.n
        #: sensor-link jam windows: the scenario's, then commanded ones (hil.net.jam)
        self.jams: list[JamWindow] = list(sc.jams) if args.attack else []
        self.forger = Forger(self.run_id, sc.n, lambda a, b: self.pub_meas[a - 1].put(b))

    def declare(self) -> None:
        n = self.sc.n
        self.pub_uc = [self.publisher(self.key("uc", i)) for i in range(1, n + 1)]
        # sensor forging (hil.nodes.forgery): watch the measurements, put bad ones on
        # command; remote_only so that the attacker never captures its own forgeries
        self.pub_meas = [self.publisher(self.key("meas", i), remote_only=True)
                         for i in range(1, n + 1)]
        self.pub_jam = [self.publisher(self.key("jam", i)) for i in range(1, n + 1)]
        # declared here, not when the first forge job asks: a declaration made while a
        # callback (the command's) waits for the GIL deadlocked the attacker (seen)
        capture = self.forger.capture
        self.subscribe(kx.agents_pattern(self.run_id, "meas"),
                       lambda s: capture(s.payload.to_bytes()))
        rate = self.sc.cfg.tick_hz / self.truth_every
        self.pub_ua = [self.packed(kx.truth_key(self.run_id, i, "ua"), rate)
                       for i in range(1, n + 1)]
        self.subscribe(kx.agents_pattern(self.run_id, "u"), self._on_u)
        if self.y_last is not None:  # condition-triggered attacks watch the outputs
            self.subscribe(kx.agents_pattern(self.run_id, "y"), self._on_y)
        assert self.session is not None
        self._decls.append(self.session.declare_queryable(
            kx.attacker_cmd(self.run_id), Callback(self._on_cmd, indirect=False)))
        for a in range(1, n + 1):
            spec = spec_for(self.sc, "actuator", a)
            if not spec.identity:
                self.links[a - 1] = ImpairedLink(
                    f"actuator/{a}", spec, self.sc.seed, lambda item, _rx: self._send_uc(*item),
                    rt_priority=self.zenoh_rt_priority if self.args.realtime else None)

    def warm_up(self) -> None:
        copy.deepcopy(self.book).inject(0.0, np.zeros((self.sc.n, self.sc.p)))

    def started(self, start: StartInfo) -> None:
        self.t0_ns = start.t0_ns
        self.end_ns = start.end_ns
        self.journal = state.attack_journal(self.run_id, start.t0_ns)
        self._replay_journal()
        self.forger.start()
        for w in self.jams:
            if w.mode == "replay":
                self._replay_for(w)
        threading.Thread(target=self._jam_beacon, name="jam-beacon", daemon=True).start()

    def _jam_beacon(self) -> None:
        """Put every jammed agent's state now and every JAM_REPEAT_S while a window of it
        is open or to come (idle otherwise: a check of the list per period)."""
        while True:
            t = (time.time_ns() - self.t0_ns) / 1e9
            for a in sorted({w.agent for w in self.jams if w.stop_s > t}):
                self.pub_jam[a - 1].put(jam_state(a, self.jams))
            if self.stop.wait(JAM_REPEAT_S):
                return

    def _replay_journal(self) -> None:
        """A restarted attacker takes up the attacks commanded before its crash: each
        accepted start/stop again, at its original scenario time, so every window and
        phase is the same. A line that does not parse is skipped (said once)."""
        try:
            lines = self.journal.read_text().splitlines()
        except OSError:
            return  # the first attacker of the run: nothing to take up
        bad = 0
        with self.lock:
            for line in lines:
                try:
                    entry = json.loads(line)
                    reply = self.book.handle(entry["cmd"].encode(), float(entry["t"]))
                except (ValueError, KeyError, TypeError, AttributeError):
                    reply = {"ok": False}
                bad += not reply.get("ok")
        self.restored = len(lines) - bad
        print(f"{self.name}: took up {self.restored} commanded attack change(s) from "
              f"{self.journal}" + (f"; {bad} unreadable line(s) skipped" if bad else ""),
              flush=True)

    def _log_command(self, payload: bytes, t: float) -> None:
        """Append an accepted start/stop to the journal (one JSON line, flushed)."""
        if self.journal is None:
            return
        try:
            with self.journal.open("a") as f:
                f.write(json.dumps({"t": t, "cmd": payload.decode()}) + "\n")
        except OSError as exc:
            print(f"{self.name}: warning: attack journal {self.journal}: {exc.strerror}",
                  flush=True)

    def _decode(self, sample: zenoh.Sample, kind: Kind, leaf: str) -> Message | None:
        """The message of a sample on ``agent/<i>/<leaf>``, None (counted) if malformed.

        The header's agent must be the key's: the subscription is a wildcard, and a u for
        agent 3 put on agent 1's key would otherwise reach plant 3 from a foreign publisher.
        """
        try:
            msg = decode_expected(sample.payload.to_bytes(), kind, range(1, self.sc.n + 1),
                                  self.sc.p)
        except CodecError:
            msg = None
        if msg is None or not str(sample.key_expr).endswith(f"/{msg.agent}/{leaf}"):
            self.stats.reject("malformed")
            return None
        return msg

    def _on_y(self, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, Kind.Y, "y")
        if msg is not None and self.y_last is not None:
            self.y_last[msg.agent - 1] = msg.values

    def _on_u(self, sample: zenoh.Sample) -> None:
        rx = time.time_ns()
        self.stats.msgs_in += 1
        msg = self._decode(sample, Kind.U, "u")
        if msg is None:
            return
        self.stats.received("u", msg.t_send_ns, rx)
        a = msg.agent
        t = (rx - self.t0_ns) / 1e9
        with self.lock:
            ua = self.book.inject(t, self.y_last)[a - 1]
            seq = msg.seq
            self._truth(a, seq, rx, t, ua)
            uc = msg.values + ua
            link = self.links[a - 1]
            if link is None:
                self._send_uc(a, seq, t, uc)
                return
        # a lost u^c spends its seq: the loss shows as a gap in the recording
        link.arrive((a, seq, t, uc), rx, len(sample.payload))

    def _truth(self, a: int, k: int, rx: int, t: float, ua: Array) -> None:
        if k % self.truth_every == 0:
            self.pub_ua[a - 1].add(encode(Kind.TRUTH_UA, a, k // self.truth_every, rx, t, ua))

    def _send_uc(self, a: int, seq: int, t: float, uc: Array) -> None:
        """Publish u^c (t_send is stamped now: after the emulated delay, if any)."""
        self.pub_uc[a - 1].put(encode(Kind.UC, a, seq, time.time_ns(), t, uc))

    def _on_cmd(self, query: zenoh.Query) -> None:
        """Answer one command; before t0 the scenario time is taken as 0 (an attack started
        then begins at t0) and the reply says ``"started": false``."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        t = (time.time_ns() - self.t0_ns) / 1e9 if self.t0_ns else -1.0
        with self.lock:
            self.commands += 1
            op = _op(payload)
            reply = (self._forge(payload, t) if op == "forge"
                     else self._jam(payload, t) if op == "jam"
                     else self.book.handle(payload, max(t, 0.0)))
            if not reply.get("ok"):
                self.stats.reject("command")  # refused, with its reason in the reply
            elif op in ("start", "stop"):
                self._log_command(payload, max(t, 0.0))
        if op == "list" and reply.get("ok"):
            reply["forgeries"] = self.forger.health()["forge_jobs"]
            reply["jams"] = [w.describe(t) for w in self.jams]
        reply["started"] = t >= 0.0
        query.reply(kx.attacker_cmd(self.run_id), json.dumps(reply).encode())

    def _forge(self, payload: bytes, t: float) -> dict:
        """A forge command: refused before t0 (nothing to capture yet), else a job."""
        try:
            if t < 0.0:
                raise ForgeError("the run has not started: forge once it is live")
            return {"ok": True, **self.forger.command(json.loads(payload)), "t": t}
        except ForgeError as exc:
            return {"ok": False, "error": str(exc), "t": max(t, 0.0)}

    def _jam(self, payload: bytes, t: float) -> dict:
        """A jam command: a window on one agent's sensor link from now (or ``at``),
        published to its controller's link layer; refused before t0."""
        try:
            if t < 0.0:
                raise JamError("the run has not started: jam once it is live")
            cmd = json.loads(payload)
            if not isinstance(cmd, dict):
                raise JamError("a jam command is a JSON object")
            w = window_of(cmd, self.sc.n, t, f"j{len(self.jams) + 1}")
        except (JamError, ValueError, RecursionError) as exc:
            return {"ok": False, "error": str(exc), "t": max(t, 0.0)}
        self.jams.append(w)
        self.pub_jam[w.agent - 1].put(jam_state(w.agent, self.jams))
        if w.mode == "replay":
            self._replay_for(w)
        return {"ok": True, "id": w.id, "jam": w.describe(t), "t": t}

    def _replay_for(self, w: JamWindow) -> None:
        """The old measurements of a replay jam: the forger's replay over the window, of
        what it captured before the window opened (so the jam lets them through)."""
        self.forger.command({"op": "forge", "agent": w.agent, "mode": "replay",
                             "duration": min(w.stop_s - w.start_s, 60.0),
                             "rate": REPLAY_RATE},
                            start_ns=self.t0_ns + round(w.start_s * 1e9), snapshot=True)

    def finish(self) -> None:
        if self.journal is not None and time.time_ns() >= self.end_ns:
            self.journal.unlink(missing_ok=True)  # the run is over: nobody will take it up
            self.journal = None
        self.forger.close()
        for link in self.links:
            if link is not None:
                link.close()

    def health(self) -> dict[str, object]:
        t = (time.time_ns() - self.t0_ns) / 1e9 if self.t0_ns else 0.0
        with self.lock:
            attacks = [self.book.describe(e, t) for e in self.book.entries]
        links = {k.name: k.health() for k in self.links if k is not None}
        lost = sum(sum(k.model.dropped.values()) for k in self.links if k is not None)
        return {"lost": lost, "commands": self.commands, "attacks": attacks, "links": links,
                "jams": [w.describe(t) for w in self.jams],
                "restored_commands": self.restored,
                **self.forger.health()}


def _op(payload: bytes) -> object:
    """The ``op`` of a JSON command, None if it is not one (the book then says why)."""
    try:
        cmd = json.loads(payload)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return cmd.get("op") if isinstance(cmd, dict) else None
