"""Per-agent HMAC key files: ``<dir>/agent-<i>.key``, 32 random bytes as one line of hex.

One key per agent, shared by that agent's gateway (signs) and controller (verifies), so a
compromised key of one agent cannot forge another agent's measurements. Files are created
with mode 0600 from the start (``os.open`` with the mode, never chmod after the fact, so
there is no window in which another user could read them). Loading warns, without
failing, when a file is group- or world-readable: a lab machine with loose permissions
should still run, but the user should hear about it.
"""

from __future__ import annotations

import os
import secrets
import stat
import warnings
from pathlib import Path

from hil.files import write_atomic

DEFAULT_DIR = Path("keys")
KEY_BYTES = 32
_MAX_FILE_BYTES = 4096  # a key file is 65 bytes; never slurp an arbitrary large file


class KeyFileError(ValueError):
    """A key file that is missing, unreadable or malformed (message: one line, names it)."""


class KeyFileExistsError(KeyFileError):
    """``generate`` would overwrite an existing key file."""


class KeyFilePermissionWarning(UserWarning):
    """A key file readable by group or others."""


def key_path(directory: str | os.PathLike[str], agent: int) -> Path:
    """Where agent ``agent``'s key lives."""
    return Path(directory) / f"agent-{agent}.key"


def generate(directory: str | os.PathLike[str] = DEFAULT_DIR, n: int = 1,
             overwrite: bool = False) -> list[Path]:
    """Write fresh keys for agents 1..n and return their paths.

    Refuses (KeyFileExistsError, nothing written) if any target exists and ``overwrite`` is
    false, so a partial set of old and new keys never arises by accident.
    """
    if n < 1:
        raise KeyFileError(f"number of agents must be at least 1, got {n}")
    d = Path(directory)
    paths = [key_path(d, i) for i in range(1, n + 1)]
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise KeyFileExistsError(f"{existing[0]} exists ({len(existing)} of {n} key files exist); "
                           "refusing to overwrite")
    try:
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        for p in paths:
            write_key_file(p)
    except OSError as e:
        raise KeyFileError(f"{e.filename or d}: cannot write key file: {e.strerror}") from None
    return paths


def write_key_file(path: str | os.PathLike[str]) -> Path:
    """A fresh random key (KEY_BYTES, as one line of hex) in a new 0600 file at ``path``."""
    _write_private(Path(path), secrets.token_bytes(KEY_BYTES).hex() + "\n")
    return Path(path)


def _write_private(path: Path, text: str) -> None:
    """Atomically replace ``path`` by a new 0600 file holding ``text`` (an overwritten key
    also gets 0600; a crash never leaves a half-written key)."""
    write_atomic(path, text, mode=0o600, durable=True)


def permission_warning(path: str | os.PathLike[str]) -> str | None:
    """A one-line warning if ``path`` is readable by group or others, else None."""
    mode = stat.S_IMODE(os.stat(path).st_mode)
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        return (f"{path}: key file mode is {mode:04o}, readable by group or others; "
                f"run: chmod 600 {path}")
    return None


def load_key(directory: str | os.PathLike[str], agent: int) -> bytes:
    """Read agent ``agent``'s key; KeyFileError if unusable, a warning if too readable."""
    return read_key_file(key_path(directory, agent))


def read_key_file(path: str | os.PathLike[str],
                  missing: str = "create keys with: hil keys gen --agents N") -> bytes:
    """The key in one key file (``missing``: what to do when there is none); KeyFileError
    if unusable, a KeyFilePermissionWarning if too readable."""
    path = Path(path)
    text = _read_small(path, missing)
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise KeyFileError(f"{path}: not a hex key (expected {2 * KEY_BYTES} hex digits)") from None
    if len(key) < KEY_BYTES:
        raise KeyFileError(f"{path}: key is {len(key)} bytes, at least {KEY_BYTES} are required")
    msg = permission_warning(path)
    if msg:
        warnings.warn(msg, KeyFilePermissionWarning, stacklevel=2)
    return key


def _read_small(path: Path, missing: str) -> str:
    """The file's text, or a KeyFileError that says what went wrong with which file."""
    try:
        with open(path, "rb") as f:
            raw = f.read(_MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise KeyFileError(f"{path}: key file missing ({missing})") from None
    except OSError as e:
        raise KeyFileError(f"{path}: cannot read key file: {e.strerror}") from None
    if len(raw) > _MAX_FILE_BYTES:
        raise KeyFileError(f"{path}: not a key file (larger than {_MAX_FILE_BYTES} bytes)")
    try:
        return raw.decode("ascii")
    except UnicodeDecodeError:
        raise KeyFileError(f"{path}: not a hex key (non-ASCII content)") from None
