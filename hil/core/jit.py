"""Compilation of the per-tick kernels with numba, and the small linear algebra they share.

The per-tick mathematics of the core is written once, as loops over plain arrays, and
compiled with numba (``cache=True``: compiled once per machine, then loaded in ~0.5 s). The
core classes call these kernels one tick at a time (a network node, N = 1); the simulator
calls the same kernels from a compiled loop over ticks. Both therefore compute the same
floating-point operations in the same order. Set HIL_NO_JIT=1 to run them as plain Python
(slow; for debugging).
"""

from __future__ import annotations

import os

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None

ENABLED = njit is not None and not os.environ.get("HIL_NO_JIT")


def jit(fn):
    """Compile ``fn`` with numba (no fastmath: IEEE semantics, deterministic)."""
    if not ENABLED:
        return fn
    return njit(cache=True, nogil=True)(fn)


@jit
def mv_add(M, v, out):
    """out[k] += M[k] @ v[k]."""
    n, r, c = M.shape
    for k in range(n):
        for i in range(r):
            s = 0.0
            for j in range(c):
                s += M[k, i, j] * v[k, j]
            out[k, i] += s


@jit
def mv(M, v, out):
    """out[k] = M[k] @ v[k] for every agent k: (N, r, c) x (N, c) -> (N, r)."""
    out[:] = 0.0
    mv_add(M, v, out)


@jit
def norm_rows(a, out):
    """out[k] = ||a[k]||_2."""
    n, m = a.shape
    for k in range(n):
        s = 0.0
        for j in range(m):
            s += a[k, j] * a[k, j]
        out[k] = np.sqrt(s)
