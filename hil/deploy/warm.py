"""Fill the on-disk caches a node needs, without a network: run at image build time.

    python -m hil.deploy.warm SCENARIO [SCENARIO ...]

Two caches make a node start fast, and both are filled here for the given scenarios:

* the observer-gain designs (hil.scenario.cache, about 1 s an agent to compute);
* numba's compiled per-tick kernels (``NUMBA_CACHE_DIR``), exactly as the nodes call them:
  each kind's own ``warm_up`` is run on agent 1, so the signatures compiled are the ones a
  node process uses (``hil sim`` alone compiles the simulator's loop, whose calls into the
  kernels may be typed differently).

Without this, each of a run's containers would compile for seconds on first start, all at
once. numba's cache is keyed by CPU model: on a host with another CPU the kernels are
compiled once more, on first use, and cached again.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence


def warm(path: str) -> float:
    """Design ``path``'s agents and warm every node kind's kernels; returns the seconds."""
    from hil.nodes.warm import warm_kernels
    from hil.scenario.tick import load_for_run

    t = time.perf_counter()
    warm_kernels(load_for_run(path))
    return time.perf_counter() - t


def main(argv: Sequence[str] | None = None) -> int:
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print("usage: python -m hil.deploy.warm SCENARIO [SCENARIO ...]", file=sys.stderr)
        return 2
    for p in paths:
        print(f"warm: {p} in {warm(p):.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
