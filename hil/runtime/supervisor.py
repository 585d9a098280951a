"""The supervisor of a networked run: router, nodes, start, progress, stop, summary.

``Supervisor.run`` is the sequence of a run, over parts with one job each:

1. warm the kernel cache once if it is cold (hil.nodes.warm): in the fork server, or
   here without one;
2. secrets: the key files, the run's health key (its nodes sign their health with it,
   the watch ignores documents that do not verify), and a ``--secure``/``--tls`` run's
   router credentials (hil.runtime.credentials);
3. endpoint: ``--connect EP`` joins an existing router; otherwise the run's own router
   listens on ``--listen EP`` or on a free loopback port (hil.runtime.router);
4. the liveness watch: node liveliness tokens and health documents (hil.runtime.liveness);
5. nodes: one process each (hil.runtime.procs), forked from the run's fork server when
   one is given (hil.runtime.forkserver, which ``hil run`` launches before its own imports
   so that they overlap; Linux only), else a fresh interpreter each; logs in
   ``DIR/logs/<name>.log``;
6. start: every node declares ``node/<name>/alive`` once its subscriptions exist; the
   supervisor waits for all of them (the whole scenario's, when it leads), then sends the
   start message, repeated for the whole run (hil.runtime.start);
7. monitor: progress from health documents until the local nodes finish their duration;
   a node that dies, ends early or freezes is restarted or fails the run
   (hil.runtime.restarts); SIGINT/SIGTERM stop everything cleanly (exit 130);
8. drain: the recorder (last, so that it has every message) writes its backlog
   (hil.runtime.drain); then everything is stopped: every child is reaped, and killed if
   it does not stop within a grace period, so no process outlives the run.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

import zenoh
from rich.console import Console

from hil import IMPORTED_NS
from hil.errors import UserError
from hil.net.healthauth import KEY_ENV, HealthVerifier
from hil.net.session import free_port, make_config, tcp_endpoint
from hil.nodes.options import NodeArgs
from hil.nodes.protocol import StartInfo, scenario_digest
from hil.nodes.warm import WARM_KINDS, warm_if_cold
from hil.runtime import runfile
from hil.runtime.control import zenoh_reason
from hil.runtime.credentials import RunCredentials
from hil.runtime.drain import drain_recorder
from hil.runtime.failure import InterruptedRunError, RunFailedError
from hil.runtime.forkserver import (
    NODE_MODULE,
    ForkServer,
    ForkServerError,
    become_subreaper,
)
from hil.runtime.liveness import LivenessWatch
from hil.runtime.plan import NodeSpec, plan
from hil.runtime.procs import POLL_S, Child, stop_all
from hil.runtime.progress import Progress
from hil.runtime.restarts import END_MARGIN_S, RestartPolicy
from hil.runtime.router import local_endpoint, start_router
from hil.runtime.start import StartProtocol
from hil.scenario.load import Scenario


@dataclass
class RunConfig:
    sc: Scenario
    out_dir: Path
    duration: float
    run_id: str
    kinds: tuple[str, ...]
    attack: bool = True
    defense: bool = True
    listen: str | None = None
    connect: tuple[str, ...] = ()
    keys: str | None = None
    lead_s: float = 1.0
    live_timeout_s: float = 90.0
    tick_hz: float | None = None
    spin_us: float | None = None
    realtime: bool = False
    lowlatency: bool = False
    mode: str = "peer"
    #: Authenticate every process and enforce the ACL of hil.net.acl on the router.
    secure: bool = False
    #: TLS directory (hil.net.tls): the router listens on tls/..., clients verify it.
    tls: str | None = None
    #: HOST:PORT of the recorder's live view over the Foxglove WebSocket protocol.
    foxglove: str | None = None

    @property
    def leader(self) -> bool:
        """The host running the recorder sends the start and writes the summary."""
        return "recorder" in self.kinds


@dataclass
class RunOutcome:
    exit_code: int
    endpoint: str
    start: StartInfo | None
    health: dict[str, dict]
    recording: Path | None
    message: str = ""
    interrupted: bool = False
    pids: list[int] = field(default_factory=list)
    #: node -> how many times it was restarted (only restarted nodes).
    restarts: dict[str, int] = field(default_factory=dict)
    #: node -> the last health document of each of its earlier (dead) processes.
    previous_health: dict[str, list[dict]] = field(default_factory=dict)
    #: from ``hil run``'s launch to the run's t0 (s): imports, designs, sessions, liveliness
    startup_s: float | None = None
    #: whether the run's health was signed (the supervisor held a health key)
    health_signed: bool = False
    #: node -> health documents that failed authentication (ignored)
    forged_health: dict[str, int] = field(default_factory=dict)


class StartupPhases:
    """Where a run's start-up went: the seconds between successive marks from launch."""

    def __init__(self, launched_ns: int) -> None:
        self._last = launched_ns
        self.phases: list[tuple[str, float]] = []

    def mark(self, what: str, at_ns: int | None = None) -> None:
        now = time.time_ns() if at_ns is None else at_ns
        self.phases.append((what, (now - self._last) / 1e9))
        self._last = now

    def __str__(self) -> str:
        return ", ".join(f"{what} {s:.1f} s" for what, s in self.phases)


