"""Stacking heterogeneous agents into padded arrays so one numpy call serves all N.

Agent i has m_i states; every agent shares the output dimension p (output consensus needs
it). State arrays are padded with zeros to M = max m_i; padded rows and columns of every
matrix are zero, so padded states stay at zero and never leak into outputs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Array = np.ndarray


def pad_stack(mats: Sequence[Array], rows: int, cols: int) -> Array:
    """Stack 2-D matrices into an (N, rows, cols) array, zero-padded at the bottom/right."""
    out = np.zeros((len(mats), rows, cols))
    for k, M in enumerate(mats):
        M = np.atleast_2d(M)
        out[k, : M.shape[0], : M.shape[1]] = M
    return out


def pad_vectors(vecs: Sequence[Array], size: int) -> Array:
    """Stack 1-D vectors into an (N, size) array, zero-padded at the end."""
    out = np.zeros((len(vecs), size))
    for k, v in enumerate(vecs):
        v = np.ravel(v)
        out[k, : v.size] = v
    return out


def matvec(M: Array, v: Array) -> Array:
    """Batched matrix-vector product: (N, r, c) x (N, c) -> (N, r)."""
    return np.einsum("nij,nj->ni", M, v)


def dot(a: Array, b: Array) -> Array:
    """Batched inner product: (N, k) . (N, k) -> (N,)."""
    return np.einsum("ni,ni->n", a, b)
