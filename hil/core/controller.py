"""The switching controller: (switching_control), (control_matrix_observer), (control_defense_mode).

u = (1 - delta) u^n + delta u^d with u^n = -K L yhat and u^d = u^n - uahat. The mode logic
delta is the part the paper leaves open; two policies:

* ``latched``: once an attack is detected the agent stays in defense mode;
* ``hysteresis``: back to normal once the detector has been silent for ``release`` ticks and
  ||uahat|| <= release_level; the estimator is then switched off and the detector re-arms.

``ControllerBank`` composes the observer, the estimator, the detector and the switching law
of N agents; a network node runs the same class with N = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.core.detector import DetectorTerms, PassivityDetector, detector_disarm, detector_step
from hil.core.estimator import AttackEstimator, estimator_reset, estimator_step
from hil.core.jit import jit, mv, norm_rows
from hil.core.observer import Observer, observer_derivative, observer_step

Array = np.ndarray

POLICIES = ("latched", "hysteresis")
NORMAL, DEFENSE = 0, 1


@jit
def consensus_apply(K, indptr, indices, data, yhat, out):
    """out[r] = -K sum_j L[r, j] yhat[j] over the non-zeros of L's rows (CSR)."""
    p = yhat.shape[1]
    for r in range(indptr.shape[0] - 1):
        for c in range(p):
            s = 0.0
            for q in range(indptr[r], indptr[r + 1]):
                s += data[q] * yhat[indices[q], c]
            out[r, c] = -K * s


class Consensus:
    """(control_matrix_observer): u^n_i = -K sum_j L_s[i, j] yhat_j for some rows of L_s.

    Sparse, so that a node needs only its neighbours and the simulator scales to large N;
    the same kernel serves both (same sums in the same order).
    """

    def __init__(self, K: float, laplacian_rows: Array) -> None:
        L = np.atleast_2d(np.asarray(laplacian_rows, dtype=float))
        self.K = float(K)
        rows, cols = np.nonzero(L)
        self.indptr = np.searchsorted(rows, np.arange(L.shape[0] + 1)).astype(np.int64)
        self.indices = cols.astype(np.int64)
        self.data = L[rows, cols].astype(float)
        self.n = L.shape[0]

    def args(self) -> tuple:
        return (self.K, self.indptr, self.indices, self.data)

    def apply(self, yhat: Array) -> Array:
        """u^n of the rows' agents from the estimated outputs of all N agents (N, p)."""
        yhat = np.ascontiguousarray(yhat, dtype=float)
        out = np.empty((self.n, yhat.shape[1]))
        consensus_apply(*self.args(), yhat, out)
        return out


def consensus_input(K: float, laplacian_rows: Array, yhat: Array) -> Array:
    """u^n for the given rows of L_s against yhat of all N agents (zeros where not a
    neighbour); see Consensus for repeated use."""
    return Consensus(K, laplacian_rows).apply(yhat)


@dataclass(frozen=True)
class ControlStep:
    """What one controller tick produces (published as u, yhat and status)."""

    u: Array
    yhat: Array
    uahat: Array
    mode: Array
    alarm: Array
    terms: DetectorTerms
    raised: Array
    released: Array


@jit
def law_update(flag, violation, uahat_norm, alarm, quiet, params, raised, released):
    """One tick of the mode logic, in place; params = (hysteresis, release_ticks, level)."""
    hysteresis, release_ticks, release_level = params
    for k in range(alarm.shape[0]):
        r = flag[k] and not alarm[k]
        quiet[k] = 0 if violation[k] else quiet[k] + 1
        rel = (hysteresis and alarm[k] and quiet[k] >= release_ticks
               and uahat_norm[k] <= release_level)
        alarm[k] = (alarm[k] or r) and not rel
        if r:
            quiet[k] = 0
        raised[k] = r
        released[k] = rel


class SwitchingLaw:
    """The mode logic delta of N agents.

    The alarm (an attack is believed present) is raised by a detection and released by the
    policy; delta follows the alarm when defense is enabled and stays 0 otherwise, so a
    run without defense still reports when it would have switched.
    """

    def __init__(self, n: int, policy: str, release_ticks: int, release_level: float,
                 defense_enabled: bool = True) -> None:
        if policy not in POLICIES:
            raise ValueError(f"unknown switching policy {policy!r}; use one of {POLICIES}")
        self.policy = policy
        self.params = (policy == "hysteresis", max(1, int(release_ticks)), float(release_level))
        self.defense_enabled = bool(defense_enabled)
        self.alarm = np.zeros(n, dtype=np.bool_)
        self.quiet = np.zeros(n, dtype=np.int64)

    @property
    def mode(self) -> Array:
        """delta of (switching_control): DEFENSE while the alarm is up and defense enabled."""
        return np.where(self.alarm & self.defense_enabled, DEFENSE, NORMAL)

    def update(self, flag: Array, violation: Array, uahat_norm: Array) -> tuple[Array, Array]:
        """Apply one tick of the policy; returns the masks of alarms raised and released."""
        n = self.alarm.shape[0]
        raised, released = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        law_update(np.asarray(flag, dtype=np.bool_), np.asarray(violation, dtype=np.bool_),
                   np.ascontiguousarray(uahat_norm, dtype=float), self.alarm, self.quiet,
                   self.params, raised, released)
        return raised, released


