"""The assumptions of the paper, checked numerically for one scenario (``hil check``).

Each finding has a level: ``fail`` (an assumption the run relies on does not hold: the
command exits non-zero), ``warn`` (a guarantee of the paper does not apply, the run is still
well defined) or ``ok``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from hil.core.design import AgentDesign
from hil.core.graph import Graph
from hil.core.model import AgentModel, controllable, fmt_complex, observable, passivity

Array = np.ndarray
TOL = 1e-7


@dataclass(frozen=True)
class Finding:
    level: str
    check: str
    agent: int | None
    message: str


def agent_findings(i: int, m: AgentModel, d: AgentDesign) -> list[Finding]:
    """A1, A2, passivity, observer, estimator and trigger constants of agent i (1-based)."""
    out: list[Finding] = []

    def add(level: str, check: str, msg: str) -> None:
        out.append(Finding(level, check, i, msg))

    ctrb, obsv = controllable(m.A, m.B), observable(m.A, m.C)
    add("ok" if ctrb and obsv else "fail", "A1",
        f"(A, B) {'controllable' if ctrb else 'NOT controllable'}, "
        f"(A, C) {'observable' if obsv else 'NOT observable'}")
    rank = int(np.linalg.matrix_rank(m.B))
    add("ok" if rank == m.p else "fail", "A2", f"rank B = {rank} of {m.p} columns")
    pr = passivity(m)
    if pr.passive:
        add("ok", "passivity", "positive real: passive" + (" (lossless/marginal poles)"
                                                            if pr.marginal else ""))
    elif pr.max_real_eig > 1e-9:
        add("fail", "passivity", f"not passive: {pr.reason}")
    else:
        add("warn", "passivity", f"not positive real: {pr.reason}; the stability theorem "
            "assumes passive agents, so its guarantee does not apply (see closed loop)")
    if d.observer_abscissa < 0:
        add("ok", "observer", f"A - HC Hurwitz (abscissa {d.observer_abscissa:.4g})")
    else:
        add("fail", "observer", f"A - HC not Hurwitz (abscissa {d.observer_abscissa:.4g})")
    kind = "paper (attack_estimate)" if d.gains.paper_form else "ESO extension"
    sa, rad = d.estimator_abscissa, d.estimator_radius
    if sa < -TOL and rad < 1 - 1e-9:
        add("ok", "estimator", f"{kind}: error matrix stable (abscissa {sa:.4g}, discrete "
            f"spectral radius {rad:.6f})")
    elif sa <= 1e-6 and rad <= 1 + 1e-6:
        add("warn", "estimator", f"{kind}: error matrix marginal (abscissa {sa:.3g}, discrete "
            f"radius {rad:.6f}): an eigenvalue at 0 from a transmission zero at s = 0; the "
            "constant part of an attack is not estimated")
    else:
        add("fail", "estimator", f"{kind}: error matrix unstable (abscissa {sa:.4g}, discrete "
            f"radius {rad:.6f}); the estimate diverges in defense mode")
    lam_q = float(np.linalg.eigvalsh(d.Q).min())
    if not 0 < d.trigger.c < lam_q / 2:
        add("fail", "c", f"c = {d.trigger.c} not in (0, lambda_min(Q)/2 = {lam_q / 2:g})")
    if d.Omega > 0:
        add("ok", "Omega", f"Omega = epsilon - beta Phi^2 = {d.Omega:.4g} > 0")
    else:
        add("fail", "Omega", f"Omega = epsilon - beta Phi^2 = {d.Omega:.4g} <= 0: the event "
            "condition fires at every tick (raise epsilon or lower psi or t_d)")
    return out


def closed_loop_matrix(models: list[AgentModel], graph: Graph, K: float) -> Array:
    """Normal-mode closed loop with exact outputs: x' = (A - K B (L (x) I_p) C) x."""
    A = sla.block_diag(*[m.A for m in models])
    B = sla.block_diag(*[m.B for m in models])
    C = sla.block_diag(*[m.C for m in models])
    Lx = np.kron(graph.laplacian, np.eye(models[0].p))
    return A - K * B @ Lx @ C


def network_findings(models: list[AgentModel], graph: Graph, K: float) -> list[Finding]:
    """A3, balance (which guarantees apply), and closed-loop stability."""
    out = [Finding("ok" if graph.strongly_connected() else "fail", "A3", None,
                   "graph strongly connected" if graph.strongly_connected()
                   else "graph NOT strongly connected")]
    if graph.balanced():
        out.append(Finding("ok", "balanced", None, "balanced: the bound eps_o = sqrt(w/K) of "
                           "the stability theorem applies"))
    else:
        out.append(Finding("warn", "balanced", None, "not balanced: only the practical "
                           "consensus statement of the stability theorem applies, not its "
                           "eps_o = sqrt(w/K) bound"))
    if len(models) * models[0].m <= 4000:
        eig = np.linalg.eigvals(closed_loop_matrix(models, graph, K))
        worst = eig[np.argmax(eig.real)]
        if worst.real > 1e-7:
            bad = eig[eig.real > 1e-7]
            out.append(Finding("fail", "closed_loop", None,
                               "normal-mode closed loop unstable: eigenvalues "
                               + ", ".join(fmt_complex(z) for z in bad[:6])))
        elif worst.real > -1e-7:
            out.append(Finding("warn", "closed_loop", None, "normal-mode closed loop marginal "
                               f"(eigenvalue {fmt_complex(worst)}): outputs synchronise on an "
                               "undamped motion"))
        else:
            out.append(Finding("ok", "closed_loop", None, "normal-mode closed loop stable "
                               f"(abscissa {worst.real:.4g})"))
    return out


def design_constants(d: AgentDesign) -> dict[str, object]:
    """Every derived constant of one agent, JSON-ready."""
    P = d.P
    lamP = np.linalg.eigvalsh(P) if np.all(np.isfinite(P)) else np.array([np.nan])
    return {
        "method": d.gains.method, "t_d": d.gains.t_d, "H": d.gains.H.tolist(),
        "G_a": d.gains.G_a.tolist(), "lambda_P": [float(lamP.min()), float(lamP.max())],
        "alpha": d.alpha, "beta": d.beta, "gamma": d.gamma, "Phi": d.Phi, "Omega": d.Omega,
        "e_threshold": d.e_threshold, "tau_times_sigma": d.e_threshold / 2.0,
        "observer_abscissa": d.observer_abscissa, "estimator_abscissa": d.estimator_abscissa,
        "estimator_discrete_radius": d.estimator_radius,
        "trigger": dict(d.trigger.__dict__),
    }
