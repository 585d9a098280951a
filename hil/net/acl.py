"""Trust boundaries on the bus: Zenoh user/password authentication and access control.

Generated from the scenario so that, on the router, only gateway i may put agent/i/meas,
only plant i agent/i/y and truth/i/x, only controller i agent/i/{u,yhat,status}, only the
attacker hop agent/*/uc and truth/*/ua, only the supervisor control/start, only the recorder
may subscribe to truth/**, and only the supervisor and the attack CLI may query
attacker/cmd. Every process authenticates with its own user name (its node name) and a
random per-run password from a dictionary file the router reads.

The boundary holds only where traffic crosses the router: nodes must run as Zenoh clients
of it (peers that connect to each other directly bypass its access control). HMAC on the
measurements stays the end-to-end defense; ACL keeps a compromised process from even
putting on keys it does not own.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

READ_ONLY = ("observer",)  # a watcher: may subscribe to everything except the truth


@dataclass(frozen=True)
class Grant:
    """Only ``users`` may exchange ``message`` on ``key`` (relative to the run prefix).

    ``ingress`` filters what a process sends to the router, ``egress`` what the router
    forwards to it (needed for reads: a subscription to ``hil/<run>/**`` is broader than a
    rule on ``truth/**``, so the declaration alone cannot be refused).
    """

    key: str
    message: str
    users: tuple[str, ...]
    flow: str = "ingress"


def users(n: int) -> list[str]:
    """Every user name of a run with n agents (also the node names)."""
    per_agent = [f"{kind}-{i}" for i in range(1, n + 1)
                 for kind in ("plant", "gateway", "controller")]
    return [*per_agent, "attacker", "recorder", "supervisor", "cli", *READ_ONLY]


def grants(n: int) -> list[Grant]:
    """The exclusive rights of each process (see the module docstring)."""
    out: list[Grant] = []
    for i in range(1, n + 1):
        out += [Grant(f"agent/{i}/y", "put", (f"plant-{i}",)),
                Grant(f"truth/{i}/x", "put", (f"plant-{i}",)),
                Grant(f"agent/{i}/meas", "put", (f"gateway-{i}",))]
        out += [Grant(f"agent/{i}/{leaf}", "put", (f"controller-{i}",))
                for leaf in ("u", "yhat", "status")]
    out += [Grant("agent/*/uc", "put", ("attacker",)), Grant("truth/*/ua", "put", ("attacker",)),
            Grant("truth/**", "declare_subscriber", ("recorder",)),
            Grant("truth/**", "put", ("recorder",), "egress"),
            Grant("control/start", "put", ("supervisor",)),
            Grant("attacker/cmd", "query", ("supervisor", "cli"))]
    return out


def acl_config(run_id: str, n: int) -> dict:
    """The router's ``access_control`` section: allow by default, deny everyone but the
    owner on each exclusive key."""
    everyone = users(n)
    rules, subjects, policies = [], [], []
    for k, g in enumerate(grants(n)):
        denied = [u for u in everyone if u not in g.users]
        rules.append({"id": f"r{k}", "permission": "deny", "flows": [g.flow],
                      "messages": [g.message], "key_exprs": [f"hil/{run_id}/{g.key}"]})
        subjects.append({"id": f"s{k}", "usernames": denied})
        policies.append({"id": f"p{k}", "rules": [f"r{k}"], "subjects": [f"s{k}"]})
    return {"enabled": True, "default_permission": "allow", "rules": rules,
            "subjects": subjects, "policies": policies}


def write_credentials(path: str | Path, names: Iterable[str]) -> dict[str, str]:
    """A fresh random password per user, written as the router's dictionary (0600)."""
    creds = {u: secrets.token_urlsafe(18) for u in names}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.writelines(f"{u}:{pw}\n" for u, pw in creds.items())
    return creds


def read_credentials(path: str | Path) -> dict[str, str]:
    """Parse a dictionary file written by write_credentials."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if ":" in line:
            u, pw = line.split(":", 1)
            out[u] = pw
    return out


def usrpwd(user: str, password: str, dictionary: str | Path | None = None) -> dict:
    """The ``transport/auth/usrpwd`` section of a node (or, with a dictionary, the router)."""
    d: dict[str, str] = {"user": user, "password": password}
    if dictionary is not None:
        d["dictionary_file"] = str(dictionary)
    return d
