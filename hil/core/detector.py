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

from hil.core.jit import jit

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


@jit
def detector_step(u_obs, yhat, xhat, xdot, innovation, params, state, out):
    """One tick of the passivity test for every agent (see the module docstring).

    params = (form, W, dt, margin, arm_tol, arm_hold, confirm), form 0 instantaneous and 1
    windowed; state = (armed, calm, streak, supply_cum, storage, filled, k, cum) is updated
    in place; out = (S, dS, supply, statistic, violation, flag).
    """
    form, W, dt, margin, arm_tol, arm_hold, confirm = params
    armed, calm, streak, supply_cum, storage, filled, kk, cum = state
    S, dS, supply, stat, violation, flag = out
    n, m = xhat.shape
    p = yhat.shape[1]
    slot = kk[0] % (W + 1)
    if form == 1:
        kk[0] += 1
    old = kk[0] % (W + 1)
    for k in range(n):
        s = 0.0
        ds = 0.0
        for j in range(m):
            s += xhat[k, j] * xhat[k, j]
            ds += xhat[k, j] * xdot[k, j]
        s *= 0.5
        w = 0.0
        e = 0.0
        for j in range(p):
            w += u_obs[k, j] * yhat[k, j]
            e += innovation[k, j] * innovation[k, j]
        S[k], dS[k], supply[k] = s, ds, w
        full = True
        if form == 0:
            st = w - ds
        else:
            # Supplied energy over ticks k-W+1..k minus the rise of stored energy S_k - S_{k-W}.
            cum[k] += w * dt
            supply_cum[slot, k] = cum[k]
            storage[slot, k] = s
            if filled[k] < W + 1:
                filled[k] += 1
            st = (cum[k] - supply_cum[old, k]) - (s - storage[old, k])
            full = filled[k] > W
        stat[k] = st
        holds = st >= -margin[k]
        if full and holds and np.sqrt(e) <= arm_tol[k]:
            calm[k] += 1
        else:
            calm[k] = 0
        if calm[k] >= arm_hold:
            armed[k] = True
        v = armed[k] and not holds
        violation[k] = v
        streak[k] = streak[k] + 1 if v else 0
        flag[k] = streak[k] >= confirm


@jit
def detector_disarm(state, mask):
    armed, calm, streak = state[0], state[1], state[2]
    for k in range(armed.shape[0]):
        if mask[k]:
            armed[k] = False
            calm[k] = 0
            streak[k] = 0


class PassivityDetector:
    """N detectors sharing a form; margins and arming constants are arrays of shape (N,)."""

    def __init__(self, n: int, dt: float, form: str, window_ticks: int, margin: Array,
                 arm_tol: Array, arm_hold_ticks: int, confirm_ticks: int = 1) -> None:
        if form not in FORMS:
            raise ValueError(f"unknown detector form {form!r}; use one of {FORMS}")
        self.n = n
        self.form = form
        W = max(1, int(window_ticks))
        vec = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()  # noqa: E731
        self.params = (FORMS.index(form), W, float(dt), vec(margin), vec(arm_tol),
                       max(1, int(arm_hold_ticks)), max(1, int(confirm_ticks)))
        self.state = (np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.int64),
                      np.zeros(n, dtype=np.int64), np.zeros((W + 1, n)), np.zeros((W + 1, n)),
                      np.zeros(n, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(n))

    @property
    def armed(self) -> Array:
        return self.state[0]

    def disarm(self, mask: Array) -> None:
        """Forget the arming of the agents in ``mask`` (e.g. after returning to normal)."""
        detector_disarm(self.state, np.asarray(mask, dtype=np.bool_))

    def new_out(self) -> tuple:
        n = self.n
        return (np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_))

    def step(self, u_obs: Array, yhat: Array, xhat: Array, xhat_dot: Array,
             innovation: Array) -> DetectorTerms:
        """Evaluate the passivity inequality for one tick."""
        out = self.new_out()
        c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        detector_step(c(u_obs), c(yhat), c(xhat), c(xhat_dot), c(innovation), self.params,
                      self.state, out)
        return DetectorTerms(*out, self.armed.copy())
