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
from hil.core.eso import constant_rank
from hil.core.graph import Graph
from hil.core.model import (
    AgentModel,
    controllable,
    fmt_complex,
    observable,
    passivity,
    zoh_gramian,
)

Array = np.ndarray
TOL = 1e-7


@dataclass(frozen=True)
class Finding:
    level: str
    check: str
    agent: int | None
    message: str


def agent_findings(i: int, m: AgentModel, d: AgentDesign, t_d: float | None = None,
                   storage_error: str | None = None, first_onset: float | None = None,
                   defense: bool = True, attack_w: float | None = None) -> list[Finding]:
    """A1, A2, passivity, storage, the exact loop's radii and the trigger and detector
    constants of agent i (1-based). ``t_d`` is the scenario's own reaction time, if any;
    ``first_onset`` the earliest attack on this agent (for the arming check); ``defense``
    whether the scenario uses defense mode at all (if not, the estimator's findings are
    warnings); ``attack_w`` the fastest sine attack on this agent (rad/s)."""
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
            "assumes passive agents, so its guarantee does not apply (see storage)")
    out += _storage_findings(i, d, storage_error)
    dt = d.dt
    if t_d is not None and abs(t_d - dt) > 1e-12 * max(t_d, dt):
        add("warn", "t_d", f"the scenario's t_d = {t_d * 1e3:g} ms is not the tick "
            f"({dt * 1e3:g} ms): the estimator steps at the tick, so it is designed and run "
            f"with t_d = {dt * 1e3:g} ms")
    h = float(np.linalg.norm(d.gains.H, 2))
    bound = "" if not np.isfinite(d.gains.h_bound) else f" (bound {d.gains.h_bound:.4g})"
    if d.observer_radius < 1:
        add("ok", "observer", f"normal-mode error loop F = Ad - Hd C: radius "
            f"{d.observer_radius:.6f}; ||H|| = {h:.4g}{bound}")
    else:
        add("fail", "observer", f"normal-mode error loop F = Ad - Hd C: radius "
            f"{d.observer_radius:.6f} >= 1: the observer diverges at this tick")
    if d.estimator == "eso":
        defense = _eso_findings(add, d, defense, attack_w)
    else:
        defense = _paper_findings(add, d, defense, attack_w)
    tc = d.trigger
    lam_q = float(np.linalg.eigvalsh(d.Q).min())
    if not 0 < tc.c < lam_q / 2:
        add("fail", "c", f"c = {tc.c} not in (0, lambda_min(Q)/2 = {lam_q / 2:g})")
    how = (f"derived: epsilon = gamma e_max^2 + beta Phi^2 = {d.epsilon:.4g}"
           if d.epsilon_derived else f"epsilon = {d.epsilon:g} from the scenario")
    if d.Omega > 0:
        add("ok", "Omega", f"Omega = epsilon - beta Phi^2 = {d.Omega:.4g} > 0 ({how})")
    else:
        add("fail", "Omega", f"Omega = epsilon - beta Phi^2 = {d.Omega:.4g} <= 0: the event "
            "condition fires at every tick (raise epsilon or lower psi)")
    res = d.resolution
    add("ok", "resolution", f"an actuator step of {res.min_attack:g} leaves at least "
        f"{d.footprint:.3g} x {res.min_attack:g} of innovation within "
        f"{res.within_s * 1e3:g} ms; the trigger keeps |e| < e_max = {d.e_max:.3g}, the "
        f"attack-free innovation bound is {'(e_max + w)' if d.measurement_bound else 'e_max'}"
        f" (1 + l1) = {d.noise_bound:.3g} (l1 = "
        f"{d.l1:.3g})" if d.epsilon_derived else
        f"the trigger keeps |e| < e_max = {d.e_max:.3g}; attack-free innovation bound "
        f"{d.noise_bound:.3g}; a step of {res.min_attack:g} leaves "
        f"{d.footprint * res.min_attack:.3g} within {res.within_s * 1e3:g} ms")
    _sensor_findings(add, d)
    arm = d.arm_s
    late = first_onset is not None and arm >= first_onset
    msg = (f"armed at t = {arm:.3f} s: the initial error's share of the innovation bound "
           f"(R0 = {d.r0:.3g}) has decayed below its noise share")
    if late:
        add("warn", "arming", msg + f", after the attack on this agent at {first_onset:g} s: "
            "Assumption assum_obs fails, that attack cannot be flagged at its onset")
    elif arm > 1.5:
        add("warn", "arming", msg + " (later than 1.5 s)")
    else:
        add("ok", "arming", msg)
    if d.drift is not None:
        dr = d.drift
        add("ok", "drift", f"drift test: the innovation low-passed with tau = "
            f"{dr.tau * 1e3:.3g} ms against its derived bound (noise share {dr.noise:.3g}, "
            f"{dr.ratio:.3g} x the passivity test's); a ramp of slope {res.min_attack:g}/s from "
            f"the arming tick is flagged within {dr.ramp_delay:.3g} s (tau derived: the "
            "soonest of a ladder of 12 from 2 ticks to 1 s)")
    if d.chi is not None:
        add("ok", "baselines", f"baselines beside it (they do not switch unless switch_on "
            f"says so): residual ||r|| > r_bar (the passivity test's bound: no false alarm, "
            f"and it fires wherever the passivity test does); chi2 r' Sigma_r^-1 r > "
            f"{d.chi.threshold:.3g} (chi2_p quantile at 1 - 1e-7 per tick; Sigma_r from the "
            f"reading's error as white noise of variance {d.chi.var_v:.3g} per component: "
            "statistical, its false alarms are counted, not excluded)")
    return out


