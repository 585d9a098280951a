"""Fill numba's on-disk kernel cache exactly as the node processes call the kernels.

Each node kind's own ``warm_up`` is run on agent 1 (every agent's kernels have the same
types), so the signatures compiled are the ones a node process uses (the warm-up must call
them with the run's very types: a read-only array is another type to numba, and
tests/e2e/test_parts.py checks that the real path adds no signature). Run once before a
run's nodes start (``hil run`` does, and the image build), it turns 17 processes compiling
the same kernels at once into one compile, after which each node loads them from the cache:
measured on 2 cores with an empty cache (case A, 100 Hz), start-up took 24-26 s, 10 s of
it compiling, and no node compiled after t0 (before, five did, and missed up to 61% of
their deadlines).

With a warm cache the warm-up itself costs 2-3 s of start-up (imports and loading), so
``warm_if_cold`` skips it when a stamp says this code was warmed already: numba keys its
entries by each source file's modification time, the interpreter and the CPU, and so does
the stamp (a deleted numba cache behind a present stamp only costs the old slow start).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path

from hil.scenario.cache import cache_root
from hil.scenario.load import Scenario

WARM_KINDS = ("plant", "gateway", "controller", "attacker")


def warm_kernels(sc: Scenario) -> None:
    """Design ``sc``'s agents (cached on disk) and run each node kind's warm-up once."""
    from hil.net import keys
    from hil.nodes import node_class
    from hil.nodes.base import NodeArgs
    from hil.nodes.protocol import PER_AGENT

    sc.designs  # noqa: B018 - computes (and caches) every agent's gains
    with tempfile.TemporaryDirectory(prefix="hil-warm-") as key_dir:
        keys.generate(key_dir, sc.n)
        for kind in WARM_KINDS:
            agent = 1 if kind in PER_AGENT else None
            node_class(kind)(NodeArgs(kind, sc.path, "warm", agent, keys=key_dir), sc).warm_up()


def _stamp() -> Path:
    """The stamp file of this code's warm kernel cache (see the module's docstring)."""
    import hil

    parts = [sys.prefix, sys.version, platform.machine(), platform.processor(),
             metadata.version("numba"),
             os.environ.get("NUMBA_CACHE_DIR", "")]
    for path in sorted(Path(hil.__file__).parent.rglob("*.py")):
        parts.append(f"{path}:{path.stat().st_mtime_ns}")
    digest = hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]
    return cache_root() / "kernels" / digest


def is_warm() -> bool:
    """Whether this code's kernels are in numba's cache already (by its stamp)."""
    return _stamp().exists() and not os.environ.get("HIL_NO_CACHE")


def warm_if_cold(sc: Scenario) -> bool:
    """``warm_kernels`` unless this code was warmed already; True when it ran."""
    if is_warm():
        return False
    warm_kernels(sc)
    mark_warm()
    return True


def mark_warm() -> None:
    """Say that this code's kernels are in numba's cache (``warm_kernels`` just ran)."""
    stamp = _stamp()
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.touch()
    except OSError:
        pass  # an unwritable cache only costs the warm-up again next time
