"""The one place that configures Zenoh sessions for hil (eclipse-zenoh 1.x).

Choices, measured with eclipse-zenoh 1.10.2 on the 2-core development machine:

- multicast scouting off: discovery goes through configured endpoints only (a router or
  a fixed peer), which keeps runs on one network apart and makes ``zenoh.open`` return
  in about 1 ms instead of 0.5 s;
- ``scouting/delay: 0``: even with multicast off, a *router* session waits the scouting
  delay (500 ms) inside ``zenoh.open``; with nothing to scout for, that is pure start-up
  latency (0.5 s -> 2 ms);
- ``transport/unicast/lowlatency: true`` with ``qos/enabled: false``: Zenoh 1.x refuses
  lowlatency while QoS is on ("'qos' and 'lowlatency' options are incompatible"). The
  lowlatency transport cut the 100-byte ping-pong round trip between two processes from
  about 103 to 79 us peer to peer and from about 310 to 170 us through a router (medians
  over 2000 round trips; the machine is shared, so absolute figures vary by 2x between
  runs, the ordering did not). The cost: no priorities, so ``priority=``/``express=`` on a
  put have no effect. A peer with the default config (QoS on) still connects to a
  lowlatency peer or router: the transport falls back to the universal one, so plain
  Zenoh clients can watch a run;
- ``transport/shared_memory/enabled: false``: an idle connected session cost 0.16-0.2% of a
  core with it, 0.02-0.03% without (hil sends small messages over TCP only);
- not the default for the nodes: the lowlatency transport (``--lowlatency``). With every
  node and the router on it, 2 of 2 case-A runs left nodes that never became live (hung at
  start-up; the universal transport: 2 of 2 started);
- not changed: the process's Zenoh runtime. Handing the receive/transmit pools over to one
  ``app`` worker (``ZENOH_RUNTIME``) saves a thread wake a message, but a declaration made
  while a callback waits for the GIL then deadlocks (seen: nodes stuck in
  ``declare_subscriber`` at start-up), so the default pools stay;
- timestamps are off unless asked for (explicitly, also for a router, whose Zenoh default
  is on): a session with ``timestamping/enabled`` stamps what it sends with its own clock,
  and stamps what it receives unstamped on arrival, in Zenoh's receive path, before any
  Python runs. The recorder asks for them: it can then drain its queue in batches and
  still log each message's true receive time, while every other process leaves them off
  so that what the recorder receives is unstamped (hil messages carry their own send time
  anyway);
- ``lease_s`` (``transport/link/tx/lease``, Zenoh's default 10 s, keep-alives 4 per lease):
  the lease a process announces to the other end of each link. A process that sends nothing
  for that long (frozen: SIGSTOP, a hung host) is dropped by its peers and its liveliness
  tokens vanish, which is how the supervisor tells a frozen node from a live one. Measured:
  a 1.5 s lease dropped a SIGSTOPped peer's token at a client of the router after 1.3 s.

Pitfalls this module's helpers avoid: a session left open with callback subscribers can
hang interpreter exit (``open_session`` always closes), and a subscriber or queryable
object that is dropped is undeclared at once, so callers must keep a reference.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import zenoh

MODES = ("peer", "router", "client")


@dataclass(frozen=True)
class Security:
    """Authentication, access control and TLS of one session (hil.net.acl, hil.net.tls).

    A client or node gives ``user``/``password`` (and ``root_ca`` to verify a TLS
    router); the router gives its own user, the ``dictionary`` file of every user, the
    ``acl`` section and its TLS ``certificate``/``private_key``.
    """

    user: str | None = None
    password: str | None = None
    dictionary: str | None = None
    acl: dict | None = None
    root_ca: str | None = None
    certificate: str | None = None
    private_key: str | None = None

    def settings(self) -> dict[str, object]:
        """The Zenoh 1.x config entries (``transport/auth/usrpwd``, ``access_control``,
        ``transport/link/tls/*``) for the fields that are set."""
        out: dict[str, object] = {}
        if self.user is not None:
            auth = {"user": self.user, "password": self.password or ""}
            if self.dictionary is not None:
                auth["dictionary_file"] = self.dictionary
            out["transport/auth/usrpwd"] = auth
        if self.acl is not None:
            out["access_control"] = self.acl
        tls = {"root_ca_certificate": self.root_ca, "listen_certificate": self.certificate,
               "listen_private_key": self.private_key}
        out.update({f"transport/link/tls/{k}": v for k, v in tls.items() if v is not None})
        return out


def make_config(mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                timestamps: bool = False, lowlatency: bool = True,
                security: Security | None = None,
                lease_s: float | None = None) -> zenoh.Config:
    """A Zenoh config for one hil process; see the module docstring for why each setting.

    ``listen``/``connect`` are Zenoh endpoints such as ``tcp/127.0.0.1:7447``
    (``tls/HOST:PORT`` with a ``security`` that names the certificates);
    ``lease_s`` None keeps Zenoh's default lease.
    """
    if mode not in MODES:
        raise ValueError(f"unknown Zenoh mode {mode!r}: expected one of {', '.join(MODES)}")
    settings: dict[str, object] = {
        "mode": mode,
        "listen/endpoints": list(listen),
        "connect/endpoints": list(connect),
        "scouting/multicast/enabled": False,
        "scouting/delay": 0,
        "transport/unicast/lowlatency": lowlatency,
        "transport/unicast/qos/enabled": not lowlatency,
        "transport/shared_memory/enabled": False,
    }
    settings["timestamping/enabled"] = bool(timestamps)
    if lease_s is not None:
        settings["transport/link/tx/lease"] = max(1, round(lease_s * 1000))
    if security is not None:
        settings.update(security.settings())
    cfg = zenoh.Config()
    for path, value in settings.items():
        _insert(cfg, path, value)
    return cfg


def _insert(cfg: zenoh.Config, path: str, value: object) -> None:
    """Set one config entry; a refused value is a ValueError naming the entry (not the
    value of a secret one, and not a whole ACL)."""
    try:
        cfg.insert_json5(path, json.dumps(value))
    except zenoh.ZError as e:
        shown = "..." if "auth" in path or path == "access_control" else repr(value)
        raise ValueError(f"Zenoh config {path} = {shown} refused: {e}") from None


@contextmanager
def open_session(cfg: zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a session and close it however the block ends (see the exit-hang pitfall)."""
    session = zenoh.open(cfg)
    try:
        yield session
    finally:
        session.close()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (for tests: another process may still take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def tcp_endpoint(host: str, port: int) -> str:
    """The Zenoh locator for a TCP address."""
    return f"tcp/{host}:{port}"
