"""Writing a file so that no reader ever sees it half-written."""

from __future__ import annotations

import os
import secrets
from pathlib import Path


def write_atomic(path: str | os.PathLike[str], data: str | bytes, mode: int = 0o644,
                 durable: bool = False) -> None:
    """Replace ``path`` by a new file holding ``data`` (text is written as UTF-8).

    The data goes to a temporary file beside it, created with O_EXCL and ``mode`` (so an
    overwritten file also gets ``mode``: O_CREAT alone keeps an existing file's), which is
    then renamed over ``path``; a crash leaves either the old file or the new one.
    ``durable``: fsync before the rename (a key must survive a power cut too).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    blob = data.encode() if isinstance(data, str) else data
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
