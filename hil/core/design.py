"""Design: observer and estimator gains, Lyapunov constants, event-trigger constants, MIET.

Implements the constants of Section "Event Condition and Zeno Behavior": P and Q of the
Lyapunov equation (A - HC)^T P + P (A - HC) = -Q, alpha, beta, gamma, Phi (Proposition),
Omega (event_cond) and the MIET bound tau (MIET_thm). The paper gives none of H, Q, c, c1,
c2, d, epsilon, t_d; they come from the scenario file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from hil.core.model import AgentModel, observable, spectral_abscissa, spectral_radius, zoh

Array = np.ndarray

METHODS = ("place", "paper-search", "eso", "given")
OBSERVER_MARGIN = 0.5
#: Bump when a change to the design code changes its results (keys the on-disk cache).
DESIGN_VERSION = 2


@dataclass(frozen=True)
class GainSpec:
    """How to choose the observer gain H and the attack-estimator gain of one agent.

    method:
      * ``place``: H places the eigenvalues of A - HC at ``poles``; the estimator is the
        paper's (attack_estimate) with reaction time ``t_d``.
      * ``paper-search``: the paper's estimator with reaction time ``t_d``; H minimises the
        spectral abscissa of the estimation-error matrix (DESIGN note 2) plus
        ``penalty * log10(1 + ||H||)`` (large H inflate gamma and shrink the MIET).
      * ``eso``: extension, not in the paper. H and an independent integral gain L_a place the
        eigenvalues of the extended-state observer [[A - HC, B], [-L_a C, 0]] at ``poles``
        (m + p of them). The estimator then runs at every tick with its own gain.
      * ``given``: H (m x p) is taken from the scenario; the paper's estimator with ``t_d``.
    """

    method: str = "paper-search"
    t_d: float = 1e-3
    poles: tuple[float, ...] = ()
    penalty: float = 2.0
    H: Array | None = None
    starts: int = 4
    seed: int = 0


@dataclass(frozen=True)
class Gains:
    """Observer gain H and the attack estimator as a continuous-rate gain G_a (p x p).

    The estimator integrates the innovation: d/dt uahat = G_a (ybar - yhat). For the paper's
    reading G_a = pinv(B) H / t_d and the integration is one step every t_d; for the ESO
    extension G_a = L_a and the step is every tick.
    """

    H: Array
    G_a: Array
    t_d: float
    method: str

    @property
    def paper_form(self) -> bool:
        return self.method != "eso"


def estimator_error_matrix(model: AgentModel, H: Array, G_a: Array) -> Array:
    """Continuous estimation-error dynamics of (state_error) with the causal estimator.

    With xi = x - xhat and epsilon = u^a - uahat (u^a constant):
    d/dt [xi; epsilon] = [[A - HC, B], [-G_a C, 0]] [xi; epsilon] (e = 0).
    """
    p = model.p
    top = np.hstack([model.A - H @ model.C, model.B])
    bottom = np.hstack([-G_a @ model.C, np.zeros((p, p))])
    return np.vstack([top, bottom])


def discrete_estimator_error_matrix(model: AgentModel, gains: Gains, dt: float) -> Array:
    """The same dynamics sampled at the estimator period T (t_d for the paper form, dt else).

    State (xi_k, epsilon_{k-1}) with epsilon = u^a - uahat: the control of step k uses the
    previous estimate (DESIGN note 2), so xi_{k+1} = Phi xi_k + Gamma epsilon_{k-1}, where
    (Phi, Gamma) is the exact ZOH pair of (A - HC, B) over T, and then the estimator step
    epsilon_k = epsilon_{k-1} - G_a T C xi_k.
    """
    T = estimator_period_ticks(gains, dt) * dt
    Phi, Gam = zoh(model.A - gains.H @ model.C, model.B, T)
    G = gains.G_a * T
    top = np.hstack([Phi, Gam])
    bottom = np.hstack([-G @ model.C, np.eye(model.p)])
    return np.vstack([top, bottom])


def estimator_period_ticks(gains: Gains, dt: float) -> int:
    """Ticks between two estimator steps: round(t_d / dt) (at least 1) in the paper form."""
    if not gains.paper_form:
        return 1
    return max(1, round(gains.t_d / dt))


def design_gains(model: AgentModel, spec: GainSpec) -> Gains:
    """Choose H and G_a for one agent according to ``spec`` (see GainSpec)."""
    Bp = np.linalg.pinv(model.B)
    if spec.method == "given":
        if spec.H is None:
            raise ValueError("method 'given' needs H")
        H = np.asarray(spec.H, dtype=float).reshape(model.m, model.p)
        return Gains(H, Bp @ H / spec.t_d, spec.t_d, "given")
    if spec.method == "place":
        H = place_observer(model.A, model.C, spec.poles)
        return Gains(H, Bp @ H / spec.t_d, spec.t_d, "place")
    if spec.method == "eso":
        return _eso(model, spec.poles)
    if spec.method == "paper-search":
        return _paper_search(model, spec)
    raise ValueError(f"unknown observer design method {spec.method!r}; use one of {METHODS}")


def place_observer(A: Array, C: Array, poles: tuple[float, ...] | list[float]) -> Array:
    """H with eig(A - HC) = poles (pole placement on the dual pair)."""
    import scipy.signal as ssig  # imported here: 0.5 s that most runs (cached designs) skip

    poles = np.asarray(poles, dtype=float)
    if poles.size != A.shape[0]:
        raise ValueError(f"need {A.shape[0]} observer poles, got {poles.size}")
    return ssig.place_poles(A.T, C.T, poles).gain_matrix.T


def _eso(model: AgentModel, poles: tuple[float, ...]) -> Gains:
    m, p = model.m, model.p
    Aa = np.block([[model.A, model.B], [np.zeros((p, m + p))]])
    Ca = np.hstack([model.C, np.zeros((p, p))])
    if len(poles) != m + p:
        raise ValueError(f"the ESO needs m + p = {m + p} poles, got {len(poles)}")
    if not observable(Aa, Ca):
        raise ValueError("the extended state [x; u^a] is unobservable from y: the agent has a "
                         "transmission zero at s = 0, so a constant attack cannot be seen")
    L = place_observer(Aa, Ca, poles)
    return Gains(L[:m], L[m:], 0.0, "eso")


def _paper_search(model: AgentModel, spec: GainSpec) -> Gains:
    """Penalised search over H for the paper's estimator (DESIGN note 2).

    Objective: spectral abscissa of estimator_error_matrix + penalty * log10(1 + ||H||),
    plus a barrier unless A - HC itself has abscissa below -OBSERVER_MARGIN (normal mode
    runs the observer without the estimator, so it must converge on its own).
    Deterministic: Nelder-Mead from ``starts`` points drawn with ``seed``.
    """
    import scipy.optimize as sopt

    m, p = model.m, model.p
    Bp = np.linalg.pinv(model.B)
    t_d = spec.t_d

    def objective(h: Array) -> float:
        H = h.reshape(m, p)
        try:
            sa = spectral_abscissa(estimator_error_matrix(model, H, Bp @ H / t_d))
            obs = spectral_abscissa(model.A - H @ model.C)
        except np.linalg.LinAlgError:
            return float("inf")
        barrier = 100.0 * max(0.0, obs + OBSERVER_MARGIN) ** 2
        return sa + spec.penalty * np.log10(1.0 + np.linalg.norm(H)) + barrier

    rng = np.random.default_rng(spec.seed)
    scale = 10.0 * max(1.0, float(np.linalg.norm(model.A)))
    best = None
    for _ in range(spec.starts):
        x0 = rng.normal(size=m * p) * scale
        r = sopt.minimize(objective, x0, method="Nelder-Mead",
                          options={"maxiter": 1000 * m * p, "xatol": 1e-6, "fatol": 1e-9})
        if best is None or r.fun < best.fun:
            best = r
    assert best is not None
    H = best.x.reshape(m, p)
    return Gains(H, Bp @ H / t_d, t_d, "paper-search")


@dataclass(frozen=True)
class TriggerSpec:
    """Constants of (aux) and (event_cond) that the paper leaves open."""

    q: float = 1.0
    c: float = 0.25
    c1: float = 1.0
    c2: float = 1.0
    d: float = 1.0
    epsilon: float = 1.0
    psi: float = 100.0
    eta0: float = 0.0


@dataclass(frozen=True)
class AgentDesign:
    """Every derived constant of one agent (what ``hil check`` prints)."""

    gains: Gains
    P: Array
    Q: Array
    alpha: float
    beta: float
    gamma: float
    Phi: float
    Omega: float
    e_threshold: float
    observer_abscissa: float
    estimator_abscissa: float
    estimator_radius: float
    trigger: TriggerSpec
    notes: list[str] = field(default_factory=list)

    def miet(self, sigma: float) -> float:
        """MIET bound tau = (1 / 2 sigma) sqrt(Omega / (gamma + d c2)) of (MIET_thm).

        sigma bounds ||dy/dt||; the paper leaves it open, so callers pass a measured value.
        """
        if sigma <= 0 or self.Omega <= 0:
            return float("inf") if self.Omega > 0 else 0.0
        return self.e_threshold / (2.0 * sigma)


def lyapunov(A_o: Array, Q: Array) -> Array:
    """P with A_o^T P + P A_o = -Q."""
    return sla.solve_continuous_lyapunov(A_o.T, -Q)


def design_agent(model: AgentModel, gains: Gains, trig: TriggerSpec, dt: float) -> AgentDesign:
    """Derive P, alpha, beta, gamma, Phi, Omega for one agent (Section Event Condition).

    Phi = psi t_d ||B|| (Proposition); psi, the Lipschitz constant of uahat in (lipsch), is a
    scenario constant. For the ESO extension t_d is read as the tick dt.
    """
    A_o = model.A - gains.H @ model.C
    Q = trig.q * np.eye(model.m)
    lam_q = float(np.linalg.eigvalsh(Q).min())
    obs_sa = spectral_abscissa(A_o)
    notes: list[str] = []
    if obs_sa < 0:
        P = lyapunov(A_o, Q)
        P = 0.5 * (P + P.T)
        lam_p = float(np.linalg.eigvalsh(P).max())
    else:
        P = np.full((model.m, model.m), np.nan)
        lam_p = float("nan")
        notes.append("A - HC is not Hurwitz: no Lyapunov matrix P")
    if not 0 < trig.c < lam_q / 2:
        notes.append(f"c = {trig.c} is outside (0, lambda_min(Q)/2) = (0, {lam_q / 2:g})")
    alpha = lam_q / lam_p * (1.0 - 2.0 * trig.c / lam_q)
    beta = float(np.linalg.norm(P, 2) ** 2 / trig.c)
    gamma = float(np.linalg.norm(P @ gains.H, 2) ** 2 / trig.c)
    t_d = gains.t_d if gains.paper_form else dt
    Phi = trig.psi * t_d * float(np.linalg.norm(model.B, 2))
    Omega = trig.epsilon - beta * Phi**2
    e_thr = float(np.sqrt(Omega / (gamma + trig.d * trig.c2))) if Omega > 0 else 0.0
    est_c = spectral_abscissa(estimator_error_matrix(model, gains.H, gains.G_a))
    est_d = spectral_radius(discrete_estimator_error_matrix(model, gains, dt))
    return AgentDesign(gains, P, Q, float(alpha), beta, gamma, Phi, float(Omega), e_thr, obs_sa,
                       est_c, est_d, trig, notes)