def _sensor_findings(add, d: AgentDesign) -> None:
    """The sensor's noise and quantisation in the derivation (hil.core.design, **Sensor
    noise**): the readings' error bound, the floor of e_max, which steps stay detectable."""
    sn = d.sensor
    if sn.exact:
        return
    res = d.resolution
    what = (f"{sn.kind} noise of bound {sn.bound:g} per component" if sn.noisy
            else "no noise") + (f", quantum {sn.quantum:g}" if sn.quantum else "")
    msg = (f"sensor: {what}: readings within w = {d.measurement_bound:.3g} of y, which every "
           f"attack-free bound carries beside e_max = {d.e_max:.3g} (floor {d.e_floor:.3g}: "
           f"two readings of a constant output never fire the trigger); a step of at least "
           f"{d.detectable:.3g} is detectable within {res.within_s * 1e3:g} ms")
    if d.detectable > res.min_attack * (1 + 1e-9):
        add("warn", "noise", msg + f", more than min_attack = {res.min_attack:g}: smaller "
            "attacks are not guaranteed to be flagged at this noise")
    else:
        add("ok", "noise", msg + f" (min_attack = {res.min_attack:g})")


def _eso_findings(add, d: AgentDesign, defense: bool, attack_w: float | None) -> bool:
    """The ESO of defense mode (hil.core.eso): its design, or the proof that none exists."""
    e = d.eso
    if e is None or not e.available:
        why = e.reason if e is not None else "the detector's observer is not stable"
        add("warn" if defense else "ok", "defense", "defense mode unavailable for this agent: "
            f"{why}; its alarms are raised, its control stays normal")
        return False
    allowance = e.level * float(d.echo[0])
    add("ok", "estimator", f"ESO extension (not in the paper) beside the detector's "
        f"observer: Kalman gain with the injection a random walk of q = {e.q:.3g}, the "
        f"largest whose estimate noise {e.noise:.3g} is at most a quarter of min_attack "
        f"(bound by {e.bound_by}); error loop radius {e.radius:.6f}; rank [[Ad - I, Bd], "
        f"[C, 0]] = {e.rank} (full: a constant injection is observable)")
    add("ok", "defense", f"defense loop radius {d.defense_radius:.6f} = max(own consensus "
        f"feedback, observer F, ESO error loop), exact at this tick; sine attacks below "
        f"{e.omega:.3g} rad/s are reduced to at most 0.71 of their size, faster ones "
        f"amplified at most {e.peak:.3g} x")
    if defense and attack_w is not None and attack_w > e.omega:
        add("warn", "defense", f"this scenario attacks the agent at up to {attack_w:.3g} rad/s, "
            f"above the ESO's bandwidth {e.omega:.3g} rad/s: there the estimate lags the "
            "attack and can add to its error instead of removing it")
    add("ok", "release", f"back to normal once ||uahat|| <= {d.release_level:.3g} (twice the "
        "ESO's noise bound) with the detector silent; in defense mode and while it decays "
        f"after it the detector's bound carries the allowance for that much compensation "
        f"error ({allowance:.3g}, {allowance / d.noise_bound:.3g} x its noise bound)")
    return defense


