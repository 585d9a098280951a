"""The passivity-based attack detector (passivity_inequality across the observer).

Definition def_detectable: an attack is detected when the pair (u, yhat) across the observer
violates u^T yhat >= d/dt S(xhat) with S = (1/2) xhat^T xhat. Readings the paper leaves open:

* u is the observer's input u + uahat (equal to u^n in both modes), the signal that enters
  the storage balance of the observer;
* d/dt S = xhat^T (d/dt xhat), with d/dt xhat taken from (observer) at the tick (exact, not
  a finite difference);
* the test needs a margin: with a stale ybar the balance is never exactly met;
* arming rule (Assumption assum_obs: the observer has converged before an attack): an
  agent's detector arms once, for arm_hold ticks in a row, ||ybar - yhat|| <= arm_tol (the
  scenario's arm_tol plus the agent's event threshold, see hil.scenario.assemble) and
  the inequality itself held (statistic >= -margin). Before that, the observer start-up
  transient violates the inequality (DESIGN note 3): a small innovation alone is not enough,
  the fast observer of case A matches y long before its storage balance settles. An attack
  that starts before arming is therefore not detected (the assumption is violated).

Two forms:
* ``instantaneous``: violation when u^T yhat - dS/dt < -margin;
* ``windowed`` (dissipation form): violation when
  int_{t-W}^{t} u^T yhat ds - (S(t) - S(t-W)) < -margin, over a window of W ticks.
A detection is ``confirm`` consecutive violating ticks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.core.batch import dot

Array = np.ndarray

FORMS = ("instantaneous", "windowed")


@dataclass(frozen=True)
class DetectorTerms:
    """Per-agent passivity terms of one tick (recorded in status messages)."""

    S: Array
    dS: Array
    supply: Array
    statistic: Array
    violation: Array
    flag: Array
    armed: Array


class PassivityDetector:
    """N detectors sharing a form; margins and arming constants are arrays of shape (N,)."""

    def __init__(self, n: int, dt: float, form: str, window_ticks: int, margin: Array,
                 arm_tol: Array, arm_hold_ticks: int, confirm_ticks: int = 1) -> None:
        if form not in FORMS:
            raise ValueError(f"unknown detector form {form!r}; use one of {FORMS}")
        self.dt = dt
        self.form = form
        self.W = max(1, int(window_ticks))
        self.margin = np.broadcast_to(np.asarray(margin, dtype=float), (n,)).copy()
        self.arm_tol = np.broadcast_to(np.asarray(arm_tol, dtype=float), (n,)).copy()
        self.arm_hold = max(1, int(arm_hold_ticks))
        self.confirm = max(1, int(confirm_ticks))
        self.armed = np.zeros(n, dtype=bool)
        self.calm = np.zeros(n, dtype=np.int64)
        self.streak = np.zeros(n, dtype=np.int64)
        # Ring buffers for the windowed form: supply integral and storage, W + 1 samples.
        self._supply_cum = np.zeros((self.W + 1, n))
        self._storage = np.zeros((self.W + 1, n))
        self._filled = np.zeros(n, dtype=np.int64)
        self._k = 0
        self._cum = np.zeros(n)

    def disarm(self, mask: Array) -> None:
        """Forget the arming and the window of the agents in ``mask`` (e.g. after a restart)."""
        self.armed[mask] = False
        self.calm[mask] = 0
        self.streak[mask] = 0

    def step(self, u_obs: Array, yhat: Array, xhat: Array, xhat_dot: Array,
             innovation: Array) -> DetectorTerms:
        """Evaluate the passivity inequality for one tick."""
        S = 0.5 * dot(xhat, xhat)
        dS = dot(xhat, xhat_dot)
        supply = dot(u_obs, yhat)
        if self.form == "instantaneous":
            stat, full = supply - dS, np.ones_like(self.armed)
        else:
            stat, full = self._window(S, supply)
        holds = stat >= -self.margin
        calm = full & holds & (np.linalg.norm(innovation, axis=1) <= self.arm_tol)
        self.calm = np.where(calm, self.calm + 1, 0)
        self.armed |= self.calm >= self.arm_hold
        violation = self.armed & ~holds
        self.streak = np.where(violation, self.streak + 1, 0)
        flag = self.streak >= self.confirm
        return DetectorTerms(S, dS, supply, stat, violation, flag, self.armed.copy())

    def _window(self, S: Array, supply: Array) -> tuple[Array, Array]:
        """Dissipation over the last W ticks, and which agents have a full window."""
        self._cum = self._cum + supply * self.dt
        slot = self._k % (self.W + 1)
        self._supply_cum[slot] = self._cum
        self._storage[slot] = S
        self._k += 1
        old = self._k % (self.W + 1)
        self._filled = np.minimum(self._filled + 1, self.W + 1)
        # Supplied energy over ticks k-W+1..k minus the rise of stored energy S_k - S_{k-W}.
        stat = (self._cum - self._supply_cum[old]) - (S - self._storage[old])
        return stat, self._filled > self.W
