"""The live view's ``HOST:PORT`` (``hil run --foxglove``): parsed and checked before a run
starts, in a module light enough for the command line to import at once."""

from __future__ import annotations

import socket

DEFAULT_ADDRESS = "127.0.0.1:8765"


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) -> (host, port); ValueError says why not."""
    host, sep, port = text.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r} is not HOST:PORT with a port in 1..65535 "
                         f"(e.g. {DEFAULT_ADDRESS})")
    return host, int(port)


def url(host: str, port: int) -> str:
    """What to type into Foxglove's "Open connection" -> "Foxglove WebSocket"."""
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


def check_bindable(host: str, port: int) -> None:
    """Fail early, before a run starts, when the server could not listen there: a port in
    use or an address this host does not have (OSError, with the reason)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise OSError(f"{host}: {exc.strerror}") from None
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as s:
        # The SDK's server binds with SO_REUSEADDR too: a port in TIME_WAIT is free to it.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
