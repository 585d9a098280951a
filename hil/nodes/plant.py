"""Plant i: the agent's true dynamics, stepped at the tick against the wall clock.

Tick k (due at t0 + k dt, measured for lateness): take the newest actuator value u^c that
arrived (older or malformed ones are dropped and counted), apply the watchdog, publish
y_k = C x_k on ``agent/i/y`` and, every ``record.truth_every`` ticks, x_k on ``truth/i/x``,
then step x_{k+1} = Ad x_k + Bd u^c (PlantBank: exact zero-order hold over one tick). The
u^c applied over [k, k+1) is the last one received before tick k; in the simulator it is
the one computed from y_k itself, so the networked loop has one more tick of delay plus the
hop latencies (the controller runs half a tick after the plant, see controller.py).

Watchdog: when no u^c has arrived for ``network.watchdog_s``, the fail-safe
``network.failsafe`` applies ("zero": u^c = 0 until the next actuator message; "hold":
keep the last value); each entry into the fail-safe is counted in health. This is what
keeps a plant safe while its controller or the attacker hop is dead or being restarted: the
plant keeps pacing and publishing y, on u^c = 0 (or held), until u^c flows again.

A plant restarted mid-run (``network.restart``) starts from the scenario's initial state
(its state died with the process) at the run's current tick index, so its y sequence
continues and its gateway keeps accepting it.
"""

from __future__ import annotations

import copy
import time
from collections import deque

import numpy as np

from hil.net import keyexpr as kx
from hil.net.codec import CodecError, Kind, decode, encode
from hil.nodes.base import Node, NodeArgs
from hil.nodes.protocol import StartInfo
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
        self.m = sc.models[self.i0].m
        self.uc = np.zeros((1, sc.p))
        self.uc_seq = -1
        self.inbox: deque[tuple[bytes, int]] = deque()
        net = sc.cfg.network
        self.watchdog_ns = round(net.watchdog_s * 1e9)
        self.failsafe = net.failsafe
        self.in_failsafe = False
        self.failsafe_entries = 0
        self.last_uc_ns = 0
        self.truth_every = sc.cfg.record.truth_every

    def declare(self) -> None:
        self.pub_y = self.publisher(self.key("y"))
        self.pub_x = self.publisher(kx.truth_key(self.run_id, self.agent, "x"))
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

    def _take_uc(self) -> None:
        """Drain the actuator inbox, keeping the newest well-formed value."""
        while self.inbox:
            payload, rx = self.inbox.popleft()
            self.stats.msgs_in += 1
            try:
                msg = decode(payload)
            except CodecError:
                self.stats.reject("malformed")
                continue
            if msg.kind is not Kind.UC or msg.agent != self.agent or msg.values.size != self.sc.p:
                self.stats.reject("malformed")
                continue
            self.stats.received("uc", msg.t_send_ns, rx)
            if msg.seq <= self.uc_seq:
                self.stats.reject("stale")  # overtaken by a newer value (jitter)
                continue
            self.uc_seq = msg.seq
            self.uc[0] = msg.values
            self.last_uc_ns = rx
            self.in_failsafe = False

    def _watchdog(self, now_ns: int) -> None:
        if not self.in_failsafe and now_ns - self.last_uc_ns > self.watchdog_ns:
            self.in_failsafe = True
            self.failsafe_entries += 1
            if self.failsafe == "zero":
                self.uc[:] = 0.0

    def tick(self, k: int, t: float) -> None:
        self._take_uc()
        now = time.time_ns()
        self._watchdog(now)
        bank = self.bank
        self.pub_y.put(encode(Kind.Y, self.agent, k, now, t, bank.output()[0]))
        if k % self.truth_every == 0:
            self.pub_x.put(encode(Kind.TRUTH_X, self.agent, k // self.truth_every, now, t,
                                  bank.x[0, : self.m]))
        bank.step(self.uc)

    def health(self) -> dict[str, object]:
        return {"failsafe": self.failsafe, "failsafe_entries": self.failsafe_entries,
                "in_failsafe": self.in_failsafe}
