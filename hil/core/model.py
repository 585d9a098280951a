"""Agent models: the linear agents of (model_complete) and their system-theoretic checks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

Array = np.ndarray


@dataclass(frozen=True)
class AgentModel:
    """One agent of (model_complete): x' = A x + B u^c, y = C x.

    ``A`` is m x m, ``B`` is m x p and ``C`` is p x m; u^c = u + u^a is (attack_ip).
    """

    A: Array
    B: Array
    C: Array

    def __post_init__(self) -> None:
        A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (self.A, self.B, self.C))
        m = A.shape[0]
        if A.shape != (m, m):
            raise ValueError(f"A must be square, got {A.shape}")
        if B.shape[0] != m:
            raise ValueError(f"B must have {m} rows (as A), got {B.shape}")
        if C.shape[1] != m:
            raise ValueError(f"C must have {m} columns (as A), got {C.shape}")
        if C.shape[0] != B.shape[1]:
            raise ValueError(f"C has {C.shape[0]} outputs but B has {B.shape[1]} inputs")
        for name, M in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(M)):
                raise ValueError(f"{name} has a NaN or infinite entry")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)

    @property
    def m(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def p(self) -> int:
        """Input and output dimension (square systems, as passivity needs)."""
        return self.B.shape[1]

    def transfer(self, w: Array) -> Array:
        """Frequency response G(jw) = C (jwI - A)^-1 B, shape (len(w), p, p)."""
        eye = np.eye(self.m)
        return np.stack([self.C @ np.linalg.solve(1j * wk * eye - self.A, self.B) for wk in w])


def zoh(A: Array, B: Array, dt: float) -> tuple[Array, Array]:
    """Exact zero-order-hold discretisation: x_{k+1} = Ad x_k + Bd u_k with u held over dt."""
    m, q = B.shape
    M = np.zeros((m + q, m + q))
    M[:m, :m] = A
    M[:m, m:] = B
    E = sla.expm(M * dt)
    return E[:m, :m], E[:m, m:]


def zoh_gramian(A: Array, dt: float) -> tuple[Array, Array]:
    """(Ad, Gd) = (e^{A dt}, int_0^dt e^{A s} ds): x_{k+1} = Ad x_k + Gd w_k for any input w
    held over the tick (Bd = Gd B is the ZOH input matrix of zoh)."""
    m = A.shape[0]
    M = np.zeros((2 * m, 2 * m))
    M[:m, :m] = A
    M[:m, m:] = np.eye(m)
    E = sla.expm(M * dt)
    return E[:m, :m], E[:m, m:]


def zero_at_origin(model: AgentModel, tol: float = 1e-9) -> bool:
    """Whether G(s) has a transmission zero at s = 0: some constant input u0 != 0 has a
    steady state x0 with C x0 = 0 (rank [[A, B], [C, 0]] < m + p). Such an input is invisible
    at the output once its transient has passed (velocity outputs, docs/design.md note 9)."""
    R = np.block([[model.A, model.B], [model.C, np.zeros((model.p, model.p))]])
    scale = max(1.0, float(np.linalg.norm(R, 2)))
    return int(np.linalg.matrix_rank(R, tol=tol * scale)) < model.m + model.p


def controllable(A: Array, B: Array, tol: float = 1e-9) -> bool:
    """Kalman rank test of (A, B), assumption A1."""
    m = A.shape[0]
    blocks = [B]
    for _ in range(m - 1):
        blocks.append(A @ blocks[-1])
    R = np.hstack(blocks)
    scale = max(1.0, float(np.linalg.norm(R, 2)))
    return int(np.linalg.matrix_rank(R, tol=tol * scale)) == m


def observable(A: Array, C: Array, tol: float = 1e-9) -> bool:
    """Kalman rank test of (A, C), assumption A1 (by duality)."""
    return controllable(A.T, C.T, tol)


def spectral_abscissa(M: Array) -> float:
    """Largest real part of the eigenvalues of M."""
    return float(np.max(np.linalg.eigvals(M).real))


def spectral_radius(M: Array) -> float:
    """Largest modulus of the eigenvalues of M."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


@dataclass(frozen=True)
class PassivityReport:
    """Outcome of the positive-real test of Lemma (passive) / [Khalil, Lemma 6.4]."""

    hurwitz: bool
    marginal: bool
    max_real_eig: float
    relative_degree: int
    min_re: float
    min_re_at: float
    passive: bool
    reason: str


def relative_degree(model: AgentModel, tol: float = 1e-12) -> int:
    """Smallest k >= 1 with C A^(k-1) B != 0 (m + 1 when G is identically zero)."""
    M = model.B
    for k in range(1, model.m + 1):
        scale = max(1.0, float(np.linalg.norm(model.C) * np.linalg.norm(M)))
        if np.linalg.norm(model.C @ M) > tol * scale:
            return k
        M = model.A @ M
    return model.m + 1


def passivity(model: AgentModel, w: Array | None = None, tol: float = 1e-9) -> PassivityReport:
    """Positive-real test of G(s) = C (sI - A)^-1 B on a frequency grid.

    A linear system is passive iff G is positive real: no eigenvalue of A in the open right
    half plane, simple ones on the imaginary axis, and G(jw) + G(jw)^H >= 0 for all w. The
    frequency condition is checked on a log grid (1e-3 .. 1e4 rad/s, plus w -> 0); poles on
    the imaginary axis are stepped over. A relative degree above one rules out a strictly
    positive-real G, and in practice makes Re G(jw) dip below zero (paper case A).
    """
    eig = np.linalg.eigvals(model.A)
    max_re = float(eig.real.max())
    hurwitz = max_re < -tol
    marginal = not hurwitz and max_re <= 1e-9
    if w is None:
        w = np.concatenate([[1e-6], np.logspace(-3, 4, 3000)])
    imag_poles = eig.imag[np.abs(eig.real) <= 1e-9]
    if imag_poles.size:
        dist = np.min(np.abs(w[:, None] - np.abs(imag_poles)[None, :]), axis=1)
        w = w[dist > 1e-3 * np.maximum(1.0, w)]
    G = model.transfer(w)
    herm = G + np.conj(np.transpose(G, (0, 2, 1)))
    mins = np.array([np.linalg.eigvalsh(h).min() / 2.0 for h in herm])
    k = int(np.argmin(mins))
    rd = relative_degree(model)
    reasons = []
    if max_re > 1e-9:
        bad = eig[eig.real > 1e-9]
        reasons.append("unstable eigenvalues " + ", ".join(fmt_complex(z) for z in bad))
    if mins[k] < -tol:
        reasons.append(f"min Re G(jw) = {mins[k]:.3g} at w = {w[k]:.3g} rad/s")
    if rd > 1:
        reasons.append(f"relative degree {rd} (C B = 0)")
    passive = max_re <= 1e-9 and mins[k] >= -tol
    return PassivityReport(hurwitz, marginal, max_re, rd, float(mins[k]), float(w[k]), passive,
                           "; ".join(reasons) if reasons else "positive real")


def fmt_complex(z: complex) -> str:
    if abs(z.imag) < 1e-12:
        return f"{z.real:.4g}"
    return f"{z.real:.4g}{'+' if z.imag >= 0 else '-'}{abs(z.imag):.4g}j"
