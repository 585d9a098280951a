"""Design of one agent at the tick a run uses: gains, storage, trigger and detector constants.

Everything here is derived against the exact sampled loop of hil.core.loop (note 8), at the
run's tick ``dt``, and every derivation is returned so that ``hil check`` can print it.

* **Gains.** The observer gain H and the per-tick estimator gain G (G = B^+ H in the paper's
  (attack_estimate), one step per tick: t_d = dt). ``paper-search`` (default) minimises the
  estimate error after a unit step attack, ISE + the slowest time constants of the
  estimation loop M and of the observer F (all in seconds), subject to rho < 1 and the norm
  bound
  ||C|| ||Gd H|| <= kappa (kappa = 1: one tick's correction never moves the output estimate
  by more than the innovation it corrects; this is the bound that binds, unlike a penalty),
  and the estimate's own noise (the l1 gain of the event error e into it, times e_max) over
  the release level of the switching law: above 1 the agent, attacked once, may never
  return to normal mode. That ratio's excess over 1 multiplies the objective (in log
  terms: a ratio of 2 costs as much as a design twice as slow), so detection (arming) is
  never given up for it: the detector's arming time (computed exactly as below) must stay
  within ``arm_within_s``, a constraint, before anything else is weighed.
* **Trigger** (aux, event_cond): P_o, alpha, beta, gamma of the paper from
  (A - HC)^T P_o + P_o (A - HC) = -q I; Phi = psi dt ||B|| (Proposition, t_d = dt);
  Omega = epsilon - beta Phi^2. The trigger keeps |e| < e_max = sqrt(Omega / gamma) at every
  tick (eta <= (c2 / c1) sup |e|^2; with eta0 = 0 the condition then caps
  (gamma + d c2) |e|^2 < d c2 sup|e|^2 + Omega). When the scenario does not fix epsilon it is
  derived from the detector's resolution: an actuator step of ``min_attack`` must leave,
  within ``detect_within_s``, an innovation at least twice the detector's noise bound
  e_max (1 + l1); hence e_max = min_attack * footprint / (2 (1 + l1)) and
  epsilon = gamma e_max^2 + beta Phi^2.
* **Detector** (passivity_inequality across the observer, hil.core.detector): the storage
  of hil.core.storage and the attack-free innovation bound
  r_bar_k = R0 sup_{j>=k} ||C F^j|| + e_max (1 + l1), R0 the largest initial state error
  (the scenario's initial-state range; the observer starts at 0). The detector arms at the
  first tick where the initial error's share is below the noise share (Assumption assum_obs:
  the observer has converged to its noise floor).
* **Release level** of the switching law: the compensation that may still be in place when
  the agent returns to normal; removing it leaves at most half the noise bound of
  innovation (release_level = e_max (1 + l1) / (2 * peak step innovation)), so the return is
  never itself flagged. With the ESO (below) the level is twice the ESO's noise bound, and
  the detector carries the allowance for it (hil.core.detector).
* **Estimator** of defense mode (``estimator``): ``eso`` (the default wherever a constant
  injection is observable, hil.core.eso): an extended-state observer beside the detector's
  observer, designed after it from its constants; the detector's H is then designed for
  detection alone. ``paper``: the paper's estimator G = B^+ H on the detector's innovation,
  designed jointly with H (the search above); the fallback for a zero at s = 0.
* **Drift test** (hil.core.drift): the low-passed innovation against its own bound, its
  time constant derived from a ramp of slope min_attack per second.
* **Sensor noise** (hil.core.noise, an extension): a reading Q(y + w) is off y by at most
  w = sqrt(p) (bound + quantum / 2). It enters the innovation and the observer exactly where
  the event error does, so every attack-free bound above uses e_max + w in place of e_max.
  The resolution rule then gives e_max = min_attack footprint / (2 (1 + l1)) - w, floored
  at e_floor = 2 w sqrt((gamma + d c2) / gamma), the smallest e_max at which two readings
  of a constant output never fire the trigger. Where the floor binds, the smallest step
  detectable within detect_within_s, 2 (e_max + w) (1 + l1) / footprint, exceeds
  min_attack: ``hil check`` says so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from hil.core.baseline import ChiSquare, chi_square
from hil.core.drift import DriftDesign, design_drift, echo_tail
from hil.core.eso import EsoDesign, design_eso
from hil.core.loop import LoopResponses, SampledLoop
from hil.core.model import AgentModel, observable, spectral_abscissa, zoh_gramian
from hil.core.noise import SensorNoise
from hil.core.storage import Storage

Array = np.ndarray
#: a sensor without noise or quantisation (the paper's)
EXACT = SensorNoise()

METHODS = ("place", "paper-search", "eso", "given")
#: Bump when a change to the design code changes its results (keys the on-disk cache).
DESIGN_VERSION = 11


@dataclass(frozen=True)
class GainSpec:
    """How to choose the observer gain H and the estimator gain G of one agent.

    method:
      * ``paper-search``: the paper's estimator (G = B^+ H); H minimises the step-attack
        estimate error of the exact loop under the norm bound ``kappa`` (module docstring).
      * ``place``: H places the eigenvalues of A - HC at ``poles``; G = B^+ H.
      * ``eso``: extension, not in the paper. [Hd; G] place the eigenvalues of the exact
        estimation loop M at exp(poles dt) (m + p of them): an extended-state observer with
        its own estimator gain.
      * ``given``: H (m x p) from the scenario; G = B^+ H.
    """

    method: str = "paper-search"
    kappa: float = 1.0
    poles: tuple[float, ...] = ()
    H: Array | None = None
    starts: int = 4
    seed: int = 0
    #: whether the run uses the estimator (defense mode); if not, the search designs the
    #: observer alone (the estimation loop is neither optimised nor required to be stable)
    estimator: bool = True
    #: how many observer time constants the detector's arming takes (arm_weight): the
    #: search counts the observer's slowest time constant that many times
    arm_weight: float = 1.0
    #: the detector must arm within this long (seconds): a constraint of the search, with
    #: the arming tick computed as hil.core.design.design_agent does, from R0 and the
    #: resolution (``r0``, ``min_attack``, ``within_s``; r0 = 0: no constraint)
    arm_within_s: float = 1.5
    r0: float = 0.0
    min_attack: float = 1.0
    within_s: float = 0.025


@dataclass(frozen=True)
class Gains:
    """Observer gain H (m x p) and per-tick estimator gain G (p x p), designed at ``dt``."""

    H: Array
    G: Array
    dt: float
    method: str
    #: the norm bound the search ran under (||C|| ||Gd H|| <= kappa); nan when not searched
    h_bound: float = float("nan")
    #: False when no gain keeps the estimation loop stable with the detector armed in time:
    #: the gain is then the observer's alone and the agent runs without defense mode
    defense: bool = True

    @property
    def paper_form(self) -> bool:
        return self.method != "eso"


def norm_bound(model: AgentModel, dt: float, kappa: float) -> float:
    """The largest ||H|| with ||C|| ||Gd H|| <= kappa (conservatively: kappa / (||C|| ||Gd||))."""
    _, Gd = zoh_gramian(model.A, dt)
    return kappa / (float(np.linalg.norm(model.C, 2)) * float(np.linalg.norm(Gd, 2)))


def design_gains(model: AgentModel, spec: GainSpec, dt: float) -> Gains:
    """Choose H and G for one agent at tick ``dt`` according to ``spec``."""
    Bp = np.linalg.pinv(model.B)
    if spec.method == "given":
        if spec.H is None:
            raise ValueError("method 'given' needs H")
        H = np.asarray(spec.H, dtype=float).reshape(model.m, model.p)
        return Gains(H, Bp @ H, dt, "given")
    if spec.method == "place":
        H = place_observer(model.A, model.C, spec.poles)
        return Gains(H, Bp @ H, dt, "place")
    if spec.method == "eso":
        return _eso(model, spec.poles, dt)
    if spec.method == "paper-search":
        return _paper_search(model, spec, dt)
    raise ValueError(f"unknown observer design method {spec.method!r}; use one of {METHODS}")


def place_observer(A: Array, C: Array, poles: tuple[float, ...] | list[float]) -> Array:
    """H with eig(A - HC) = poles (pole placement on the dual pair)."""
    import scipy.signal as ssig  # imported here: 0.5 s that most runs (cached designs) skip

    poles = np.asarray(poles)
    if poles.size != A.shape[0]:
        raise ValueError(f"need {A.shape[0]} observer poles, got {poles.size}")
    return ssig.place_poles(A.T, C.T, poles).gain_matrix.T


def _eso(model: AgentModel, poles: tuple[float, ...], dt: float) -> Gains:
    import scipy.signal as ssig

    m, p = model.m, model.p
    if len(poles) != m + p:
        raise ValueError(f"the ESO needs m + p = {m + p} poles, got {len(poles)}")
    Aa = np.block([[model.A, model.B], [np.zeros((p, m + p))]])
    Ca = np.hstack([model.C, np.zeros((p, p))])
    if not observable(Aa, Ca):
        raise ValueError("the extended state [x; u^a] is unobservable from y: the agent has a "
                         "transmission zero at s = 0, so a constant attack cannot be seen")
    Ad, Gd = zoh_gramian(model.A, dt)
    Ad_a = np.block([[Ad, Gd @ model.B], [np.zeros((p, m)), np.eye(p)]])
    z = np.exp(np.asarray(poles, dtype=float) * dt)
    L = ssig.place_poles(Ad_a.T, Ca.T, z).gain_matrix.T  # eig(Ad_a - L Ca) = z, = eig(M)
    H = np.linalg.solve(Gd, L[:m])
    return Gains(H, L[m:], dt, "eso")


def step_objective(loop: SampledLoop, estimator: bool = True, arm_weight: float = 1.0) -> float:
    """What the search minimises (seconds): the ISE of the estimate after a unit step attack,
    the slowest time constant of the estimation loop M, and the detector's arming time,
    ``arm_weight`` slowest time constants of the normal-mode observer F (see arm_weight).
    For an agent whose constant attacks are invisible (zero at s = 0) the ISE is infinite
    for every H and is left out."""
    r_f = loop.observer_radius()
    tau_f = arm_weight * loop.dt / (1.0 - r_f) if r_f < 1.0 else float("inf")
    if not estimator:
        return tau_f
    ise = 0.0 if loop.invisible else loop.estimate_ise()
    return ise + loop.slowest_time_constant() + tau_f


def _paper_search(model: AgentModel, spec: GainSpec, dt: float) -> Gains:
    """Search over H for the paper's estimator against the exact loop (module docstring).

    Starting points: observers placed at a geometric ladder of speeds up to the tick's
    Nyquist-like limit (each scaled into the norm bound), the best ``starts`` of them, then
    Nelder-Mead from each. An unstable or out-of-bound H scores above every admissible one,
    so the search walks back into the admissible set. Deterministic.

    Detection comes first: when no H keeps the estimation loop stable with the detector
    armed within ``arm_within_s`` (one tick of command delay makes the paper's per-tick gain
    B^+ H hard to stabilise for some agents), the observer is designed alone and the agent
    runs without defense mode (Gains.defense False; hil check says so).
    """
    H, fun = _search(model, spec, dt)
    h_max = norm_bound(model, dt, spec.kappa)
    Bp = np.linalg.pinv(model.B)
    if spec.estimator and fun >= 50.0:
        H, _ = _search(model, dataclasses.replace(spec, estimator=False), dt)
        return Gains(H, Bp @ H, dt, "paper-search", h_max, defense=False)
    return Gains(H, Bp @ H, dt, "paper-search", h_max, defense=spec.estimator)


def _search(model: AgentModel, spec: GainSpec, dt: float) -> tuple[Array, float]:
    """The search of _paper_search: (H, its score; >= 50 when a constraint is violated)."""
    import scipy.optimize as sopt

    m, p = model.m, model.p
    Bp = np.linalg.pinv(model.B)
    h_max = norm_bound(model, dt, spec.kappa)
    base = SampledLoop.of(model, np.zeros((m, p)), np.zeros((p, p)), dt)

    def score(h: Array) -> float:
        H = h.reshape(m, p)
        over = max(0.0, float(np.linalg.norm(H, 2)) / h_max - 1.0)
        try:
            loop = base.with_gains(H, Bp @ H)
            rf = loop.observer_radius()
            rm = loop.estimation_radius() if spec.estimator else 0.0
        except (np.linalg.LinAlgError, ValueError):
            return 1e9
        if rf >= 1.0 or rm >= 1.0 or over > 0:
            return 1e3 + max(rf, rm) + 1e3 * over
        if spec.r0 > 0:  # detection first: an observer too slow to arm in time is refused
            arm = loop.arm_ticks(spec.r0, spec.min_attack, spec.within_s) * dt
            if arm > spec.arm_within_s:
                return 50.0 + float(np.log(arm / spec.arm_within_s))
        score = float(np.log(step_objective(loop, spec.estimator, spec.arm_weight)))
        if spec.estimator and not loop.invisible:
            # in log terms: a noise ratio twice over 1 costs a doubled time. Not for a zero at
            # s = 0: there the estimate keeps an invisible offset whatever H, and asking its
            # noise to settle would only slow the observer, i.e. detection
            score += max(0.0, float(np.log(loop.noise_ratio(cap=1e3))))
        return score

    candidates = []
    for spread in (0.5, 2.0):
        for w in np.geomspace(0.5, 0.5 / dt, 20):
            try:
                H = place_observer(model.A, model.C,
                                   tuple(-w * np.linspace(1.0, 1.0 + spread, m)))
            except ValueError:
                continue
            n = float(np.linalg.norm(H, 2))
            candidates.append((H * min(1.0, h_max / n * (1 - 1e-9))).ravel())
    # output-deadbeat family: one tick's correction removes a fraction s of the innovation
    # (C Gd H = s I), the minimum-norm such H
    _, Gd = zoh_gramian(model.A, dt)
    CGd_pinv = np.linalg.pinv(model.C @ Gd)
    for s in np.geomspace(1e-3, 1.0, 16):
        H = s * CGd_pinv
        n = float(np.linalg.norm(H, 2))
        candidates.append((H * min(1.0, h_max / n * (1 - 1e-9))).ravel())
    rng = np.random.default_rng(spec.seed)
    candidates += [rng.normal(size=m * p) * 10 ** rng.uniform(-3, 0) * h_max / np.sqrt(m * p)
                   for _ in range(24)]
    candidates.sort(key=score)
    best = None
    for x0 in candidates[: max(1, spec.starts)]:
        r = sopt.minimize(score, x0, method="Nelder-Mead",
                          options={"maxiter": 400 * m * p, "xatol": 1e-5 * h_max,
                                   "fatol": 1e-5})
        if best is None or r.fun < best.fun:
            best = r
    assert best is not None
    return best.x.reshape(m, p), float(best.fun)


@dataclass(frozen=True)
class TriggerSpec:
    """Constants of (aux) and (event_cond) that the paper leaves open; ``epsilon`` None is
    derived from the detector's resolution (module docstring)."""

    q: float = 1.0
    c: float = 0.25
    c1: float = 1.0
    c2: float = 1.0
    d: float = 1.0
    epsilon: float | None = None
    psi: float = 100.0
    eta0: float = 0.0


