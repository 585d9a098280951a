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

from hil.core.detector import DetectorTerms, PassivityDetector
from hil.core.estimator import AttackEstimator
from hil.core.observer import Observer

Array = np.ndarray

POLICIES = ("latched", "hysteresis")
NORMAL, DEFENSE = 0, 1


def consensus_input(K: float, laplacian_rows: Array, yhat: Array) -> Array:
    """(control_matrix_observer): u^n_i = -K sum_j L_s[i, j] yhat_j.

    ``laplacian_rows`` is (n, N) and ``yhat`` is (N, p): rows of L_s for the n controlled
    agents against the estimated outputs of all N agents (zeros where not a neighbour).
    """
    return -K * (laplacian_rows @ yhat)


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
        self.release_ticks = max(1, int(release_ticks))
        self.release_level = float(release_level)
        self.defense_enabled = defense_enabled
        self.alarm = np.zeros(n, dtype=bool)
        self.quiet = np.zeros(n, dtype=np.int64)

    @property
    def mode(self) -> Array:
        """delta of (switching_control): DEFENSE while the alarm is up and defense enabled."""
        return np.where(self.alarm & self.defense_enabled, DEFENSE, NORMAL)

    def update(self, flag: Array, violation: Array, uahat_norm: Array) -> tuple[Array, Array]:
        """Apply one tick of the policy; returns the masks of alarms raised and released."""
        raised = flag & ~self.alarm
        self.quiet = np.where(violation, 0, self.quiet + 1)
        released = np.zeros_like(raised)
        if self.policy == "hysteresis":
            released = (self.alarm & (self.quiet >= self.release_ticks)
                        & (uahat_norm <= self.release_level))
        self.alarm = (self.alarm | raised) & ~released
        self.quiet[raised] = 0
        return raised, released


class ControllerBank:
    """Observer + detector + estimator + switching law for N agents, one tick at a time."""

    def __init__(self, observer: Observer, estimator: AttackEstimator,
                 detector: PassivityDetector, law: SwitchingLaw) -> None:
        self.observer = observer
        self.estimator = estimator
        self.detector = detector
        self.law = law

    def step(self, ybar: Array, un: Array) -> ControlStep:
        """One controller tick given the latest authenticated ybar and u^n of every agent.

        Order: the control uses the previous estimate (u = u^n - delta uahat_{k-1}); the
        observer is driven by u + uahat = u^n; the estimator then steps on ybar - yhat; the
        detector tests the tick's passivity balance and the law sets delta for the next tick.
        """
        obs = self.observer
        yhat = obs.output()
        innovation = ybar - yhat
        defense = self.law.mode == DEFENSE
        uahat = self.estimator.uahat.copy()
        u = un - np.where(defense[:, None], uahat, 0.0)
        u_obs = un
        terms = self.detector.step(u_obs, yhat, obs.xhat, obs.derivative(u_obs, innovation),
                                   innovation)
        self.estimator.step(innovation, defense)
        raised, released = self.law.update(terms.flag, terms.violation,
                                           np.linalg.norm(self.estimator.uahat, axis=1))
        if raised.any() or released.any():
            self.estimator.reset(raised | released)
        if released.any():
            self.detector.disarm(released)
        obs.step(u_obs, ybar)
        return ControlStep(u, yhat, uahat, self.law.mode, self.law.alarm.copy(), terms, raised,
                           released)
