"""Plant i: the agent's true dynamics, stepped at the tick against the wall clock.

Tick k (due at t0 + k dt, measured for lateness): take the actuator values u^c that
arrived (older or malformed ones are dropped and counted), apply the watchdog, publish
y_k = C x_k on ``agent/i/y`` and, every ``record.truth_every`` ticks, x_k on ``truth/i/x``
(a pack every ``record.pack_s``, hil.nodes.packer),
then step x_{k+1} = Ad x_k + Bd u^c (PlantBank: exact zero-order hold over one tick).

The u^c applied over [k, k+1) is the one computed at controller tick k - 1, as in the
simulator and in the observer's model (hil.core.loop: one tick of command delay): a command
is chosen by its sequence number (the controller's tick index), not by when it arrived, so
a plant that wakes late does not apply a command computed after its tick (it waits in
``pending``). When k - 1's command has not arrived, the newest older one applies: that is
a slip: the next y carries FLAG_SLIP and how many ticks older the applied command was (its
LAG, or none applied: fail-safe zero), the gateway sends it at once, and the controller
re-runs its observer and detector with the input the plant really applied (hil.core.history).
A command is held at most ``command_hold_ticks`` (hil.nodes.protocol) after the tick it was
for; after that, and for any command older than that when it comes, the plant applies zero.
So whatever the actuator hop does to sequence numbers, order and timing (it is the
attacker's, docs/design.md, note 16), every input the plant applies is one its controller
knows exactly: a command of its own at most that old, or zero. The controller runs half a
tick after the plant (controller.py), so a slip means a hop took more than half a period.

Watchdog: when no u^c has arrived for ``network.watchdog_s``, the fail-safe
``network.failsafe`` applies ("zero": u^c = 0 until the next actuator message; "hold":
keep the last value); each entry into the fail-safe is counted in health. This is what
keeps a plant safe while its controller or the attacker hop is dead or being restarted: the
plant keeps pacing and publishing y, on u^c = 0 (or held, within the command hold), until
u^c flows again.

A plant restarted mid-run (``network.restart``) joins at the run's current tick index, so
its y sequence continues and its gateway keeps accepting it. Its state carries on: every
plant keeps a checkpoint (tick, x, u^c; taken every 0.1 s, written with its health once a
second, hil.nodes.state.plant_checkpoint), and a restarted one propagates the last
checkpoint exactly over the gap (hil.core.plant.propagate) under the fail-safe input, what
the physical plant would have received with its actuator path down ("zero": u^c = 0;
"hold": the checkpoint's u^c). Without a checkpoint it starts from the scenario's initial
state. The state is then at most about a second of normal operation off.
"""

from __future__ import annotations

import contextlib
import copy
import json
import time
from collections import deque
from pathlib import Path

import numpy as np

from hil.core.actuator import ActuatorPolicy, pending_ticks
from hil.core.plant import propagate
from hil.files import write_atomic
from hil.net import keyexpr as kx
from hil.net.codec import CodecError, Kind, decode_expected, encode, slip_flags
from hil.nodes import state
from hil.nodes.base import Node, NodeArgs
from hil.nodes.protocol import StartInfo, command_hold_ticks
from hil.scenario import assemble
from hil.scenario.load import Scenario

Array = np.ndarray


