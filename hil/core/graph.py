"""The communication graph of assumption A3 and its Laplacian L_s (Section Sim)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

Array = np.ndarray


@dataclass(frozen=True)
class Graph:
    """A weighted digraph given by its Laplacian L_s (N x N).

    Row i of L_s says whom agent i listens to: L_s[i, j] < 0 means agent i receives yhat_j,
    and the consensus law (control_matrix_observer) is u^n_i = -K sum_j L_s[i, j] yhat_j.
    """

    laplacian: Array

    def __post_init__(self) -> None:
        L = np.asarray(self.laplacian, dtype=float)
        if L.ndim != 2 or L.shape[0] != L.shape[1]:
            raise ValueError(f"the Laplacian must be square, got shape {L.shape}")
        if not np.all(np.isfinite(L)):
            raise ValueError("the Laplacian has a NaN or infinite entry")
        off = L - np.diag(np.diag(L))
        if np.any(off > 0):
            i, j = np.argwhere(off > 0)[0]
            raise ValueError(f"off-diagonal entry L[{i + 1},{j + 1}] = {L[i, j]} is positive")
        if not np.allclose(L.sum(axis=1), 0.0, atol=1e-9):
            i = int(np.argmax(np.abs(L.sum(axis=1))))
            raise ValueError(f"row {i + 1} of the Laplacian does not sum to zero")
        object.__setattr__(self, "laplacian", L)

    @classmethod
    def from_edges(cls, n: int, edges: list[tuple[int, int]] | list[list[float]]) -> Graph:
        """Build from 1-based directed edges (j, i[, w]): information flows from j to i."""
        L = np.zeros((n, n))
        for e in edges:
            j, i = int(e[0]), int(e[1])
            w = float(e[2]) if len(e) > 2 else 1.0
            if not (1 <= i <= n and 1 <= j <= n) or i == j:
                raise ValueError(f"edge {list(e)} is not between two distinct agents 1..{n}")
            if w <= 0:
                raise ValueError(f"edge {list(e)} has a non-positive weight")
            L[i - 1, j - 1] -= w
            L[i - 1, i - 1] += w
        return cls(L)

    @property
    def n(self) -> int:
        return self.laplacian.shape[0]

    def neighbours(self, i: int) -> list[int]:
        """0-based indices of the agents whose yhat agent i (0-based) needs."""
        row = self.laplacian[i]
        return [j for j in range(self.n) if j != i and row[j] != 0.0]

    def strongly_connected(self) -> bool:
        """Assumption A3: every agent reaches every other one."""
        adj = csr_matrix((self.laplacian - np.diag(np.diag(self.laplacian))) != 0)
        count, _ = connected_components(adj, directed=True, connection="strong")
        return bool(count == 1)

    def balanced(self) -> bool:
        """In-degree equals out-degree at every node (columns of L_s sum to zero too)."""
        return bool(np.allclose(self.laplacian.sum(axis=0), 0.0, atol=1e-9))


def random_strongly_connected(n: int, extra_edges: int, rng: np.random.Generator) -> Graph:
    """A directed ring (so strongly connected) plus ``extra_edges`` random chords."""
    edges = {(i, (i % n) + 1) for i in range(1, n + 1)}
    while len(edges) < n + extra_edges:
        j, i = (int(v) for v in rng.integers(1, n + 1, size=2))
        if i != j:
            edges.add((j, i))
    return Graph.from_edges(n, sorted(edges))
