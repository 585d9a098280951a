"""A fork server: one interpreter imports a node's world once, and every node is forked
from it, instead of 17 fresh interpreters importing numpy, scipy, numba, pydantic and
Zenoh at once on two cores.

    python -m hil.runtime.forkserver SCENARIO [TICK_HZ]

Why: a fresh node process spends about 1.2 CPU-seconds before it opens its session
(imports 0.85 s, scenario and designs from the disk cache 0.35 s); case A starts 16 nodes,
about 20 CPU-seconds on two cores, which was most of a 14-25 s start-up. The server pays it
once, then a node is a ``fork`` away.

Safety. Zenoh sessions are not fork-safe, so the server never opens one: it only imports
(importing zenoh, numpy with one BLAS thread, scipy and numba starts no thread: the server
checks that it is single-threaded before every fork, and refuses to fork otherwise). The
node's own process opens its session after the fork, as a fresh interpreter would.

Protocol, one JSON line each way on the server's stdin/stdout: a request
``{"argv": [...], "log": PATH, "append": bool, "env": {...}}`` (argv: ``hil.cli.node``'s
arguments), a reply ``{"pid": N}`` or ``{"error": "..."}``. The server answers ``ready``
once it has imported, loaded the scenario and warmed the kernels.

Ownership. The node is forked twice (the middle process exits at once), so that it is
re-parented to the nearest *child subreaper* above the server: the supervisor declares
itself one (``PR_SET_CHILD_SUBREAPER``, Linux), so a forked node is the supervisor's own
child, which it waits for, signals and reaps like a ``subprocess`` child
(``ForkedProcess``). Each node leads its own session (``setsid``), writes to its own log,
and carries a process title naming it (``setproctitle``), so ``ps`` and
hil.runtime.procs.node_of see ``python -m hil.cli.node KIND ...`` as before.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import importlib
import io
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

#: One BLAS thread per process: tiny matrices gain nothing from threads, and 17 processes
#: with idle-spinning BLAS pools on two cores would steal the CPU from the pacing.
CHILD_ENV = {"PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
             "MKL_NUM_THREADS": "1"}

NODE_MODULE = "hil.cli.node"
#: From the server's launch to its ``ready``: imports, scenario, kernels (loaded from
#: numba's cache, or on a first run compiled into it: about 10 s on 2 cores).
READY_TIMEOUT_S = 90.0
_PR_SET_CHILD_SUBREAPER = 36


def become_subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux); False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class ForkedProcess:
    """A forked node seen from the supervisor: the part of ``subprocess.Popen`` that
    hil.runtime.procs.Child uses (pid, poll, wait, returncode)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere, or never ours: gone either way
                self.returncode = -1
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(str(self.pid), timeout or 0.0)
            time.sleep(0.01)
        assert self.returncode is not None
        return self.returncode


class ForkServerError(RuntimeError):
    """The fork server did not start or did not fork (the caller starts nodes afresh)."""


class ForkServer:
    """The supervisor's handle on a running fork server."""

    def __init__(self, scenario: str, tick_hz: float | None, env: dict[str, str],
                 log: Path) -> None:
        """Start the server (it imports and loads in the background: see ``wait_ready``).
        ``env`` is the environment of the server, and so of every node forked from it."""
        log.parent.mkdir(parents=True, exist_ok=True)
        self.launched = time.monotonic()
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                _server_argv(scenario, tick_hz), stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=out, start_new_session=True, env=env)
        self.log = log
        self.ready_s: float | None = None

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> float:
        """Block until the server says ``ready``; the seconds from its launch."""
        if self.ready_s is None:
            line = self._read_line(timeout_s)
            if line.strip() != "ready":
                raise ForkServerError(f"the fork server did not start: "
                                      f"{line.strip() or self._tail()}")
            self.ready_s = time.monotonic() - self.launched
        return self.ready_s

    def spawn(self, argv: Sequence[str], log: Path, append: bool,
              env: dict[str, str]) -> ForkedProcess:
        """Fork a node running ``python -m hil.cli.node *argv``."""
        self.wait_ready()
        assert self.proc.stdin is not None
        request = {"argv": list(argv), "log": str(log), "append": append, "env": env}
        try:
            self.proc.stdin.write(json.dumps(request).encode() + b"\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise ForkServerError(f"the fork server is gone ({exc})") from None
        reply = json.loads(self._read_line(10.0) or '{"error": "no reply"}')
        if "pid" not in reply:
            raise ForkServerError(f"the fork server did not fork: {reply.get('error')}")
        return ForkedProcess(int(reply["pid"]))

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """End the server (its nodes are not its children: they live on)."""
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=2.0)

    def _read_line(self, timeout_s: float) -> str:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            raise ForkServerError(f"the fork server did not answer within {timeout_s:g} s: "
                                  f"{self._tail()}")
        return self.proc.stdout.readline().decode(errors="replace")

    def _tail(self) -> str:
        try:
            lines = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return "no output"
        return lines[-1] if lines else "no output"


