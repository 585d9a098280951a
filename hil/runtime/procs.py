"""Child processes of a run: started fresh, each in its own process group, always reaped.

Nodes are never forked from a process that has a Zenoh session open (sessions are not
fork-safe): a node is forked from the run's fork server (hil.runtime.forkserver, an
interpreter that imported the nodes' code and never opens a session), or, without one, is
a new interpreter (``subprocess``). Each child leads its own process group, so that

* a Ctrl-C in the terminal reaches only the supervisor, which then stops the nodes in
  order (recorder last) instead of every process dying at once mid-write;
* stopping a child signals its whole group (``killpg``): nothing it spawned survives.

Stopping is SIGTERM (a node publishes its final health and closes its session), with a
SIGCONT after it (a frozen, SIGSTOPped child could not act on the SIGTERM), then SIGKILL
for whatever is still alive after a grace period. A restarted child (``restart``) is a new
process under the same name, appending to the same log. Output goes to one log file per
child, whose last lines are shown when the child fails.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hil.nodes.protocol import node_name
from hil.runtime.forkserver import (
    CHILD_ENV,
    NODE_MODULE,
    ForkedProcess,
    ForkServer,
    ForkServerError,
)

#: How often the supervisor's waiting loops look again (s).
POLL_S = 0.05


@dataclass
class Child:
    """One child process with its log file."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | ForkedProcess | None = field(default=None, repr=False)
    #: How many times this child was restarted, and the pid of each earlier process.
    restarts: int = 0
    previous_pids: list[int] = field(default_factory=list)
    #: Wall-clock time (s) of the current process's start.
    started_at: float = 0.0
    #: Variables added to the child's environment (the run's health key file).
    env: dict[str, str] = field(default_factory=dict)
    #: The run's fork server: a node is forked from it while it lives (restarts too).
    forker: ForkServer | None = field(default=None, repr=False)

    def start(self, append: bool = False) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.started_at = time.time()
        if self.forker is not None and self.argv[1:3] == ["-m", NODE_MODULE]:
            if self._fork(append):
                return
            append = True  # after the line saying why it was not forked
        with open(self.log_path, "ab" if append else "wb") as log:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT, start_new_session=True,
                                         env={**os.environ, **CHILD_ENV, **self.env})

    def _fork(self, append: bool) -> bool:
        """Fork the node from the fork server; False (its log says why) if it cannot."""
        assert self.forker is not None
        try:
            if self.forker.alive():
                self.proc = self.forker.spawn(self.argv[3:], self.log_path, append,
                                              {**CHILD_ENV, **self.env})
                return True
            why = "it is gone"
        except ForkServerError as exc:
            why = str(exc)
        self.forker = None
        with open(self.log_path, "ab" if append else "wb") as log:
            log.write(f"--- not forked ({why}): a fresh interpreter ---\n".encode())
        return False

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def poll(self) -> int | None:
        """Exit status, or None while running (or never started)."""
        return self.proc.poll() if self.proc else None

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        """Signal the child's process group (the child and anything it started)."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)

    def restart(self) -> None:
        """Start a fresh process in place of the dead one (killed first if it still runs:
        a frozen one); its log continues after a marker line."""
        if self.proc is not None:
            if self.proc.poll() is None:
                self.signal(signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=5.0)
            self.previous_pids.append(self.proc.pid)
        self.restarts += 1
        with open(self.log_path, "ab") as log:
            log.write(f"--- restart {self.restarts} (previous pid {self.pid}) ---\n".encode())
        self.start(append=True)

    def tail(self, lines: int = 6) -> str:
        """The last lines of the child's output (for the one-line failure report)."""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])


def stop_all(children: Sequence[Child], grace_s: float = 5.0) -> None:
    """SIGTERM every running child, wait up to ``grace_s``, SIGKILL the rest; reap all."""
    for c in children:
        if c.running():
            c.signal(signal.SIGTERM)
            c.signal(signal.SIGCONT)
    deadline = time.monotonic() + grace_s
    while any(c.running() for c in children) and time.monotonic() < deadline:
        time.sleep(0.02)
    for c in children:
        if c.running():
            c.signal(signal.SIGKILL)
    for c in children:
        if c.proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=5.0)
            c.signal(signal.SIGKILL)  # the group: a grandchild left behind by the child


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (and is not a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (a scan of /proc: no psutil here)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p}
        out |= kids
        todo += kids
    return out


def node_of(pid: int) -> str | None:
    """The node name (``plant-3``, ``attacker``) of a ``hil.cli.node`` process, from its
    command line (or a forked node's title, one string: hil.runtime.forkserver); None for
    any other process or one that is gone."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().replace(b"\0", b" ").split()
    except OSError:
        return None
    try:
        kind = argv[argv.index(NODE_MODULE.encode()) + 1].decode()
        agent = int(argv[argv.index(b"--agent") + 1]) if b"--agent" in argv else None
        return node_name(kind, agent)
    except (ValueError, IndexError):  # not a node, or a title cut short
        return None
