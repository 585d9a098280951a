"""Storage functions for the detector: S(x) = (1/2) x^T P x from the KYP lemma or an LMI.

The detector checks the passivity inequality (passivity_inequality) across the observer. It
is only as good as its storage function (docs/design.md, note 9): S = (1/2) x^T x of
Definition def_detectable is one only for agents passive with identity storage (B = C^T,
A + A^T <= 0). For any other agent this module finds P from the dissipation LMI

    [[ (P A + A^T P) / 2,  (P B - C^T) / 2 ],
     [ (B^T P - C) / 2,    nu I            ]]  <=  0,     P > 0,

which says dS/dt <= u^T y - nu u^T u along the agent (the KYP lemma when nu = 0: then
P B = C^T and A^T P + P A <= 0). ``nu`` is the input-feedforward passivity index: 0 for a
passive agent, negative for one with a shortage of passivity (paper case A: its transfer
functions dip to min Re G(jw) of about -1e-3, so no P exists with nu = 0 and the paper's
supply u^T y is replaced by u^T y + |nu| u^T u). Strictly proper agents cannot have nu > 0.

Solved with cvxpy and its bundled Clarabel solver: first the largest nu the LMI admits
(``nu_max``). A passive agent (nu_max = 0) then gets the KYP storage (P B = C' as an equality,
A'P + PA <= 0, smallest largest eigenvalue) and the paper's supply u'y; any other agent, at
nu backed off from nu_max by ``BACKOFF`` (so that the LMI holds with room and
D(x, u) = supply - dS/dt >= 0 survives the solver's tolerance), the P of smallest largest
eigenvalue. The solver's residual (the largest eigenvalue of the LMI matrix, ~1e-9)
is returned so that the detector can add it to its threshold: the bound is then exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.core.model import AgentModel

Array = np.ndarray

MODES = ("kyp", "identity")
#: nu is set this fraction below the largest index (plus a floor, for passive agents).
BACKOFF = 1e-2
NU_FLOOR = 1e-7


@dataclass(frozen=True)
class Storage:
    """A storage function and its supply rate for one agent."""

    P: Array
    #: supply = u^T y - nu u^T u
    nu: float
    #: the largest nu the LMI admits (the input-feedforward passivity index)
    nu_max: float
    #: "kyp" (found by the LMI) or "identity" (the paper's S = x^T x / 2, taken as given)
    mode: str
    #: whether P = I, nu = 0 satisfies the LMI (the paper's storage is one for this agent)
    identity_ok: bool
    #: largest eigenvalue of the LMI matrix at (P, nu): <= 0 up to the solver's tolerance
    residual: float

    @property
    def passive(self) -> bool:
        """Passive within the solver's tolerance (nu_max = 0 up to rounding)."""
        return self.nu_max >= -1e-7 * max(1.0, float(np.linalg.norm(self.P, 2)))

    def describe(self) -> str:
        if self.mode == "identity":
            tail = "a storage function" if self.identity_ok else (
                "NOT a storage function for this agent: the detector may flag without attack")
            return f"identity storage S = x'x/2 (the paper, literally): {tail}"
        lam = np.linalg.eigvalsh(self.P)
        kind = ("passive (KYP: P B = C')" if self.passive else
                f"not passive: dissipative with input index nu* = {self.nu_max:.3g}, supply "
                f"u'y + {abs(self.nu):.3g} u'u replaces the paper's u'y")
        ident = "identity is a storage too" if self.identity_ok else "identity is not one"
        return (f"{kind}; P eigenvalues {lam.min():.3g}..{lam.max():.3g}; {ident}")


def lmi_matrix(model: AgentModel, P: Array, nu: float) -> Array:
    """The dissipation LMI matrix at (P, nu): <= 0 iff S = x'Px/2 is a storage for the supply
    u'y - nu u'u."""
    A, B, C = model.A, model.B, model.C
    top = np.hstack([(P @ A + A.T @ P) / 2, (P @ B - C.T) / 2])
    bot = np.hstack([(B.T @ P - C) / 2, nu * np.eye(model.p)])
    M = np.vstack([top, bot])
    return (M + M.T) / 2