def _server_argv(scenario: str, tick_hz: float | None) -> list[str]:
    """The server's command line (``__main__`` below parses it)."""
    return [sys.executable, "-m", "hil.runtime.forkserver", scenario,
            "" if tick_hz is None else repr(tick_hz)]


def launch_fork_server(scenario: str, tick_hz: float | None, log_dir: Path) -> ForkServer:
    """Start a run's fork server (hil.runtime.supervisor.Supervisor owns it once given)."""
    return ForkServer(scenario, tick_hz, {**os.environ, **CHILD_ENV},
                      log_dir / "forkserver.log")


# ----- the server's side -----------------------------------------------------------------


def _prepare(scenario: str, tick_hz: float | None) -> bool:
    """Import every node kind's code, load the run's scenario, warm the kernels; True if
    they were compiled here (numba's cache was cold)."""
    from hil.nodes import node_class
    from hil.nodes.protocol import KINDS
    from hil.nodes.warm import is_warm, mark_warm, warm_kernels
    from hil.scenario.tick import preload

    importlib.import_module(NODE_MODULE)  # by name: the entry a fresh node would run
    for kind in KINDS:
        node_class(kind)
    sc = preload(scenario, tick_hz)
    cold = not is_warm()
    with contextlib.redirect_stdout(io.StringIO()):  # notes on nodes that never run
        warm_kernels(sc)  # compiles into numba's cache if cold: the run's one compile
    mark_warm()
    if cold and is_warm():  # (never again: a later start finds the cache warm)
        return True
    # Out of the collector's sight before any fork: a node's first full collection would
    # otherwise touch, and so copy, every page of the shared heap (Python's advice for
    # pre-fork servers: gc.freeze). Measured: without it, case A's forked nodes began
    # pacing 5-24 ticks after t0 at 100 Hz (a lead of 1 s); with it, at tick 0.
    gc.collect()
    gc.freeze()
    return False


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 1


def _fork_node(request: dict) -> int:
    """Fork twice; the grandchild becomes the node, the middle process exits at once."""
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        os.close(r)
        node = os.fork()
        if node == 0:
            os.close(w)
            _become_node(request)  # never returns
        os.write(w, str(node).encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as f:
        pid = int(f.read() or b"0")
    os.waitpid(middle, 0)
    if not pid:
        raise OSError("the middle process did not fork")
    return pid


def title(argv: Sequence[str]) -> str:
    """A forked node's process title: what names it (kind, agent, run), as a fresh node's
    command line would begin. Short, because the title can only reuse the server's own
    argv and environment area (a few hundred bytes where the environment is small, as in
    CI): a full command line was cut before the node's kind there."""
    named = [argv[0]] if argv else []
    for opt in ("--agent", "--run-id"):
        if opt in argv[:-1]:
            i = list(argv).index(opt)
            named += [opt, argv[i + 1]]
    return " ".join([sys.executable, "-m", NODE_MODULE, *named])


def _become_node(request: dict) -> None:
    code = 1
    try:
        os.setsid()
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if request["append"] else os.O_TRUNC)
        log = os.open(request["log"], flags, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(null)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE):
            signal.signal(sig, signal.SIG_DFL)
        os.environ.update(request["env"])
        argv = list(request["argv"])
        with contextlib.suppress(ImportError):
            import setproctitle

            setproctitle.setproctitle(title(argv))
        sys.argv = [NODE_MODULE, *argv]
        try:
            importlib.import_module(NODE_MODULE).main(argv)  # what ``python -m`` runs
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException as exc:  # the node's log must say why it died
        print(f"hil node: error: {type(exc).__name__}: {exc}", file=sys.stderr)
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def serve(scenario: str, tick_hz: float | None) -> int:
    """Prepare, say ``ready``, then fork a node per request line until stdin closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor ends us (stdin closed)
    try:
        compiled = _prepare(scenario, tick_hz)
    except Exception as exc:  # reported to the supervisor in one line
        print(f"error: {type(exc).__name__}: {exc}", flush=True)
        return 1
    if compiled:
        # Start again, now loading the kernels from the cache: the nodes are then forked
        # from the same process as on every later run, not from one holding a compiler's
        # heap (same pid and pipes: the supervisor still waits for "ready").
        sys.stdout.flush()
        os.execv(sys.executable, _server_argv(scenario, tick_hz))
    out = sys.stdout
    print("ready", file=out, flush=True)
    for line in sys.stdin:
        try:
            request = json.loads(line)
            if _threads() != 1:
                raise OSError(f"the server has {_threads()} threads: forking is unsafe")
            reply: dict = {"pid": _fork_node(request)}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        print(json.dumps(reply), file=out, flush=True)
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args:
        print("usage: python -m hil.runtime.forkserver SCENARIO [TICK_HZ]", file=sys.stderr)
        sys.exit(2)
    sys.exit(serve(args[0], float(args[1]) if len(args) > 1 and args[1] else None))
