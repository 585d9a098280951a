"""The supervisor of a networked run: router, nodes, start, progress, stop, summary.

1. Key files: ``--keys DIR``, else ``keys/`` if it holds every agent's key, else (when this
   host runs both gateways and controllers, the only key holders) fresh per-run keys in a
   private temporary directory, removed at the end.
2. Endpoint: ``--connect EP`` joins an existing router; otherwise a router process
   (``python -m hil.net.router``) listens on ``--listen EP`` or on a free loopback port.
3. Nodes: one fresh process each (hil.runtime.procs), logs in ``DIR/logs/<name>.log``.
4. Live: every node declares ``node/<name>/alive`` once its subscriptions exist; the
   supervisor waits for all of them (the whole scenario's, when it leads), then sends the
   start message with t0 = now + ``lead_s``, repeated every ``START_REPEAT_S`` for the
   whole run: a late route, and a node restarted mid-run, still get it.
5. Progress from health documents; the run ends when the local nodes finish their
   duration. A node that exits non-zero or early, or whose liveliness vanishes before the
   end while its process still runs (frozen: the token lapses after the scenario's
   ``network.lease_s``), is named with its pid. If the scenario's ``network.restart``
   lists its kind and it has restarts left (``max_restarts``), it is killed if frozen and
   started afresh, said in the progress output and counted in summary.json; the new
   process joins the running run from the repeated start message. Otherwise it fails the
   run: its log tail shown, everything is stopped, exit 1. SIGINT/SIGTERM stop everything
   cleanly (exit 130).
6. Stop order: nodes end on their own at the run's end; then the recorder (last, so that
   it has every message) is asked to finish; then the router. Every child is reaped, and
   killed if it does not stop within a grace period: no process outlives the run.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

import zenoh
from rich.console import Console

from hil.errors import UserError
from hil.net import keyexpr as kx
from hil.net import keys as keyfiles
from hil.net import tls
from hil.net.acl import RunSecrets
from hil.net.session import free_port, make_config, tcp_endpoint
from hil.nodes.protocol import StartInfo, scenario_digest
from hil.nodes.warm import WARM_KINDS, warm_if_cold
from hil.runtime import runfile
from hil.runtime.control import zenoh_reason
from hil.runtime.plan import NodeCommand, NodeSpec, plan
from hil.runtime.procs import Child, process_start_ns, stop_all
from hil.runtime.progress import Progress
from hil.scenario.load import Scenario

POLL_S = 0.05
ROUTER_READY_S = 15.0
#: A node that ends within this margin of the run's end has finished, not died.
END_MARGIN_S = 0.5
#: How long the recorder may take to write its backlog after the run's end.
RECORDER_DRAIN_S = 60.0
#: The start message is repeated this often for the whole run (restarted nodes join).
START_REPEAT_S = 0.5
#: A node that dies with less than this left of the run is not restarted (it would not be
#: up before the end): its death fails the run as without a restart policy.
RESTART_MIN_LEFT_S = 1.0


class RunFailedError(Exception):
    """A node died or never came up: the message names it (and shows its log tail)."""


class InterruptedRunError(Exception):
    """SIGINT or SIGTERM reached the supervisor."""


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


def local_endpoint(listen: str) -> str:
    """Where a process on this host connects to a router listening on ``listen``."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(f"/{wildcard}:", "/127.0.0.1:")
    return listen


