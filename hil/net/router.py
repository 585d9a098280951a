"""A Zenoh router inside a Python process (no zenohd on PyPI; no plugins: no REST, no storage).

    python -m hil.net.router --listen tcp/127.0.0.1:7447 [--listen ...] [--connect ...]
        [--secrets DIR] [--tls DIR]

``--secrets DIR`` (a hil.net.acl.RunSecrets directory): clients must authenticate with a
user and password of its dictionary, and the router enforces its ACL (``acl.json``).
``--tls DIR`` (hil.net.tls): serve ``tls/...`` endpoints with ``router.pem``/``router.key``.

Prints one line ``router <zid> listening on <endpoints>`` once it accepts connections (a
launcher can wait for that line), then serves until SIGTERM or SIGINT, closes the session
and exits 0. In-process use (tests, a supervisor thread)::

    with Router(["tcp/127.0.0.1:7447"]) as r:
        ...  # r.session is the router's own session; it can publish and subscribe too
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType, TracebackType

import zenoh

from hil.net.acl import CredentialsError, RunSecrets, read_user_file
from hil.net.session import Security, make_config
from hil.net.tls import TlsFiles


class Router:
    """Owns a router-mode session; ``close`` is idempotent and always safe to call."""

    def __init__(self, listen: Sequence[str], connect: Sequence[str] = (),
                 lowlatency: bool = True, security: Security | None = None) -> None:
        if not listen:
            raise ValueError("a router needs at least one --listen endpoint")
        self.listen = list(listen)
        self.session: zenoh.Session = zenoh.open(
            make_config("router", listen=self.listen, connect=connect, lowlatency=lowlatency,
                        security=security))

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    def close(self) -> None:
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


#: How often the main thread wakes up to run pending signal handlers (see ``serve``).
SIGNAL_POLL_S = 0.1


def serve(router: Router, stop: threading.Event) -> None:
    """Block until ``stop`` is set, then close the router.

    Waits in short slices, never in one untimed wait: the kernel may deliver SIGTERM to
    one of Zenoh's runtime threads, and then CPython only flags the signal; a main
    thread blocked in an untimed lock wait is never woken to run the handler (this hung
    about one shutdown in three here). A timed wait returns to the interpreter, which
    runs the pending handler within one slice.
    """
    try:
        while not stop.wait(SIGNAL_POLL_S):
            pass
    finally:
        router.close()


def _install_stop_handlers(stop: threading.Event) -> None:
    """SIGTERM and SIGINT set ``stop`` instead of killing the process mid-close."""
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, handler)


def router_security(secrets: str | None, tls: str | None) -> Security | None:
    """The router's side of a secure and/or TLS run from its directories (None: neither).

    Raises CredentialsError (or ValueError) naming the file that cannot be used.
    """
    if secrets is None and tls is None:
        return None
    fields: dict[str, object] = {}
    if secrets is not None:
        s = RunSecrets(Path(secrets))
        user, password = read_user_file(s.user_file("router"))
        try:
            acl = json.loads(s.acl.read_text())
        except (OSError, ValueError) as exc:
            raise CredentialsError(f"cannot read the ACL {s.acl}: {exc}") from None
        fields.update(user=user, password=password, dictionary=str(s.dictionary), acl=acl)
    if tls is not None:
        t = TlsFiles(Path(tls))
        for f in (t.certificate, t.private_key):
            if not f.is_file():
                raise CredentialsError(f"--tls {tls}: {f.name} is missing")
        fields.update(certificate=str(t.certificate), private_key=str(t.private_key))
    return Security(**fields)  # type: ignore[arg-type]


#: The router's threads with --realtime: above the recorder (5), below the loop's nodes.
ROUTER_RT_PRIORITY = 10


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.net.router", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", action="append", required=True, metavar="ENDPOINT",
                        help="endpoint to accept connections on, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="another router to connect to")
    parser.add_argument("--no-lowlatency", action="store_true",
                        help="use the universal transport with QoS (priorities) instead")
    parser.add_argument("--secrets", metavar="DIR", default=None,
                        help="authenticate clients (users.txt) and enforce acl.json from DIR")
    parser.add_argument("--tls", metavar="DIR", default=None,
                        help="certificate and key (router.pem, router.key) for tls/ endpoints")
    parser.add_argument("--realtime", action="store_true",
                        help="run the router's Zenoh threads under SCHED_FIFO 10: discovery, "
                             "liveliness and every hil attack query cross it, and a normal "
                             "process waits behind a loaded run's real-time threads")
    args = parser.parse_args(argv)
    stop = threading.Event()
    _install_stop_handlers(stop)
    try:
        router = Router(args.listen, args.connect, lowlatency=not args.no_lowlatency,
                        security=router_security(args.secrets, args.tls))
    except (ValueError, zenoh.ZError) as e:
        print(f"error: cannot start router: {e}", file=sys.stderr)
        return 2
    if args.realtime:
        from hil.sched import realtime_threads

        why = realtime_threads(ROUTER_RT_PRIORITY)
        how = f"under SCHED_FIFO {ROUTER_RT_PRIORITY}" if why is None else why
        print(f"router: Zenoh threads {how}", flush=True)
    print(f"router {router.zid} listening on {' '.join(router.listen)}", flush=True)
    serve(router, stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