@dataclass(frozen=True)
class Resolution:
    """What the detector must see: an actuator step of ``min_attack`` within ``within_s``."""

    min_attack: float = 1.0
    within_s: float = 0.025


@dataclass(frozen=True)
class AgentDesign:
    """Every derived constant of one agent at one tick (what ``hil check`` prints)."""

    gains: Gains
    loop: SampledLoop
    storage: Storage
    trigger: TriggerSpec
    resolution: Resolution
    # (event_cond) constants of the paper
    P_o: Array
    Q: Array
    alpha: float
    beta: float
    gamma: float
    Phi: float
    epsilon: float
    epsilon_derived: bool
    Omega: float
    e_max: float
    e_threshold: float
    # detector constants
    l1: float
    footprint: float
    noise_bound: float
    r0: float
    envelope: Array
    #: sup_{j>=k} ||C F^j|| until negligible: the innovation share a unit estimation error
    #: leaves k ticks later (``envelope`` is R0 times it)
    unit_envelope: Array
    arm_ticks: int
    release_level: float
    step_peak: float
    # radii of the exact loop
    observer_radius: float
    estimation_radius: float
    defense_radius: float
    estimate_ise: float
    #: sine attacks below this (rad/s) are partly removed by the defense (hil.core.loop)
    bandwidth: float
    #: the estimate's event-noise bound e_max * noise_gain over the release level
    noise_ratio: float
    #: the estimator of defense mode: "eso" (hil.core.eso), "paper" (G = B^+ H)
    estimator: str = "paper"
    eso: EsoDesign | None = None
    drift: DriftDesign | None = None
    #: sum_{j>=s} ||C F^j Bd||: the passivity bound's allowance per unit of level
    echo: Array = field(default_factory=lambda: np.zeros(1))
    #: the sensor (hil.core.noise), its readings' error bound, the e_max below which noise
    #: alone fires the trigger, and the smallest step detectable within the resolution's time
    sensor: SensorNoise = EXACT
    #: the chi-square baseline (hil.core.baseline), None for an unstable observer
    chi: ChiSquare | None = None
    measurement_bound: float = 0.0
    e_floor: float = 0.0
    detectable: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def defense_available(self) -> bool:
        """Whether the agent has a stable estimator for defense mode."""
        if self.estimator == "eso":
            return self.eso is not None and self.eso.available
        return self.gains.defense

    @property
    def dt(self) -> float:
        return self.loop.dt

    @property
    def arm_s(self) -> float:
        return self.arm_ticks * self.loop.dt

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