@jit
def controller_step(ybar, un, obs, xhat, est, est_state, det_params, det_state, law_params,
                    law_state, defense_enabled, out):
    """One controller tick of every agent (the order of ControllerBank.step), in place.

    obs = (A, B, H, C, Ad, Bu, By); est = (G_step, period); est_state = (uahat, ticks);
    law_state = (alarm, quiet); out = (u, yhat, uahat_used, mode, S, dS, supply, statistic,
    violation, flag, raised, released, armed).
    """
    A, B, H, C, Ad, Bu, By = obs
    G_step, period = est
    uahat, est_ticks = est_state
    alarm, quiet = law_state
    u, yhat, uahat_used, mode, S, dS, supply, stat, viol, flag, raised, released, armed = out
    n, p = un.shape
    mv(C, xhat, yhat)
    innovation = ybar - yhat
    defense = np.empty(n, dtype=np.bool_)
    for k in range(n):
        defense[k] = alarm[k] and defense_enabled
        for j in range(p):
            uahat_used[k, j] = uahat[k, j]
            u[k, j] = un[k, j] - uahat[k, j] if defense[k] else un[k, j]
    xdot = np.empty_like(xhat)
    observer_derivative(A, B, H, xhat, un, innovation, xdot)
    detector_step(un, yhat, xhat, xdot, innovation, det_params, det_state,
                  (S, dS, supply, stat, viol, flag))
    estimator_step(G_step, period, uahat, est_ticks, innovation, defense)
    nrm = np.empty(n)
    norm_rows(uahat, nrm)
    law_update(flag, viol, nrm, alarm, quiet, law_params, raised, released)
    changed = np.empty(n, dtype=np.bool_)
    for k in range(n):
        changed[k] = raised[k] or released[k]
    estimator_reset(uahat, est_ticks, changed)
    detector_disarm(det_state, released)
    for k in range(n):
        mode[k] = DEFENSE if (alarm[k] and defense_enabled) else NORMAL
        armed[k] = det_state[0][k]
    observer_step(Ad, Bu, By, xhat, un, ybar)


class ControllerBank:
    """Observer + detector + estimator + switching law for N agents, one tick at a time."""

    def __init__(self, observer: Observer, estimator: AttackEstimator,
                 detector: PassivityDetector, law: SwitchingLaw) -> None:
        self.observer = observer
        self.estimator = estimator
        self.detector = detector
        self.law = law
        self.n = observer.xhat.shape[0]
        self.p = observer.P

    def kernel_args(self) -> tuple:
        """The arguments of controller_step after (ybar, un), without ``out``."""
        e = self.estimator
        return (self.observer.params(), self.observer.xhat, (e.G_step, e.period),
                (e.uahat, e.ticks), self.detector.params, self.detector.state,
                self.law.params, (self.law.alarm, self.law.quiet), self.law.defense_enabled)

    def new_out(self) -> tuple:
        n, p = self.n, self.p
        b = lambda: np.empty(n, dtype=np.bool_)  # noqa: E731
        f = lambda: np.empty(n)  # noqa: E731
        return (np.empty((n, p)), np.empty((n, p)), np.empty((n, p)),
                np.empty(n, dtype=np.int64), f(), f(), f(), f(), b(), b(), b(), b(), b())

    def step(self, ybar: Array, un: Array) -> ControlStep:
        """One controller tick given the latest authenticated ybar and u^n of every agent.

        Order: the control uses the previous estimate (u = u^n - delta uahat_{k-1}); the
        observer is driven by u + uahat = u^n; the estimator then steps on ybar - yhat; the
        detector tests the tick's passivity balance and the law sets delta for the next tick.
        """
        out = self.new_out()
        controller_step(np.ascontiguousarray(ybar, dtype=float),
                        np.ascontiguousarray(un, dtype=float), *self.kernel_args(), out)
        return step_of(out, self.law.alarm)


def step_of(out: tuple, alarm: Array) -> ControlStep:
    u, yhat, uahat, mode, S, dS, supply, stat, viol, flag, raised, released, armed = out
    return ControlStep(u, yhat, uahat, mode, alarm.copy(),
                       DetectorTerms(S, dS, supply, stat, viol, flag, armed), raised, released)