def _largest_eig(M: Array) -> float:
    return float(np.linalg.eigvalsh(M).max())


def identity_is_storage(model: AgentModel) -> bool:
    M = lmi_matrix(model, np.eye(model.m), 0.0)
    return _largest_eig(M) <= 1e-9 * max(1.0, float(np.linalg.norm(M, 2)))


def _solve_kyp(model: AgentModel) -> Array | None:
    """The KYP lemma's P for a passive agent: P B = C', A'P + P A <= 0, smallest lambda_max."""
    import cvxpy as cp

    m = model.m
    P = cp.Variable((m, m), symmetric=True)
    lyap = P @ model.A + model.A.T @ P
    cons = [P >> 1e-6 * np.eye(m), (lyap + lyap.T) / 2 << 0, P @ model.B == model.C.T]
    problem = cp.Problem(cp.Minimize(cp.lambda_max(P)), cons)
    try:
        problem.solve(solver="CLARABEL")
    except cp.error.SolverError:
        return None
    if problem.status not in ("optimal", "optimal_inaccurate") or P.value is None:
        return None
    return (P.value + P.value.T) / 2


def _solve(model: AgentModel, nu: float | None) -> tuple[Array | None, float]:
    import cvxpy as cp  # imported here: about 1 s, paid only when a design is computed

    m, p = model.m, model.p
    A, B, C = model.A, model.B, model.C
    P = cp.Variable((m, m), symmetric=True)
    v = cp.Variable() if nu is None else cp.Constant(nu)
    M = cp.bmat([[(P @ A + A.T @ P) / 2, (P @ B - C.T) / 2],
                 [(B.T @ P - C) / 2, v * np.eye(p)]])
    cons = [P >> 1e-6 * np.eye(m), (M + M.T) / 2 << 0]
    objective = cp.Maximize(v) if nu is None else cp.Minimize(cp.lambda_max(P))
    problem = cp.Problem(objective, cons)
    try:
        problem.solve(solver="CLARABEL")
    except cp.error.SolverError:
        problem.solve(solver="SCS")
    if problem.status not in ("optimal", "optimal_inaccurate") or P.value is None:
        return None, float("nan")
    value = float(v.value) if nu is None else nu
    return (P.value + P.value.T) / 2, value


def find_storage(model: AgentModel, mode: str = "kyp") -> Storage:
    """The detector's storage function for one agent (see the module docstring)."""
    if mode not in MODES:
        raise ValueError(f"unknown storage {mode!r}; use one of {MODES}")
    ident = identity_is_storage(model)
    if mode == "identity":
        P = np.eye(model.m)
        return Storage(P, 0.0, float("nan"), "identity", ident,
                       _largest_eig(lmi_matrix(model, P, 0.0)))
    if np.max(np.linalg.eigvals(model.A).real) > 1e-9:
        raise ValueError("A has an unstable eigenvalue: the agent is not dissipative for any "
                         "quadratic storage, the detector has no storage function")
    _, nu_max = _solve(model, None)
    if not np.isfinite(nu_max):
        raise ValueError("the dissipation LMI has no solution (no quadratic storage function)")
    scale = float(np.linalg.norm(model.C, 2) * np.linalg.norm(model.B, 2))
    if nu_max >= -NU_FLOOR * max(scale, 1e-12):
        P = _solve_kyp(model)  # passive: the paper's supply u'y with the KYP storage
        if P is not None:
            return Storage(P, 0.0, nu_max, "kyp", ident,
                           _largest_eig(lmi_matrix(model, P, 0.0)))
    nu = min(0.0, nu_max) - max(BACKOFF * abs(nu_max), NU_FLOOR * max(scale, 1e-12))
    P, _ = _solve(model, nu)
    if P is None:
        raise ValueError(f"the dissipation LMI failed at nu = {nu:.3g} (solver)")
    return Storage(P, nu, nu_max, "kyp", ident, _largest_eig(lmi_matrix(model, P, nu)))