def _paper_constants(model: AgentModel, gains: Gains, trig: TriggerSpec, dt: float,
                     notes: list[str]) -> tuple[Array, Array, float, float, float, float]:
    """P_o, Q, alpha, beta, gamma, Phi of Section "Event Condition and Zeno Behavior"."""
    A_o = model.A - gains.H @ model.C
    Q = trig.q * np.eye(model.m)
    lam_q = float(np.linalg.eigvalsh(Q).min())
    if spectral_abscissa(A_o) < 0:
        P_o = lyapunov(A_o, Q)
        P_o = 0.5 * (P_o + P_o.T)
        lam_p = float(np.linalg.eigvalsh(P_o).max())
    else:
        P_o = np.full((model.m, model.m), np.nan)
        lam_p = float("nan")
        notes.append("A - HC is not Hurwitz: no Lyapunov matrix P_o for the trigger")
    if not 0 < trig.c < lam_q / 2:
        notes.append(f"c = {trig.c} is outside (0, lambda_min(Q)/2) = (0, {lam_q / 2:g})")
    alpha = lam_q / lam_p * (1.0 - 2.0 * trig.c / lam_q)
    finite = bool(np.all(np.isfinite(P_o)))
    beta = float(np.linalg.norm(P_o, 2) ** 2 / trig.c) if finite else float("nan")
    gamma = float(np.linalg.norm(P_o @ gains.H, 2) ** 2 / trig.c) if finite else float("nan")
    Phi = trig.psi * dt * float(np.linalg.norm(model.B, 2))
    return P_o, Q, float(alpha), beta, gamma, Phi