class Supervisor:
    def __init__(self, cfg: RunConfig, console: Console) -> None:
        self.cfg = cfg
        self.console = console
        self.children: list[Child] = []
        self.router: Child | None = None
        self.session: zenoh.Session | None = None
        self.live: set[str] = set()
        self.lost: dict[str, float] = {}
        #: health documents and liveliness tokens under the run that no node of it sent
        self.foreign: Counter[str] = Counter()
        self.health: dict[str, dict] = {}
        self.previous_health: dict[str, list[dict]] = {}
        self._dead_pids: set[int] = set()
        #: restarted node -> monotonic deadline for its new process to be live
        self.rejoining: dict[str, float] = {}
        self.start: StartInfo | None = None
        self._start_put: tuple[zenoh.Publisher, bytes] | None = None
        self._last_start_put = 0.0
        self._prog: Progress | None = None
        self._stop = threading.Event()
        self._tmp_keys: str | None = None
        self._secrets: RunSecrets | None = None  # secure or TLS runs: removed at the end
        self._runfile: Path | None = None
        self._decls: list[object] = []
        self.log_dir = cfg.out_dir / "logs"
        self.recording = cfg.out_dir / "run.mcap" if cfg.leader else None

    # ----- set-up -----------------------------------------------------------------------

    def _keys(self) -> str | None:
        cfg, n = self.cfg, self.cfg.sc.n
        users = {"gateway", "controller"} & set(cfg.kinds)
        if not users:
            return None
        candidates = [cfg.keys] if cfg.keys else [str(keyfiles.DEFAULT_DIR)]
        for d in candidates:
            if cfg.keys is None and not all(keyfiles.key_path(d, i).exists()
                                            for i in range(1, n + 1)):
                continue
            self._check_keys(d, n)
            return d
        if users != {"gateway", "controller"}:
            raise UserError("gateways and controllers run on different hosts: give both the "
                            "same key files with --keys DIR (make them with: hil keys gen "
                            f"--agents {n})")
        self._tmp_keys = tempfile.mkdtemp(prefix="hil-keys-")
        keyfiles.generate(self._tmp_keys, n)
        return self._tmp_keys

    def _check_keys(self, d: str, n: int) -> None:
        """Every agent's key must load; loose permissions are one warning line for the
        directory (each node also says it once in its own log)."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", keyfiles.KeyFilePermissionWarning)
            for i in range(1, n + 1):
                try:
                    keyfiles.load_key(d, i)
                except keyfiles.KeyFileError as exc:
                    raise UserError(str(exc)) from None
        if caught:
            self.console.print(f"[yellow]warning:[/] {len(caught)} of {n} key files in {d} "
                               f"are readable by group or others; run: chmod 600 {d}/*.key",
                               highlight=False)

    def _protect(self, listen: str) -> tuple[str, list[str]]:
        """A secure or TLS run's endpoint and router options; writes the run's secrets
        (hil.net.acl.RunSecrets: passwords, ACL, a copy of the CA) to a private directory."""
        cfg = self.cfg
        if not (cfg.secure or cfg.tls):
            return listen, []
        d = runfile.secrets_dir(cfg.run_id)
        try:
            d.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # as runfile.write
            if cfg.secure:
                self._secrets = RunSecrets.create(d, cfg.run_id, cfg.sc.n)
            else:
                self._secrets = RunSecrets(d)
                d.mkdir(mode=0o700, parents=True, exist_ok=True)
            opts = ["--secrets", str(d)] if cfg.secure else []
            if cfg.tls:
                files = tls.prepare(cfg.tls, [tls.host_of(listen), socket.gethostname()])
                shutil.copyfile(files.ca, self._secrets.ca)
                listen, opts = tls.as_tls(listen), [*opts, "--tls", cfg.tls]
        except OSError as exc:
            raise UserError(f"cannot write the run's credentials in {d}: {exc}") from None
        except tls.TlsError as exc:
            raise UserError(str(exc)) from None
        return listen, opts

    def _endpoint(self) -> str:
        cfg = self.cfg
        if cfg.connect:
            if cfg.secure or cfg.tls:
                raise UserError("--secure/--tls start the run's own router with the run's "
                                "credentials: they cannot join an existing one (--connect)")
            return cfg.connect[0]
        listen, protect = self._protect(cfg.listen or tcp_endpoint("127.0.0.1", free_port()))
        self.router = Child("router", [sys.executable, "-m", "hil.net.router", "--listen",
                                       listen, *([] if cfg.lowlatency else ["--no-lowlatency"]),
                                       *(["--realtime"] if cfg.realtime else []), *protect],
                            self.log_dir / "router.log")
        self.router.start()
        deadline = time.monotonic() + ROUTER_READY_S
        while "listening" not in self.router.tail(3):
            if self.router.poll() is not None or time.monotonic() > deadline:
                raise RunFailedError(f"the Zenoh router on {listen} did not start: "
                                     f"{self.router.tail(3) or 'no output'}")
            self._check_stop()
            time.sleep(POLL_S)
        return local_endpoint(listen)

    def _watch(self, endpoint: str) -> None:
        """Liveliness of the run's nodes and their health documents."""
        try:
            self.session = zenoh.open(make_config(
                "client", connect=[endpoint], lowlatency=self.cfg.lowlatency,
                security=self._secrets.security("supervisor") if self._secrets else None))
        except zenoh.ZError as exc:
            raise RunFailedError(f"cannot connect to the run's router at {endpoint}: "
                                 f"{zenoh_reason(exc)}") from None
        run = self.cfg.run_id

        def on_alive(s: zenoh.Sample) -> None:
            try:
                name = kx.parse(str(s.key_expr)).node or ""
            except ValueError:  # a token under the run that no node declares: not ours
                self.foreign["alive"] += 1
                return
            if s.kind == zenoh.SampleKind.PUT:
                self.live.add(name)
                self.lost.pop(name, None)
            else:
                self.live.discard(name)
                self.lost[name] = time.time()

        def on_health(s: zenoh.Sample) -> None:
            doc = _health_doc(str(s.key_expr), s.payload.to_bytes())
            if doc is None:
                self.foreign["health"] += 1
            elif doc.get("pid") not in self._dead_pids:
                self.health[doc["node"]] = doc

        self._decls.append(self.session.liveliness().declare_subscriber(
            kx.nodes_pattern(run, "alive"), on_alive, history=True))
        self._decls.append(self.session.declare_subscriber(kx.nodes_pattern(run, "health"),
                                                           on_health))

    def _spawn(self, endpoint: str, keys: str | None) -> None:
        cfg = self.cfg
        cmd = NodeCommand(cfg.sc.path, cfg.run_id, endpoint, keys,
                          str(self.recording) if self.recording else None, cfg.attack,
                          cfg.defense, cfg.tick_hz, cfg.spin_us, cfg.lowlatency, cfg.mode,
                          str(self._secrets.dir) if cfg.secure and self._secrets else None,
                          str(self._secrets.ca) if cfg.tls and self._secrets else None,
                          cfg.realtime)
        for spec in plan(cfg.sc.n, cfg.kinds):
            child = Child(spec.name, cmd.argv(spec), self.log_dir / f"{spec.name}.log")
            child.start()
            self.children.append(child)

    # ----- the run ----------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise InterruptedRunError

    def _check_children(self, t_end: float | None) -> None:
        """Fail the run when a local node has died (or ended before the run's end)."""
        for c in self.children:
            code = c.poll()
            if code is None:
                continue
            early = t_end is None or time.time() < t_end - END_MARGIN_S
            if code != 0 or (early and c.name != "recorder"):
                when = "before the start" if t_end is None else "during the run"
                what = f"node {c.name} (pid {c.pid}) exited with status {code} {when}"
                if t_end is not None and self._may_restart(c, t_end):
                    self._restart(c, what)
                    continue
                raise RunFailedError(what + (f":\n{c.tail()}" if c.tail() else ""))

    def _may_restart(self, c: Child, t_end: float) -> bool:
        net = self.cfg.sc.cfg.network
        return (c.name.split("-")[0] in net.restart and c.restarts < net.max_restarts
                and time.time() < t_end - RESTART_MIN_LEFT_S)

    def _restart(self, c: Child, what: str) -> None:
        """Replace a dead or frozen node by a fresh process (see the module docstring)."""
        doc = self.health.pop(c.name, None)
        if doc is not None and doc.get("pid") == c.pid:
            self.previous_health.setdefault(c.name, []).append(doc)
        if c.pid is not None:
            self._dead_pids.add(c.pid)
        c.restart()
        self.live.discard(c.name)
        self.lost.pop(c.name, None)
        self.rejoining[c.name] = time.monotonic() + self.cfg.live_timeout_s
        self._say(f"{what}: restarted it as pid {c.pid} (restart {c.restarts} of "
                  f"{self.cfg.sc.cfg.network.max_restarts})")

    def _say(self, text: str) -> None:
        """One line in the progress output (above the live table on a terminal)."""
        t = (time.time_ns() - self.start.t0_ns) / 1e9 if self.start else None
        line = (f"t = {t:.2f} s: " if t is not None else "") + text
        if self._prog is not None:
            self._prog.say(line)
        else:
            self.console.print(line, highlight=False)

    def _check_frozen(self, end: float) -> None:
        """A local node whose liveliness lapsed while its process runs is frozen (or cut off
        from the router): restart it, or fail the run. A restarted node must become live
        again within ``live_timeout_s``."""
        assert self.start is not None
        for c in self.children:
            name = c.name
            if name in self.rejoining:
                if name in self.live:
                    del self.rejoining[name]
                    self._say(f"node {name} (pid {c.pid}) is live again, "
                              f"{time.time() - c.started_at:.1f} s after its restart")
                elif time.monotonic() > self.rejoining[name]:
                    raise RunFailedError(f"node {name} (pid {c.pid}) was restarted but is "
                                         f"not live after {self.cfg.live_timeout_s:g} s")
                continue
            lost = self.lost.get(name)
            if lost is None or name in self.live or lost >= end - END_MARGIN_S \
                    or not c.running():
                continue
            what = (f"node {name} (pid {c.pid}) is frozen or cut off: its liveliness lapsed "
                    f"at t = {lost - self.start.t0_ns / 1e9:.2f} s while its process runs "
                    f"(lease {self.cfg.sc.cfg.network.lease_s:g} s)")
            if self._may_restart(c, end):
                self._restart(c, what)
                continue
            raise RunFailedError(what)

    def _repeat_start(self) -> None:
        if self._start_put is not None and time.monotonic() - self._last_start_put >= \
                START_REPEAT_S:
            pub, payload = self._start_put
            pub.put(payload)
            self._last_start_put = time.monotonic()

    def _expected(self) -> list[str]:
        kinds = None if self.cfg.leader else self.cfg.kinds
        return [s.name for s in (plan(self.cfg.sc.n) if kinds is None
                                 else plan(self.cfg.sc.n, kinds))]

    def _wait_live(self) -> list[str]:
        expected = self._expected()
        deadline = time.monotonic() + self.cfg.live_timeout_s
        with self.console.status(f"starting {len(self.children)} node processes"):
            while not set(expected) <= self.live:
                self._check_stop()
                self._check_children(None)
                if time.monotonic() > deadline:
                    missing = sorted(set(expected) - self.live)
                    raise RunFailedError(f"nodes not live after {self.cfg.live_timeout_s:g} s: "
                                         + ", ".join(missing))
                time.sleep(POLL_S)
        return expected

    def _send_start(self, nodes: list[str]) -> StartInfo:
        cfg, sc = self.cfg, self.cfg.sc
        assert self.session is not None
        start = StartInfo(cfg.run_id, time.time_ns() + round(cfg.lead_s * 1e9), cfg.duration,
                          sc.cfg.tick_hz, sc.name, scenario_digest(sc.text), cfg.attack,
                          cfg.defense, nodes)
        pub = self.session.declare_publisher(kx.control_start(cfg.run_id))
        self._decls.append(pub)
        payload = start.to_json()
        self._start_put = (pub, payload)
        while time.time_ns() < start.t0_ns:  # repeated: a late route still gets it
            pub.put(payload)
            self._check_stop()
            self._check_children(None)
            time.sleep(0.1)
        self._last_start_put = time.monotonic()
        return start

    def _await_start(self) -> StartInfo:
        """A follower learns t0 from the leader's start message."""
        got: list[StartInfo] = []
        assert self.session is not None

        def on_start(s: zenoh.Sample) -> None:
            with contextlib.suppress(ValueError):
                got.append(StartInfo.from_json(s.payload.to_bytes()))

        self._decls.append(self.session.declare_subscriber(kx.control_start(self.cfg.run_id),
                                                           on_start))
        with self.console.status("waiting for the start message of the leading host"):
            while not got:
                self._check_stop()
                self._check_children(None)
                time.sleep(POLL_S)
        return got[0]

    def _monitor(self, start: StartInfo) -> None:
        end = start.end_ns / 1e9
        workers = [c for c in self.children if c.name != "recorder"]
        remote = set(start.nodes) - {c.name for c in self.children}
        with Progress(self.console, self.cfg.run_id, self.cfg.sc.n, start.duration_s) as prog:
            self._prog = prog
            while True:
                self._check_stop()
                self._check_children(end)
                self._check_frozen(end)
                self._repeat_start()
                now = time.time()
                dead = [n for n in remote if n in self.lost and self.lost[n] < end - END_MARGIN_S]
                if dead:
                    raise RunFailedError(f"node {dead[0]} (on another host) lost its "
                                         f"liveliness at t = "
                                         f"{self.lost[dead[0]] - start.t0_ns / 1e9:.2f} s")
                prog.update(now - start.t0_ns / 1e9, self.health, self._restarts())
                if all(c.poll() is not None for c in workers) and now >= end and (
                        not remote or now >= end + 1.0):
                    break
                time.sleep(POLL_S * 2)
        self._prog = None

    def _restarts(self) -> dict[str, int]:
        return {c.name: c.restarts for c in self.children if c.restarts}

    def _finish_recorder(self) -> None:
        """The recorder ends by itself once its backlog is written (quiet after the end);
        it is asked to stop (SIGTERM: write what it has) only if that takes too long."""
        rec = next((c for c in self.children if c.name == "recorder"), None)
        if rec is None:
            return
        deadline = time.monotonic() + RECORDER_DRAIN_S
        with self.console.status("recorder: writing the last messages"):
            while rec.running() and time.monotonic() < deadline:
                self._check_stop()
                time.sleep(POLL_S)
        if rec.running():
            rec.signal(signal.SIGTERM)
            while rec.running() and time.monotonic() < deadline + 15.0:
                time.sleep(POLL_S)
        if rec.poll() not in (0, None):
            raise RunFailedError(f"the recorder exited with status {rec.poll()}:\n{rec.tail()}")

    def run(self) -> RunOutcome:
        """Run to the end; the outcome says how it ended (failures are not raised)."""
        cfg = self.cfg
        previous = _install_stop_handlers(self._stop)
        endpoint = cfg.connect[0] if cfg.connect else (cfg.listen or "")
        message, code, interrupted = "", 0, False
        launched_ns, startup_s = process_start_ns(time.time_ns()), None
        try:
            if set(cfg.kinds) & set(WARM_KINDS):
                # One compile here instead of one in every node at once (hil.nodes.warm).
                warm_if_cold(cfg.sc)
            keys = self._keys()
            endpoint = self._endpoint()
            self._watch(endpoint)
            self._runfile = runfile.write(cfg.run_id, endpoint, cfg.sc.path)
            self._spawn(endpoint, keys)
            nodes = self._wait_live()
            self.start = self._send_start(nodes) if cfg.leader else self._await_start()
            startup_s = (self.start.t0_ns - launched_ns) / 1e9
            self.console.print(f"start-up: {len(self.children)} node processes live, t0 "
                               f"{startup_s:.1f} s after launch", highlight=False)
            self._monitor(self.start)
            self._finish_recorder()
            if self.foreign:
                self.console.print("[yellow]warning:[/] ignored " + ", ".join(
                    f"{n} {what} message(s) that no node of the run sent"
                    for what, n in sorted(self.foreign.items())), highlight=False)
        except RunFailedError as exc:
            message, code = str(exc), 1
        except InterruptedRunError:
            message, code, interrupted = "interrupted: stopping every node", 130, True
        finally:
            pids = [p for c in self.children for p in (*c.previous_pids, c.pid) if p] + (
                [self.router.pid] if self.router and self.router.pid else [])
            self._shutdown()
            _restore_handlers(previous)
        return RunOutcome(code, endpoint, self.start, dict(self.health), self.recording,
                          message, interrupted, pids, self._restarts(),
                          {k: list(v) for k, v in self.previous_health.items()}, startup_s)

    def _shutdown(self) -> None:
        """Nodes first (the recorder flushes what it has), then our session, the router."""
        stop_all(self.children)
        self._decls.clear()
        if self.session is not None:
            self.session.close()
        if self.router is not None:
            stop_all([self.router])
        if self._runfile is not None:
            self._runfile.unlink(missing_ok=True)
        runfile.remove_run_state(self.cfg.run_id)
        if self._secrets is not None:
            shutil.rmtree(self._secrets.dir, ignore_errors=True)
        if self._tmp_keys is not None:
            shutil.rmtree(self._tmp_keys, ignore_errors=True)


def _health_doc(key: str, payload: bytes) -> dict | None:
    """A node's health document, or None unless it is a JSON object that names the node
    of the key it came on (``node/<name>/health``). Outside ``--secure`` anyone on the bus
    can still put a well-formed document for a node: only the ACL stops that."""
    try:
        node = kx.parse(key).node
        doc = json.loads(payload)
    except (ValueError, RecursionError):
        return None
    if not isinstance(doc, dict) or node is None or doc.get("node") != node:
        return None
    return doc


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


__all__ = ["NodeSpec", "RunConfig", "RunFailedError", "RunOutcome", "Supervisor"]
