"""Trust boundaries on the bus: Zenoh user/password authentication and access control.

Every process of a secure run authenticates to the router with its own user name (its
node name; ``supervisor`` and ``cli`` for the supervisor's and ``hil attack``'s sessions)
and a random per-run password; the router reads the dictionary of all of them. Its
access control is generated from the scenario as a **whitelist** (``default_permission:
deny``): each user may send (ingress) and receive (egress) exactly the messages of its
role, and nothing else, on any key:

* plant i puts ``agent/i/y`` and ``truth/i/x``, reads ``agent/i/uc``;
* gateway i puts ``agent/i/meas``, reads ``agent/i/{y,nack}``;
* controller i puts ``agent/i/{u,yhat,status,nack}``, reads ``agent/i/{meas,jam}`` and every
  yhat;
* the attacker hop puts ``agent/*/uc``, ``truth/*/ua`` and ``agent/*/jam`` (the jammer's
  state, hil.net.jam), reads meas, u and y, serves
  the queryable ``attacker/cmd``;
* the recorder reads everything, and is the only one that receives ``truth/**``;
* the supervisor puts ``control/start`` and watches health and liveliness;
* ``cli`` (``hil attack``) is the only one that may query ``attacker/cmd``;
* every node puts its own ``node/<name>/health`` and declares its own liveliness token.

Why a whitelist: Zenoh decides a message by whether a rule's key expression *includes*
the message's key. A deny list on ``agent/1/meas`` does not include a put on the
wildcard ``agent/*/meas``, which the router delivers to controller 1 all the same
(measured: a deny-list ACL let both ``agent/*/meas`` and ``**`` through). Under
default deny a put is allowed only if one of the sender's allow rules includes its key,
so a wildcard put is refused unless the sender owns every key it covers.

What Zenoh's ACL cannot enforce (1.x: subjects are user names, interfaces, TLS
certificate common names, link protocols and zids; messages are put, delete, queries,
replies, declarations and liveliness): the payload (the agent id inside a message, the
values, rates: HMAC and the controllers' checks stay the end-to-end defense), traffic
that does not cross the router (peers with direct links: secure runs use clients only),
and anything against the router itself (it holds the dictionary; a compromised router
sees and may forge everything). Declarations (who subscribes to what) are visible to all
users of the run: they carry no data. Without TLS the traffic, though authenticated at
connection time, is plain text on the wire.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from hil.net import keyexpr as kx
from hil.net.session import Security

START = kx.singleton("control")
READ_ONLY = ("observer",)  # a watcher: may read everything except the truth

#: Declarations the router forwards to clients (a publisher learns whether anyone
#: subscribes): metadata, allowed to every user on every key of the run.
DECLARATIONS = ("declare_subscriber", "declare_queryable", "liveliness_token",
                "declare_liveliness_subscriber")


@dataclass(frozen=True)
class Right:
    """One allowed kind of ``message`` on ``key`` (relative to the run prefix).

    ``ingress``: what the user sends to the router; ``egress``: what the router forwards
    to it (reads are egress: a subscription to ``**`` is allowed to be declared, but only
    the keys of the user's egress rights are delivered).
    """

    flow: str
    message: str
    key: str


def _sends(message: str, *keys: str) -> list[Right]:
    return [Right("ingress", message, k) for k in keys]


def _reads(*keys: str) -> list[Right]:
    """Subscribe to and receive puts on ``keys``."""
    return [*_sends("declare_subscriber", *keys), *(Right("egress", "put", k) for k in keys)]


def _node(name: str) -> list[Right]:
    """What every node process does: health, liveliness token, the start message."""
    return [*_sends("put", kx.node_channel(name, "health")),
            *_sends("liveliness_token", kx.node_channel(name, "alive")), *_reads(START)]


def rights(n: int) -> dict[str, list[Right]]:
    """Every user of a run with n agents and what it may do (see the module docstring)."""
    out: dict[str, list[Right]] = {}
    for i in range(1, n + 1):
        a = partial(kx.agent_channel, i)
        out[f"plant-{i}"] = [*_sends("put", a("y"), kx.truth_channel(i, "x")), *_reads(a("uc"))]
        out[f"gateway-{i}"] = [*_sends("put", a("meas")), *_reads(a("y"), a("nack"))]
        out[f"controller-{i}"] = [*_sends("put", a("u"), a("yhat"), a("status"), a("nack")),
                                  *_reads(a("meas"), a("jam"), kx.every("agent", "yhat"))]
    cmd = kx.singleton("attacker")
    out["attacker"] = [*_sends("put", kx.every("agent", "uc"), kx.every("truth", "ua"),
                               kx.every("agent", "jam")),  # the sensor-link jammer's state
                       *_reads(*(kx.every("agent", leaf) for leaf in ("meas", "u", "y"))),
                       *_sends("declare_queryable", cmd), *_sends("reply", cmd),
                       Right("egress", "query", cmd)]
    out["recorder"] = _reads("**")
    for name in list(out):
        out[name] += _node(name)
    alive = kx.every("node", "alive")
    out["supervisor"] = [*_sends("put", START),
                         *_reads(START, kx.every("node", "health")),
                         *_sends("declare_liveliness_subscriber", alive),
                         *_sends("liveliness_query", alive), Right("egress", "reply", alive)]
    out["cli"] = [*_sends("query", cmd), Right("egress", "reply", cmd)]
    for watcher in READ_ONLY:  # hil nodes / echo / hz: the bus and who is alive on it
        out[watcher] = [*_sends("declare_subscriber", "**"),
                        *(Right("egress", "put", k) for k in ("agent/**", "node/**",
                                                              "control/**")),
                        *_sends("liveliness_query", alive), Right("egress", "reply", alive)]
    for name in out:
        out[name] += [Right("egress", m, "**") for m in DECLARATIONS]
    return out


def users(n: int) -> list[str]:
    """Every user name of a run with n agents (the node names, supervisor, cli, watchers)."""
    return list(rights(n))


def acl_config(run_id: str, n: int) -> dict:
    """The router's ``access_control`` section: deny by default, one policy per user
    allowing exactly its rights (identical rights share one rule)."""
    rule_ids: dict[Right, str] = {}
    rules, subjects, policies = [], [], []
    for user, granted in rights(n).items():
        ids = []
        for r in dict.fromkeys(granted):
            if r not in rule_ids:
                rule_ids[r] = f"r{len(rule_ids)}"
                rules.append({"id": rule_ids[r], "permission": "allow", "flows": [r.flow],
                              "messages": [r.message], "key_exprs": [f"hil/{run_id}/{r.key}"]})
            ids.append(rule_ids[r])
        subjects.append({"id": f"u-{user}", "usernames": [user]})
        policies.append({"id": f"p-{user}", "rules": ids, "subjects": [f"u-{user}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to a file only the owner can read (created 0600, never wider)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def write_credentials(path: str | Path, names: Iterable[str]) -> dict[str, str]:
    """A fresh random password per user, written as the router's dictionary (0600)."""
    creds = {u: secrets.token_urlsafe(18) for u in names}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    _write_private(p, "".join(f"{u}:{pw}\n" for u, pw in creds.items()))
    return creds


def read_credentials(path: str | Path) -> dict[str, str]:
    """Parse a dictionary file written by write_credentials."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if ":" in line:
            u, pw = line.split(":", 1)
            out[u] = pw
    return out


class CredentialsError(ValueError):
    """A credentials file is missing or unreadable: the message names it."""


@dataclass(frozen=True)
class RunSecrets:
    """The secrets of one secure run in one private directory (0700, files 0600):
    ``users.txt`` (the router's dictionary), ``<user>.cred`` (one ``user:password`` line
    per process: a node gets only its own file) and ``acl.json`` (the router's ACL)."""

    dir: Path

    @property
    def dictionary(self) -> Path:
        return self.dir / "users.txt"

    @property
    def acl(self) -> Path:
        return self.dir / "acl.json"

    def user_file(self, user: str) -> Path:
        return self.dir / f"{user}.cred"

    @property
    def ca(self) -> Path:
        """A copy of a TLS run's CA certificate (public) for the clients of the run."""
        return self.dir / "ca.pem"

    def security(self, user: str) -> Security | None:
        """The client side for ``user``: its credentials and the CA, those that exist
        (None for a plain run)."""
        cred, ca = self.user_file(user), self.ca
        if not cred.exists() and not ca.exists():
            return None
        login = read_user_file(cred) if cred.exists() else (None, None)
        return Security(user=login[0], password=login[1],
                        root_ca=str(ca) if ca.exists() else None)

    @classmethod
    def create(cls, d: str | Path, run_id: str, n: int) -> RunSecrets:
        """Fresh passwords for every user of the run (and the router's own), and the ACL."""
        s = cls(Path(d))
        s.dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        s.dir.chmod(0o700)  # mkdir's mode is masked by the umask, and ignored if it exists
        creds = write_credentials(s.dictionary, [*users(n), "router"])
        for user, pw in creds.items():
            _write_private(s.user_file(user), f"{user}:{pw}\n")
        _write_private(s.acl, json.dumps(acl_config(run_id, n)))
        return s


def read_user_file(path: str | Path) -> tuple[str, str]:
    """(user, password) from a ``user:password`` file; a bad file is one line naming it."""
    try:
        line = Path(path).read_text().strip()
    except OSError as exc:
        raise CredentialsError(f"cannot read credentials {path}: {exc.strerror}") from None
    user, sep, pw = line.partition(":")
    if not sep or not user or not pw or "\n" in line:
        raise CredentialsError(f"credentials {path}: expected one line user:password")
    return user, pw


def client_security(credentials: str | Path | None,
                    tls_ca: str | None) -> Security | None:
    """A client's side of a secure and/or TLS run from a ``user:password`` file and the
    router's CA certificate (None when neither is given); a bad file is CredentialsError."""
    if credentials is None and tls_ca is None:
        return None
    user, password = read_user_file(credentials) if credentials else (None, None)
    return Security(user=user, password=password, root_ca=tls_ca)


def usrpwd(user: str, password: str, dictionary: str | Path | None = None) -> dict:
    """The ``transport/auth/usrpwd`` section of a node (or, with a dictionary, the router)."""
    d: dict[str, str] = {"user": user, "password": password}
    if dictionary is not None:
        d["dictionary_file"] = str(dictionary)
    return d