def _paper_findings(add, d: AgentDesign, defense: bool, attack_w: float | None) -> bool:
    """The paper's estimator (or the shared-observer ESO of method "eso")."""
    lp = d.loop
    rank = constant_rank(lp.Ad, lp.Bd, lp.C)
    if rank < lp.m + lp.p:
        add("ok", "estimator", f"no ESO: rank [[Ad - I, Bd], [C, 0]] = {rank} < m + p = "
            f"{lp.m + lp.p}, a transmission zero at s = 0: a constant injection with its "
            "steady state leaves y unchanged, so no observer can estimate it; the paper's "
            "estimator is the fallback")
    kind = "paper (attack_estimate)" if d.gains.paper_form else "ESO extension"
    est = d.estimation_radius
    if defense and not d.gains.defense:
        add("warn", "defense", "defense mode unavailable for this agent at this tick: no gain "
            "keeps its estimation loop stable with the detector armed within the scenario's "
            f"arm_within_s (best radius {est:.6f} with a usable observer); its alarms are "
            "raised, its control stays normal")
        defense = False
    bad = "fail" if defense else "warn"
    off = "" if defense else " (defense is off for this agent)"
    if est >= 1:
        add(bad, "estimator", f"{kind}: estimation-error loop M radius {est:.6f} >= 1: the "
            "estimate diverges in defense mode at this tick" + off)
    elif lp.invisible:
        add("warn", "estimator", f"{kind}: estimation-error loop M radius {est:.6f} over the "
            "visible modes, and an eigenvalue at 1: the agent has a transmission zero at "
            "s = 0, so the constant part of an attack is invisible at the output and is not "
            "estimated (it does not move the output either)")
    else:
        add("ok", "estimator", f"{kind}: estimation-error loop M radius {est:.6f}; estimate "
            f"error after a unit step: ISE {d.estimate_ise * 1e3:.3g} ms, slowest time "
            f"constant {lp.slowest_time_constant() * 1e3:.3g} ms")
    if d.defense_radius < 1 or (lp.invisible and d.defense_radius <= 1 + 1e-9):
        add("ok", "defense", f"defense loop radius {d.defense_radius:.6f} (own consensus "
            "feedback and estimation error, exact at this tick); sine attacks below "
            f"{d.bandwidth:.3g} rad/s are partly removed")
        if defense and attack_w is not None and attack_w > d.bandwidth:
            add("warn", "defense", f"this scenario attacks the agent at up to {attack_w:.3g} "
                f"rad/s, above the defense's bandwidth {d.bandwidth:.3g} rad/s: there the "
                "estimate adds to the attack's error instead of removing it")
    else:
        add(bad, "defense", f"defense loop radius {d.defense_radius:.6f} >= 1: defense "
            "mode diverges at this tick" + off)
    add("ok", "release", f"back to normal once ||uahat|| <= {d.release_level:.3g} with the "
        "detector silent (removing that much compensation leaves at most half the noise "
        "bound of innovation)")
    if defense and np.isfinite(d.noise_ratio) and d.noise_ratio > 1.0 + 1e-6:
        add("warn", "release", f"the estimate's own event noise can reach "
            f"{d.noise_ratio:.3g} x the release level (bound e_max x its l1 gain of e): once "
            "attacked, the agent may stay in defense mode, its compensation drifting with the "
            "quantisation of the measurements")
    return defense


def _storage_findings(i: int, d: AgentDesign, error: str | None) -> list[Finding]:
    st = d.storage
    if error is not None or st.mode == "none":
        return [Finding("fail", "storage", i, f"no storage function: {error}")]
    if st.mode == "identity":
        return [Finding("ok" if st.identity_ok else "warn", "storage", i, st.describe())]
    return [Finding("ok" if st.passive else "warn", "storage", i, st.describe() + (
        "" if st.passive else "; the paper's passivity guarantee is replaced by this "
        "dissipativity"))]


def consensus_matrix(models: list[AgentModel], graph: Graph, K: float, dt: float) -> Array:
    """The sampled normal-mode loop with exact outputs, as it runs at tick dt, the command
    applied one tick later: x_{k+1} = Ad x_k + Bd u_{k-1}, u_k = -K (L (x) I_p) C x_k (the
    observers' errors enter it only as inputs: hil.core.loop)."""
    pairs = [zoh_gramian(m.A, dt) for m in models]
    Ad = sla.block_diag(*[a for a, _ in pairs])
    Bd = sla.block_diag(*[g @ m.B for (_, g), m in zip(pairs, models, strict=True)])
    C = sla.block_diag(*[m.C for m in models])
    Lx = np.kron(graph.laplacian, np.eye(models[0].p))
    n, q = Ad.shape[0], Bd.shape[1]
    Z = np.zeros((n + q, n + q))
    Z[:n, :n], Z[:n, n:], Z[n:, :n] = Ad, Bd, -K * Lx @ C
    return Z