class Supervisor:
    def __init__(self, cfg: RunConfig, console: Console,
                 forker: ForkServer | None = None) -> None:
        """``forker``: the run's fork server if already launched
        (hil.runtime.forkserver.launch_fork_server), closed with the run."""
        self.cfg = cfg
        self.console = console
        self.children: list[Child] = []
        self.router: Child | None = None
        self.session: zenoh.Session | None = None
        self.watch = LivenessWatch()
        self.creds = RunCredentials(cfg.run_id, cfg.sc.n, cfg.kinds, console)
        self.restarts = RestartPolicy(cfg.sc.cfg.network, cfg.live_timeout_s, self.watch,
                                      self._say)
        self.starter: StartProtocol | None = None
        self.start: StartInfo | None = None
        self._prog: Progress | None = None
        self._stop = threading.Event()
        self._runfile: Path | None = None
        self._decls: list[object] = []
        self.log_dir = cfg.out_dir / "logs"
        self.recording = cfg.out_dir / "run.mcap" if cfg.leader else None
        #: what the nodes' environment adds (the health key file)
        self._child_env: dict[str, str] = {}
        self.forker = forker

    def run(self) -> RunOutcome:
        """Run to the end; the outcome says how it ended (failures are not raised)."""
        cfg = self.cfg
        previous = _install_stop_handlers(self._stop)
        endpoint = cfg.connect[0] if cfg.connect else (cfg.listen or "")
        message, code, interrupted = "", 0, False
        launched_ns, startup_s = IMPORTED_NS, None
        try:
            phases = StartupPhases(launched_ns)
            if set(cfg.kinds) & set(WARM_KINDS) and self.forker is None:
                self._warm()  # else the fork server's own warm-up is the one compile
            keys = self.creds.key_dir(cfg.keys)
            self._health_key()
            phases.mark("hil's imports, kernels, keys")
            endpoint = self._endpoint()
            phases.mark("router")
            self._open_watch(endpoint)
            self._runfile = runfile.write(cfg.run_id, endpoint, cfg.sc.path)
            self._spawn(endpoint, keys)
            phases.mark("fork server ready, nodes forked" if self.forker
                        else "nodes started")
            self.start = self._start()
            phases.mark("nodes live", self.start.t0_ns - round(cfg.lead_s * 1e9))
            phases.mark("lead to t0", self.start.t0_ns)
            startup_s = (self.start.t0_ns - launched_ns) / 1e9
            self.console.print(f"start-up: {len(self.children)} node processes live, t0 "
                               f"{startup_s:.1f} s after launch ({phases})", highlight=False)
            self._monitor(self.start)
            self._drain()
            self._say_foreign()
        except RunFailedError as exc:
            message, code = str(exc), 1
        except InterruptedRunError:
            message, code, interrupted = "interrupted: stopping every node", 130, True
        finally:
            pids = [p for c in self.children for p in (*c.previous_pids, c.pid) if p] + (
                [self.router.pid] if self.router and self.router.pid else [])
            self._shutdown()
            _restore_handlers(previous)
        return RunOutcome(code, endpoint, self.start, dict(self.watch.health), self.recording,
                          message, interrupted, pids, self._restarts(),
                          {k: list(v) for k, v in self.watch.previous_health.items()},
                          startup_s, self.watch.verifier is not None, self.watch.forged())

    # ----- the steps --------------------------------------------------------------------

    def _warm(self) -> None:
        """One compile here, not one in every node at once (hil.nodes.warm)."""
        t = time.monotonic()
        with self.console.status("first run of this code: compiling the nodes' kernels once"):
            warmed = warm_if_cold(self.cfg.sc)
        if warmed:
            self.console.print(f"compiled the nodes' kernels in {time.monotonic() - t:.1f} s "
                               "(cached for the next runs)", highlight=False)

    def _health_key(self) -> None:
        """The run's health key: the watch verifies with it, the nodes get its file."""
        path, key = self.creds.health_key(joins=bool(self.cfg.connect))
        if path is not None and key is not None:
            self.watch.verifier = HealthVerifier(key, self.cfg.run_id)
            self._child_env = {KEY_ENV: str(path)}

    def _ready_forker(self) -> ForkServer | None:
        """The fork server once it is ready, or None (said) if it did not start, or if a
        forked node could not be the supervisor's own child (no subreaper: not Linux)."""
        if self.forker is None:
            return None
        try:
            if not become_subreaper():
                raise ForkServerError("this system cannot adopt forked nodes (no "
                                      "PR_SET_CHILD_SUBREAPER)")
            with self.console.status("fork server: importing the nodes' code (the first "
                                     "run of new code also compiles their kernels once, "
                                     "about 10 s)"):
                self.forker.wait_ready()
        except ForkServerError as exc:
            self.console.print(f"[yellow]warning:[/] {exc}; starting a fresh interpreter "
                               "per node", highlight=False)
            self.forker.close()
            self.forker = None
        return self.forker

    def _endpoint(self) -> str:
        cfg = self.cfg
        if cfg.connect:
            if cfg.secure or cfg.tls:
                raise UserError("--secure/--tls start the run's own router with the run's "
                                "credentials: they cannot join an existing one (--connect)")
            return cfg.connect[0]
        listen, options = self.creds.protect(
            cfg.listen or tcp_endpoint("127.0.0.1", free_port()), cfg.secure, cfg.tls)
        self.router = start_router(listen, options, self.log_dir / "router.log",
                                   self._check_stop, cfg.lowlatency, cfg.realtime)
        return local_endpoint(listen)

    def _open_watch(self, endpoint: str) -> None:
        """The supervisor's session, watching the run's liveliness and health."""
        secrets = self.creds.secrets
        try:
            self.session = zenoh.open(make_config(
                "client", connect=[endpoint], lowlatency=self.cfg.lowlatency,
                security=secrets.security("supervisor") if secrets else None))
        except zenoh.ZError as exc:
            raise RunFailedError(f"cannot connect to the run's router at {endpoint}: "
                                 f"{zenoh_reason(exc)}") from None
        self._decls += self.watch.subscribe(self.session, self.cfg.run_id)

    def _spawn(self, endpoint: str, keys: str | None) -> None:
        cfg, secrets = self.cfg, self.creds.secrets
        common = NodeArgs(
            "", cfg.sc.path, cfg.run_id, connect=(endpoint,), keys=keys,
            out=str(self.recording) if self.recording else None, attack=cfg.attack,
            defense=cfg.defense, tick_hz=cfg.tick_hz, mode=cfg.mode, lowlatency=cfg.lowlatency,
            spin_us=cfg.spin_us, realtime=cfg.realtime, foxglove=cfg.foxglove,
            tls_ca=str(secrets.ca) if cfg.tls and secrets else None)
        users = secrets.user_file if cfg.secure and secrets else None
        forker = self._ready_forker()
        for spec in plan(cfg.sc.n, cfg.kinds):
            argv = [sys.executable, "-m", NODE_MODULE,
                    *common.for_node(spec.kind, spec.agent, users).argv()]
            child = Child(spec.name, argv, self.log_dir / f"{spec.name}.log",
                          env=self._child_env, forker=forker)
            child.start()
            self.children.append(child)

    def _start(self) -> StartInfo:
        """Every expected node live, then the start message (sent, or awaited)."""
        assert self.session is not None
        self.starter = StartProtocol(self.session, self.cfg.run_id, self._check_waiting,
                                     self._decls)
        nodes = self._wait_live()
        if not self.cfg.leader:
            with self.console.status("waiting for the start message of the leading host"):
                return self.starter.await_start()
        cfg, sc = self.cfg, self.cfg.sc
        return self.starter.send(StartInfo(
            cfg.run_id, time.time_ns() + round(cfg.lead_s * 1e9), cfg.duration, sc.cfg.tick_hz,
            sc.name, scenario_digest(sc.text), cfg.attack, cfg.defense, nodes))

    def _expected(self) -> list[str]:
        kinds = None if self.cfg.leader else self.cfg.kinds
        return [s.name for s in (plan(self.cfg.sc.n) if kinds is None
                                 else plan(self.cfg.sc.n, kinds))]

    def _wait_live(self) -> list[str]:
        expected = self._expected()
        deadline = time.monotonic() + self.cfg.live_timeout_s
        with self.console.status(f"starting {len(self.children)} node processes"):
            while not set(expected) <= self.watch.live:
                self._check_waiting()
                if time.monotonic() > deadline:
                    missing = sorted(set(expected) - self.watch.live)
                    raise RunFailedError(f"nodes not live after {self.cfg.live_timeout_s:g} s: "
                                         + ", ".join(missing))
                time.sleep(POLL_S)
        return expected

    def _monitor(self, start: StartInfo) -> None:
        end, t0_s = start.end_ns / 1e9, start.t0_ns / 1e9
        workers = [c for c in self.children if c.name != "recorder"]
        remote = set(start.nodes) - {c.name for c in self.children}
        lost = self.watch.lost
        assert self.starter is not None
        with Progress(self.console, self.cfg.run_id, self.cfg.sc.n, start.duration_s) as prog:
            self._prog = prog
            while True:
                self._check_stop()
                self.restarts.check_children(self.children, end)
                self.restarts.check_frozen(self.children, t0_s, end)
                self.starter.repeat()
                now = time.time()
                dead = [n for n in remote if n in lost and lost[n] < end - END_MARGIN_S]
                if dead:
                    raise RunFailedError(f"node {dead[0]} (on another host) lost its "
                                         f"liveliness at t = {lost[dead[0]] - t0_s:.2f} s")
                prog.update(now - t0_s, self.watch.health, self._restarts())
                if all(c.poll() is not None for c in workers) and now >= end and (
                        not remote or now >= end + 1.0):
                    break
                time.sleep(POLL_S * 2)
        self._prog = None

    def _drain(self) -> None:
        rec = next((c for c in self.children if c.name == "recorder"), None)
        if rec is not None:
            with self.console.status("recorder: writing the last messages"):
                drain_recorder(rec, self._check_stop)

    def _say_foreign(self) -> None:
        forged = self.watch.forged()
        if forged:
            self.console.print(f"[yellow]warning:[/] ignored {sum(forged.values())} forged "
                               "health document(s) (failed authentication): " + ", ".join(
                                   f"{node} {n}" for node, n in forged.items()),
                               highlight=False)
        if self.watch.foreign:
            self.console.print("[yellow]warning:[/] ignored " + ", ".join(
                f"{n} {what} message(s) that no node of the run sent"
                for what, n in sorted(self.watch.foreign.items())), highlight=False)

    def _shutdown(self) -> None:
        """Nodes first (the recorder flushes what it has), then our session, the router."""
        stop_all(self.children)
        if self.forker is not None:
            self.forker.close()
        self._decls.clear()
        if self.session is not None:
            self.session.close()
        if self.router is not None:
            stop_all([self.router])
        if self._runfile is not None:
            self._runfile.unlink(missing_ok=True)
        runfile.remove_run_state(self.cfg.run_id)
        self.creds.close()

    # ----- helpers ----------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise InterruptedRunError

    def _check_waiting(self) -> None:
        """While waiting for the start: a stop request, or a node that died, ends it."""
        self._check_stop()
        self.restarts.check_children(self.children, None)

    def _restarts(self) -> dict[str, int]:
        return {c.name: c.restarts for c in self.children if c.restarts}

    def _say(self, text: str) -> None:
        """One line in the progress output (above the live table on a terminal)."""
        t = (time.time_ns() - self.start.t0_ns) / 1e9 if self.start else None
        line = (f"t = {t:.2f} s: " if t is not None else "") + text
        if self._prog is not None:
            self._prog.say(line)
        else:
            self.console.print(line, highlight=False)


def _install_stop_handlers(stop: threading.Event) -> dict[int, object]:
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    return previous


def _restore_handlers(previous: dict[int, object]) -> None:
    for sig, h in previous.items():
        signal.signal(sig, h)  # type: ignore[arg-type]


__all__ = ["InterruptedRunError", "NodeSpec", "RunConfig", "RunFailedError", "RunOutcome",
           "Supervisor", "local_endpoint"]
