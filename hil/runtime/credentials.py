"""The secrets of a run: which key files its gateways and controllers use, and, for a
``--secure`` or ``--tls`` run, the router's credentials, ACL and CA (hil.net.acl, hil.net.tls).

Key files: ``--keys DIR``, else ``keys/`` if it holds every agent's key, else (when this host
runs both gateways and controllers, the only key holders) fresh per-run keys in a private
temporary directory. The health key (hil.net.healthauth): the file ``HIL_HEALTH_KEY_FILE``
names, else, for a run this host runs whole, a fresh one in the run's secrets directory;
a run split across hosts without a shared file has unsigned health. Whatever this makes
for the run is removed by ``close``.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import warnings
from pathlib import Path

from rich.console import Console

from hil.errors import UserError
from hil.net import healthauth, tls
from hil.net import keys as keyfiles
from hil.net.acl import RunSecrets
from hil.nodes.protocol import KINDS
from hil.runtime import runfile

KEY_USERS = frozenset({"gateway", "controller"})


class RunCredentials:
    """Key files and router secrets of one run (see the module docstring)."""

    def __init__(self, run_id: str, n: int, kinds: tuple[str, ...], console: Console) -> None:
        self.run_id, self.n, self.kinds, self.console = run_id, n, kinds, console
        self.secrets: RunSecrets | None = None
        self._tmp_keys: str | None = None
        self._health_dir: Path | None = None

    def key_dir(self, given: str | None) -> str | None:
        """The key directory the local nodes use; None when none of them holds a key."""
        users = KEY_USERS & set(self.kinds)
        if not users:
            return None
        candidate = given or str(keyfiles.DEFAULT_DIR)
        if given or all(keyfiles.key_path(candidate, i).exists() for i in range(1, self.n + 1)):
            self._check_keys(candidate)
            return candidate
        if users != KEY_USERS:
            raise UserError("gateways and controllers run on different hosts: give both the "
                            "same key files with --keys DIR (make them with: hil keys gen "
                            f"--agents {self.n})")
        self._tmp_keys = tempfile.mkdtemp(prefix="hil-keys-")
        keyfiles.generate(self._tmp_keys, self.n)
        return self._tmp_keys

    def _check_keys(self, d: str) -> None:
        """Every agent's key must load; loose permissions are one warning line for the
        directory (each node also says it once in its own log)."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", keyfiles.KeyFilePermissionWarning)
            for i in range(1, self.n + 1):
                try:
                    keyfiles.load_key(d, i)
                except keyfiles.KeyFileError as exc:
                    raise UserError(str(exc)) from None
        if caught:
            self.console.print(f"[yellow]warning:[/] {len(caught)} of {self.n} key files in "
                               f"{d} are readable by group or others; run: chmod 600 {d}/*.key",
                               highlight=False)

    def protect(self, listen: str, secure: bool, tls_dir: str | None) -> tuple[str, list[str]]:
        """A secure or TLS run's endpoint and router options; writes the run's secrets
        (passwords, ACL, a copy of the CA) to a private directory."""
        if not (secure or tls_dir):
            return listen, []
        d = runfile.secrets_dir(self.run_id)
        try:
            d.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # as runfile.write
            if secure:
                self.secrets = RunSecrets.create(d, self.run_id, self.n)
            else:
                self.secrets = RunSecrets(d)
                d.mkdir(mode=0o700, parents=True, exist_ok=True)
            opts = ["--secrets", str(d)] if secure else []
            if tls_dir:
                files = tls.prepare(tls_dir, [tls.host_of(listen), socket.gethostname()])
                shutil.copyfile(files.ca, self.secrets.ca)
                listen, opts = tls.as_tls(listen), [*opts, "--tls", tls_dir]
        except OSError as exc:
            raise UserError(f"cannot write the run's credentials in {d}: {exc}") from None
        except tls.TlsError as exc:
            raise UserError(str(exc)) from None
        return listen, opts

    def health_key(self, joins: bool) -> tuple[Path | None, bytes | None]:
        """The run's health key file and key: ``HIL_HEALTH_KEY_FILE``'s, else a fresh one
        when this host runs the whole run (not ``joins`` an existing router), else none
        (said once: the other hosts' nodes could not verify against a key made here)."""
        given = os.environ.get(healthauth.KEY_ENV)
        if given:
            try:
                key, loose = healthauth.load_key(given)
            except healthauth.HealthKeyError as exc:
                raise UserError(str(exc)) from None
            if loose:
                self.console.print(f"[yellow]warning:[/] {loose}", highlight=False)
            return Path(given), key
        if joins or set(self.kinds) != set(KINDS):
            self.console.print("[yellow]warning:[/] health documents unsigned: a run split "
                               f"across hosts shares a health key file through "
                               f"{healthauth.KEY_ENV} (README, Security)", highlight=False)
            return None, None
        d = runfile.secrets_dir(self.run_id)
        try:
            d.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # as runfile.write
            d.mkdir(mode=0o700, exist_ok=True)
            path = healthauth.make_key(d)
        except OSError as exc:
            raise UserError(f"cannot write the run's health key in {d}: {exc}") from None
        self._health_dir = d
        return path, healthauth.load_key(path)[0]

    def close(self) -> None:
        """Remove what this run made: its secrets directory and its temporary keys."""
        for made in (self.secrets.dir if self.secrets else None, self._tmp_keys,
                     self._health_dir):
            if made is not None:
                shutil.rmtree(Path(made), ignore_errors=True)