def network_findings(models: list[AgentModel], graph: Graph, K: float,
                     dt: float) -> list[Finding]:
    """A3, balance (which guarantees apply), and the sampled consensus loop's stability."""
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
        eig = np.linalg.eigvals(consensus_matrix(models, graph, K, dt))
        worst = eig[np.argmax(np.abs(eig))]
        r = float(np.abs(worst))
        if r > 1 + 1e-9:
            bad = eig[np.abs(eig) > 1 + 1e-9]
            out.append(Finding("fail", "closed_loop", None,
                               f"sampled normal-mode loop unstable at {dt * 1e3:g} ms: radius "
                               f"{r:.6f}; eigenvalues " + ", ".join(fmt_complex(z)
                                                                    for z in bad[:6])))
        elif r > 1 - 1e-9:
            out.append(Finding("warn", "closed_loop", None, "sampled normal-mode loop marginal "
                               f"(eigenvalue {fmt_complex(worst)} on the unit circle): "
                               "outputs synchronise on an undamped motion"))
        else:
            out.append(Finding("ok", "closed_loop", None, "sampled normal-mode loop stable "
                               f"(radius {r:.6f} at {dt * 1e3:g} ms)"))
    return out


def design_constants(d: AgentDesign) -> dict[str, object]:
    """Every derived constant of one agent, JSON-ready."""
    P = d.P_o
    lamP = np.linalg.eigvalsh(P) if np.all(np.isfinite(P)) else np.array([np.nan])
    st = d.storage
    lamS = np.linalg.eigvalsh(st.P)
    trig = dict(d.trigger.__dict__)
    trig["epsilon"] = d.epsilon
    return {
        "method": d.gains.method, "dt": d.dt, "H": d.gains.H.tolist(),
        "H_norm": float(np.linalg.norm(d.gains.H, 2)), "H_bound": d.gains.h_bound,
        "G": d.gains.G.tolist(),
        "observer_radius": d.observer_radius, "estimation_radius": d.estimation_radius,
        "defense_radius": d.defense_radius, "estimate_ise_s": d.estimate_ise,
        "invisible_constant_attack": d.loop.invisible,
        "storage": {"mode": st.mode, "nu": st.nu, "nu_max": st.nu_max, "passive": st.passive,
                    "identity_is_storage": st.identity_ok, "residual": st.residual,
                    "lambda_P": [float(lamS.min()), float(lamS.max())]},
        "lambda_P_o": [float(lamP.min()), float(lamP.max())],
        "alpha": d.alpha, "beta": d.beta, "gamma": d.gamma, "Phi": d.Phi,
        "epsilon": d.epsilon, "epsilon_derived": d.epsilon_derived, "Omega": d.Omega,
        "e_max": d.e_max, "e_threshold": d.e_threshold,
        "sensor": {"noise": d.sensor.kind, "bound": d.sensor.bound, "sigma": d.sensor.sigma,
                   "quantum": d.sensor.quantum, "measurement_bound": d.measurement_bound,
                   "e_floor": d.e_floor, "detectable": d.detectable},
        "chi2": None if d.chi is None else {"threshold": d.chi.threshold,
                                            "var_v": d.chi.var_v,
                                            "sigma_r": d.chi.sigma_r.tolist()},
        "tau_times_sigma": d.e_threshold / 2.0,
        "l1": d.l1, "footprint": d.footprint, "noise_bound": d.noise_bound, "R0": d.r0,
        "arm_s": d.arm_s, "release_level": d.release_level,
        "estimator": d.estimator, "defense_available": d.defense_available,
        "eso": None if d.eso is None else {
            "available": d.eso.available, "reason": d.eso.reason, "omega": d.eso.omega,
            "radius": d.eso.radius, "noise": d.eso.noise, "rank": d.eso.rank,
            "L": None if d.eso.L is None else d.eso.L.tolist()},
        "drift": None if d.drift is None else {
            "tau_s": d.drift.tau, "noise": d.drift.noise, "ramp_delay_s": d.drift.ramp_delay,
            "ratio_to_passivity": d.drift.ratio},
        "trigger": trig,
    }
