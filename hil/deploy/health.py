"""The container health check: is this container's node live on the run's router?

    python -m hil.deploy.health [--node NAME] [--run-id ID] [--connect EP] [--timeout S]

Options default to the environment the compose file sets (``HIL_NODE``, ``HIL_RUN_ID``,
``HIL_CONNECT``). Exit 0 (healthy) or 1 (unhealthy), with one line saying why, as Docker's
HEALTHCHECK expects.

Why liveliness and not "the process exists": a node declares its token
``hil/<run>/node/<name>/alive`` only once its session is open, its subscriptions are
declared and its kernels are warm, i.e. once it is ready for the start message; the token
disappears when the node stops. Asking the router for it therefore checks, from outside
the node, the node and its path to the router together, with the same key the supervisor
waits for. The router itself is healthy when it accepts a Zenoh session. One limitation:
a frozen (not dead) process keeps its token until Zenoh's lease expires (10 s).

A container without ``HIL_NODE`` (someone running ``hil sim`` in the image) is reported
healthy: there is no node to check.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

DEFAULT_TIMEOUT_S = 3.0
ROUTER = "router"


def check(node: str, run_id: str, endpoint: str, timeout: float) -> tuple[bool, str]:
    """(healthy, reason) for ``node`` of run ``run_id`` on the router at ``endpoint``."""
    import zenoh

    from hil.net import keyexpr as kx
    from hil.net.session import make_config

    try:
        session = zenoh.open(make_config("client", connect=[endpoint], lowlatency=False))
    except (zenoh.ZError, ValueError) as exc:
        return False, f"cannot reach the router at {endpoint}: {exc}"
    try:
        if node == ROUTER:
            return True, f"router at {endpoint} accepts sessions"
        key = kx.node_key(run_id, node, "alive")
        live = [r for r in session.liveliness().get(key, timeout=timeout) if r.ok is not None]
        return (True, f"{node} is live") if live else (False, f"no liveliness token {key}")
    finally:
        session.close()


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    env = os.environ.get
    p = argparse.ArgumentParser(prog="python -m hil.deploy.health", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--node", default=env("HIL_NODE"), help="node name (default $HIL_NODE)")
    p.add_argument("--run-id", default=env("HIL_RUN_ID"), help="run id (default $HIL_RUN_ID)")
    p.add_argument("--connect", default=env("HIL_CONNECT", "tcp/router:7447"),
                   help="router endpoint (default $HIL_CONNECT, else tcp/router:7447)")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                   help="seconds to wait for the router's answer")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(argv)
    if not args.node:
        print("healthy: not a node container (HIL_NODE is not set)")
        return 0
    if args.node != ROUTER and not args.run_id:
        print("unhealthy: HIL_RUN_ID is not set")
        return 1
    ok, why = check(args.node, args.run_id or "", args.connect, args.timeout)
    print(f"{'healthy' if ok else 'unhealthy'}: {why}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
