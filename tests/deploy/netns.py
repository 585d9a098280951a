"""Three "hosts" on one machine: Linux network namespaces joined by veth pairs.

    plant host 10.77.<s>.2 --veth-- 10.77.<s>.1 router host 10.77.<s+1>.1 --veth-- 10.77.<s+1>.2
                                                                                  control host

The router host forwards IP between its two links (``ip_forward``), like the switch or
router of a lab network, so the run's peers can link directly across hosts while the
Zenoh router serves discovery. Every link has its own /24 in 10.77.0.0/16; ``<s>`` is
derived from the test's tag so that concurrent test sessions do not collide. These
addresses exist only inside the namespaces created here.

Everything created is recorded and removed by ``Topology.close`` (namespaces, and veth
ends still in the root namespace if set-up failed half way), and every process started in
a namespace is stopped by pid: the namespace's own pid list (``ip netns pids``) names
exactly the processes started there, children included.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

HOSTS = ("router", "plant", "control")


class NetnsUnavailableError(RuntimeError):
    """This machine cannot create network namespaces for us (the reason says why)."""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def unavailable_reason() -> str | None:
    """Why the netns test cannot run here, or None if it can."""
    if os.geteuid() != 0:
        return "needs root (creates network namespaces and veth pairs)"
    if shutil.which("ip") is None:
        return "iproute2's ip is not installed"
    return None


@dataclass
class Link:
    """One veth pair: (namespace, device, address) at each end."""

    left: tuple[str, str, str]
    right: tuple[str, str, str]


@dataclass
class Topology:
    """The three namespaces and their two links; a context manager that cleans up."""

    tag: str
    ns: dict[str, str] = field(default_factory=dict)
    links: dict[str, Link] = field(default_factory=dict)
    procs: list[subprocess.Popen] = field(default_factory=list)
    _created: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ns = {h: f"hil-{self.tag}-{h[0]}" for h in HOSTS}
        s = 2 * (int(self.tag, 16) % 120) + 1
        r, p, c = (self.ns[h] for h in HOSTS)
        self.links = {
            "plant": Link((r, f"h{self.tag}rp", f"10.77.{s}.1"), (p, f"h{self.tag}pr",
                                                                  f"10.77.{s}.2")),
            "control": Link((r, f"h{self.tag}rc", f"10.77.{s + 1}.1"),
                            (c, f"h{self.tag}cr", f"10.77.{s + 1}.2")),
        }

    def addr(self, host: str) -> str:
        """The address of ``host`` (the router host: its address toward the plant host)."""
        return self.links["plant"].left[2] if host == "router" else self.links[host].right[2]

    def router_addr(self, seen_from: str) -> str:
        """The router host's address on the link toward ``seen_from``."""
        return self.links[seen_from].left[2]

    # ----- set-up and tear-down ---------------------------------------------------------

    def up(self) -> Topology:
        for name in self.ns.values():
            res = ip("netns", "add", name, check=False)
            if res.returncode:
                raise NetnsUnavailableError(f"ip netns add failed: {res.stderr.strip()}")
            self._created.append(name)
            ip("-n", name, "link", "set", "lo", "up")
        for link in self.links.values():
            self._veth(link)
        self.sh("router", "sysctl -qw net.ipv4.ip_forward=1")
        for host in ("plant", "control"):
            ip("-n", self.ns[host], "route", "add", "default", "via", self.router_addr(host))
        return self

    def _veth(self, link: Link) -> None:
        (lns, ldev, laddr), (rns, rdev, raddr) = link.left, link.right
        ip("link", "add", ldev, "type", "veth", "peer", "name", rdev)
        for ns, dev, addr in ((lns, ldev, laddr), (rns, rdev, raddr)):
            ip("link", "set", dev, "netns", ns)
            ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")

    def close(self) -> None:
        """Stop every process started in the namespaces, then delete everything created."""
        self.stop_all()
        for name in self._created:
            ip("netns", "del", name, check=False)
        for link in self.links.values():  # ends left in the root namespace by a failed up()
            for dev in (link.left[1], link.right[1]):
                if Path(f"/sys/class/net/{dev}").exists():
                    ip("link", "del", dev, check=False)
        self._created.clear()

    def __enter__(self) -> Topology:
        return self.up()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- processes --------------------------------------------------------------------

    def argv(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def sh(self, host: str, command: str) -> subprocess.CompletedProcess:
        """Run a short shell command on ``host`` and return it (check=True)."""
        return subprocess.run(self.argv(host, ["sh", "-c", command]), capture_output=True,
                              text=True, check=True, timeout=20)

    def start(self, host: str, argv: list[str], log: Path,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start ``argv`` on ``host`` (``ip netns exec`` execs it: the pid is the command's)."""
        with open(log, "w") as out:
            proc = subprocess.Popen(self.argv(host, argv), stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        self.procs.append(proc)
        return proc

    def pids(self) -> set[int]:
        """Every process in our namespaces (``ip netns pids``), started by us."""
        out: set[int] = set()
        for name in self._created:
            res = ip("netns", "pids", name, check=False)
            out |= {int(p) for p in res.stdout.split() if p.isdigit()}
        return out

    def stop_all(self, grace_s: float = 20.0) -> None:
        """SIGTERM what we started (supervisors stop their nodes in order), then SIGKILL
        whatever is still in the namespaces; reap the direct children."""
        for p in self.procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        while any(p.poll() is None for p in self.procs) and time.monotonic() < deadline:
            time.sleep(0.1)
        for _ in range(50):
            left = self.pids()
            if not left:
                break
            for pid in left:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.1)
        for p in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=5)

    # ----- traffic shaping --------------------------------------------------------------

    def tbf(self, host: str, toward: str, rate: str, burst: str = "64kb",
            latency: str = "20ms") -> str | None:
        """Limit ``host``'s egress toward ``toward`` with a token bucket; None if done, else
        why not (the kernel may lack sch_tbf)."""
        dev = self._dev(host, toward)
        res = subprocess.run(self.argv(host, ["tc", "qdisc", "add", "dev", dev, "root", "tbf",
                                              "rate", rate, "burst", burst, "latency", latency]),
                             capture_output=True, text=True, timeout=20)
        return None if res.returncode == 0 else (res.stderr.strip() or "tc failed")

    def qdisc_stats(self, host: str, toward: str) -> str:
        return self.sh(host, f"tc -s qdisc show dev {self._dev(host, toward)}").stdout

    def has_netem(self) -> bool:
        """Whether the kernel has sch_netem (tried on the router host's loopback)."""
        res = subprocess.run(self.argv("router", ["tc", "qdisc", "add", "dev", "lo", "root",
                                                  "netem", "delay", "1ms"]),
                             capture_output=True, text=True, timeout=20)
        if res.returncode == 0:
            self.sh("router", "tc qdisc del dev lo root")
        return res.returncode == 0

    def _dev(self, host: str, toward: str) -> str:
        """The device of ``host`` on its link with ``toward`` (one end is the router)."""
        link = self.links[toward if host == "router" else host]
        return link.left[1] if host == "router" else link.right[1]