class PlantNode(Node):
    kind = "plant"
    paced = True
    spin_us = 60.0
    rt_priority = 30

    def __init__(self, args: NodeArgs, sc: Scenario) -> None:
        super().__init__(args, sc)
        self.bank = assemble.plants(sc, [self.i0])
        #: the plant's sensor: the y it publishes is its reading (hil.core.noise)
        self.sensor = assemble.sensors(sc, [self.i0])[0]
        self.m = sc.models[self.i0].m
        net = sc.cfg.network
        #: which command applies at each tick, and the slips it reports (hil.core.actuator)
        self.policy = ActuatorPolicy(sc.p, command_hold_ticks(net.watchdog_s, sc.cfg.tick_hz),
                                     pending_ticks(sc.cfg.tick_hz))
        self.uc = self.policy.uc.reshape(1, -1)  # a view: the policy updates it in place
        self.inbox: deque[tuple[bytes, int]] = deque()
        self.watchdog_ns = round(net.watchdog_s * 1e9)
        self.failsafe = net.failsafe
        self.in_failsafe = False
        self.failsafe_entries = 0
        self.last_uc_ns = 0
        self.truth_every = sc.cfg.record.truth_every
        self.ckpt_every = max(1, round(0.1 * sc.cfg.tick_hz))
        self.ckpt_path: Path | None = None
        self._ckpt: dict | None = None  # the newest checkpoint, written by the health thread
        self._resume: dict | None = None  # a restarted plant's checkpoint, taken up at tick 1
        self.resumed_gap_s: float | None = None
        self.end_ns = 0

    def declare(self) -> None:
        self.pub_y = self.publisher(self.key("y"))
        self.pub_x = self.packed(kx.truth_key(self.run_id, self.agent, "x"),
                                 self.sc.cfg.tick_hz / self.truth_every)
        inbox = self.inbox
        self.subscribe(self.key("uc"),
                       lambda s: inbox.append((s.payload.to_bytes(), time.time_ns())))

    def warm_up(self) -> None:
        bank = copy.deepcopy(self.bank)
        encode(Kind.Y, self.agent, 0, 0, 0.0, bank.output()[0])
        bank.step(self.uc)

    def started(self, start: StartInfo) -> None:
        # the watchdog counts from t0, or from now for a plant restarted mid-run (it must
        # give the actuator path a watchdog period before it declares it dead)
        self.last_uc_ns = max(start.t0_ns, time.time_ns())
        self.end_ns = start.end_ns
        self.ckpt_path = state.plant_checkpoint(self.run_id, start.t0_ns, self.agent)
        try:
            self._resume = json.loads(self.ckpt_path.read_text())
        except (OSError, ValueError):
            self._resume = None  # the run's first plant process (or an unreadable file)

    def resume(self, k: int) -> None:
        """Carry the checkpoint's state over to tick k (see the module docstring)."""
        c, self._resume = self._resume, None
        try:
            kc, x, uc = int(c["k"]), np.asarray(c["x"], float), np.asarray(c["uc"], float)
        except (KeyError, TypeError, ValueError):
            return
        if kc > k or x.shape != (self.m,) or uc.shape != (self.sc.p,):
            return
        u = uc if self.failsafe == "hold" else np.zeros(self.sc.p)
        gap = (k - kc) / self.sc.cfg.tick_hz
        self.bank.x[0, : self.m] = propagate(self.sc.models[self.i0], x, u, gap)
        self.resumed_gap_s = gap
        print(f"{self.name}: carried its state on from tick {kc} over {gap:.3f} s "
              f"(fail-safe {self.failsafe})", flush=True)

    def _take_uc(self, due: int) -> None:
        """Drain the actuator inbox into the policy, then take the newest command of a tick
        up to ``due`` (see the module docstring)."""
        pol = self.policy
        while self.inbox:
            payload, rx = self.inbox.popleft()
            self.stats.msgs_in += 1
            try:
                msg = decode_expected(payload, Kind.UC, self.agent, self.sc.p)
            except CodecError:
                self.stats.reject("malformed")
                continue
            self.stats.received("uc", msg.t_send_ns, rx)
            why = pol.offer(msg.seq, msg.values)
            if why == "stale":
                self.stats.reject("stale")  # overtaken by a newer value (jitter), or again
                continue
            if why is not None:
                self.stats.reject(why)
            self.last_uc_ns = rx
            self.in_failsafe = False
        if not pol.take(due):
            self.stats.reject("expired")  # older than the hold when it came

    def _watchdog(self, now_ns: int) -> None:
        if not self.in_failsafe and now_ns - self.last_uc_ns > self.watchdog_ns:
            self.in_failsafe = True
            self.failsafe_entries += 1
            if self.failsafe == "zero":
                self.uc[:] = 0.0

    def tick(self, k: int, t: float) -> None:
        if self._resume is not None:
            self.resume(k)
        if k % self.ckpt_every == 0:
            self._ckpt = {"k": k, "x": self.bank.x[0, : self.m].tolist(),
                          "uc": self.uc[0].tolist()}
        self._take_uc(k - 1)
        now = time.time_ns()
        self._watchdog(now)
        bank = self.bank
        # y_k says whether the input applied over the tick that ends now was the command
        # the controller's observer assumed (k - 2's), and if not which (hil.core.actuator)
        slip, lag = self.policy.tick(k, self.in_failsafe and self.failsafe == "zero")
        flags = slip_flags(lag) if slip else 0
        self.pub_y.put(encode(Kind.Y, self.agent, k, now, t,
                              self.sensor.read(k, bank.output()[0]), flags))
        if k % self.truth_every == 0:
            self.pub_x.add(encode(Kind.TRUTH_X, self.agent, k // self.truth_every, now, t,
                                  bank.x[0, : self.m]))
        bank.step(self.uc)

    def _write_checkpoint(self) -> None:
        c, path = self._ckpt, self.ckpt_path
        if c is None or path is None:
            return
        with contextlib.suppress(OSError):  # no runtime dir (a hand-made layout): a
            write_atomic(path, json.dumps(c))  # restart then starts from x0

    def finish(self) -> None:
        if self.ckpt_path is not None and time.time_ns() >= self.end_ns:
            self.ckpt_path.unlink(missing_ok=True)  # the run is over
            self.ckpt_path = None  # and the final health must not write it again

    def health(self) -> dict[str, object]:
        self._write_checkpoint()  # the health thread, once a second: off the tick path
        return {"slips": self.policy.slips, "failsafe": self.failsafe,
                "hold_expired": self.policy.expired,
                "failsafe_entries": self.failsafe_entries, "in_failsafe": self.in_failsafe,
                "resumed_gap_s": self.resumed_gap_s}