def arm_weight(model: AgentModel, r0: float, res: Resolution, dt: float) -> float:
    """ln(R0 ||C|| / nu0): how many time constants the initial error's share of the innovation
    bound takes to fall to the detector's noise level, with nu0 = min_attack ||C Gd(T) B|| / 2
    (the open-loop innovation of a step of min_attack after T = detect_within_s, halved as
    the resolution rule of design_agent does) standing in for the design's own noise bound."""
    _, Gd = zoh_gramian(model.A, max(dt, res.within_s))
    nu0 = res.min_attack * float(np.linalg.svd(model.C @ Gd @ model.B,
                                               compute_uv=False).min()) / 2.0
    ratio = r0 * float(np.linalg.norm(model.C, 2)) / max(nu0, 1e-300)
    return max(1.0, float(np.log(ratio)))


def initial_error_bound(x_low: float, x_high: float, m: int, x0: Array | None = None) -> float:
    """R0: the largest ||x0 - xhat0|| (xhat0 = 0) over the scenario's initial states."""
    if x0 is not None:
        return float(np.linalg.norm(x0))
    return float(np.sqrt(m) * max(abs(x_low), abs(x_high)))


def design_agent(model: AgentModel, gains: Gains, storage: Storage, trig: TriggerSpec,
                 res: Resolution, r0: float, k_lii: float,
                 estimator: str = "paper", eso_fn: Callable[..., EsoDesign] = design_eso,
                 sensor: SensorNoise = EXACT) -> AgentDesign:
    """Derive the trigger, detector and switching constants of one agent (module docstring).

    ``k_lii`` = K L_s[i, i] (the agent's own consensus feedback, for the defense radius);
    ``estimator`` "eso" designs the ESO of defense mode after the detector (hil.core.eso),
    with ``eso_fn`` (design_eso's signature: a caller may cache it); ``sensor`` the noise
    and quantisation of the readings (module docstring, **Sensor noise**).
    """
    dt = gains.dt
    notes: list[str] = []
    loop = SampledLoop.of(model, gains.H, gains.G, dt)
    P_o, Q, alpha, beta, gamma, Phi = _paper_constants(model, gains, trig, dt, notes)
    stable = loop.observer_radius() < 1.0
    # An unstable observer has no finite response sums: the checks report it as a failure.
    resp = loop.responses() if stable else LoopResponses(np.array([np.inf]), float("inf"),
                                                          np.array([0.0]), np.array([0.0]))
    l1 = resp.l1
    footprint = resp.footprint(max(1, round(res.within_s / dt)))
    derived = trig.epsilon is None
    w = sensor.measurement_bound(model.p)
    # the smallest e_max at which no reading of a constant output fires the trigger: two
    # readings differ by at most 2 w, the trigger fires from e_thr = e_max sqrt(gamma /
    # (gamma + d c2)) (eta = 0) on
    e_floor = 2.0 * w * float(np.sqrt((gamma + trig.d * trig.c2) / gamma)) \
        if w > 0 and gamma > 0 else 0.0
    if derived:
        e_max = max(res.min_attack * footprint / (2.0 * (1.0 + l1)) - w, e_floor) \
            if stable else 0.0
        Omega = gamma * e_max**2
        epsilon = Omega + beta * Phi**2
    else:
        epsilon = float(trig.epsilon)  # type: ignore[arg-type]
        Omega = epsilon - beta * Phi**2
        e_max = float(np.sqrt(max(Omega / gamma, (trig.d * trig.c1 * trig.eta0 + Omega)
                                  / (gamma + trig.d * trig.c2)))) if Omega > 0 else 0.0
    e_thr = float(np.sqrt(Omega / (gamma + trig.d * trig.c2))) if Omega > 0 else 0.0
    if trig.eta0 > trig.c2 * Omega / (trig.c1 * gamma) and derived:
        notes.append("eta0 is above (c2/c1) Omega/gamma: e_max holds only once eta has decayed")
    # the readings' error bound: the event error and the sensor's, through the same path
    e_meas = e_max + w
    noise = e_meas * (1.0 + l1)
    # the smallest actuator step that still leaves twice the noise bound within_s later
    detectable = 2.0 * noise / footprint if footprint > 0 else float("inf")
    unit = resp.transient_envelope(1.0) if stable else np.array([np.inf])
    envelope = r0 * unit
    below = np.flatnonzero(envelope <= noise)
    arm_ticks = int(below[0]) if below.size else len(envelope)
    cut = np.flatnonzero(envelope <= 1e-6 * noise)
    envelope = envelope[: int(cut[0]) + 1] if cut.size else envelope
    peak = resp.step_peak()
    release = noise / (2.0 * peak) if peak > 0 and np.isfinite(noise) else 0.0
    powers = loop.powers() if stable else np.zeros((1, model.p, model.m))
    echo = echo_tail(powers, loop.Bd)
    drift = design_drift(powers, loop.Hd, loop.Bd, dt, e_meas, r0, res.min_attack, arm_ticks,
                         noise) if stable and e_max > 0 else None
    eso = None
    est_radius, defense_radius = loop.estimation_radius(), loop.defense_radius(k_lii)
    noise_ratio = loop.noise_ratio() if loop.estimation_radius() < 1 else float("inf")
    if estimator == "eso":
        eso = eso_fn(loop.Ad, loop.Bd, loop.C, dt, e_meas, res.min_attack) \
            if stable and e_max > 0 else None
        if eso is not None and eso.available:
            release = eso.level
            est_radius = eso.radius
            defense_radius = max(loop.consensus_radius(k_lii), loop.observer_radius(),
                                 eso.radius)
            noise_ratio = eso.noise / eso.level
        else:
            est_radius = defense_radius = float("inf")
    return AgentDesign(
        gains=gains, loop=loop, storage=storage, trigger=trig, resolution=res, P_o=P_o, Q=Q,
        alpha=alpha, beta=beta, gamma=gamma, Phi=Phi, epsilon=epsilon, epsilon_derived=derived,
        Omega=float(Omega), e_max=float(e_max), e_threshold=e_thr, l1=float(l1),
        footprint=footprint, noise_bound=float(noise), r0=r0, envelope=envelope,
        unit_envelope=unit, arm_ticks=arm_ticks, release_level=float(release), step_peak=peak,
        observer_radius=loop.observer_radius(), estimation_radius=est_radius,
        defense_radius=defense_radius,
        estimate_ise=loop.estimate_ise() if estimator != "eso" else float("nan"),
        bandwidth=(loop.bandwidth() if loop.estimation_radius() < 1 else 0.0)
        if estimator != "eso" else (eso.omega if eso is not None else 0.0),
        noise_ratio=noise_ratio, estimator=estimator, eso=eso, drift=drift, echo=echo,
        sensor=sensor, measurement_bound=w,
        chi=chi_square(loop.F, loop.Hd, model.C, e_max, sensor) if stable else None,
        e_floor=e_floor, detectable=detectable,
        notes=notes)
