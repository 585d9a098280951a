"""The switching controller: (switching_control), (control_matrix_observer), (control_defense_mode).

u = (1 - delta) u^n + delta u^d with u^n = -K L yhat and u^d = u^n - uahat. The mode logic
delta is the part the paper leaves open; two policies:

* ``latched``: once an attack is detected the agent stays in defense mode;
* ``hysteresis``: back to normal once, for ``release`` ticks in a row, the detector has been
  silent and ||uahat|| <= release_level (the agent's derived level, hil.core.design: removing
  that much compensation is never itself flagged); the paper's estimator is then switched
  off (the ESO of hil.core.eso runs on: its estimate is what says the attack is gone). The
  detector stays armed; its bound carries the derived allowance for a compensation error of
  at most the release level in defense mode and while it decays after it
  (hil.core.detector).

``ControllerBank`` composes the observer, the estimator, the detector and the switching law
of N agents; a network node runs the same class with N = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hil.core.detector import (
    NEVER,
    DetectorParams,
    DetectorState,
    DetectorTerms,
    PassivityDetector,
    detector_step,
)
from hil.core.eso import eso_step
from hil.core.estimator import AttackEstimator, estimator_reset, estimator_step
from hil.core.jit import jit, mv, norm_rows
from hil.core.observer import Observer, ObserverParams, observer_step

Array = np.ndarray

POLICIES = ("latched", "hysteresis")
NORMAL, DEFENSE = 0, 1


class ConsensusArgs(NamedTuple):
    """The consensus gain and the Laplacian rows in CSR form (consensus_apply's order)."""

    K: float
    indptr: Array
    indices: Array
    data: Array


class LawParams(NamedTuple):
    """The switching policy: hysteresis (else latched) and the quiet ticks of a release."""

    hysteresis: bool
    release_ticks: int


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

    def args(self) -> ConsensusArgs:
        return ConsensusArgs(self.K, self.indptr, self.indices, self.data)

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
def law_update(flag, violation, uahat_norm, alarm, quiet, params, level, raised, released):
    """One tick of the mode logic, in place; params: LawParams, level the per-agent release
    level."""
    hysteresis, release_ticks = params.hysteresis, params.release_ticks
    for k in range(alarm.shape[0]):
        r = flag[k] and not alarm[k]
        calm = not violation[k] and uahat_norm[k] <= level[k]
        quiet[k] = quiet[k] + 1 if calm else 0
        rel = hysteresis and alarm[k] and quiet[k] >= release_ticks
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

    def __init__(self, n: int, policy: str, release_ticks: int, release_level: Array,
                 defense_enabled: bool | Array = True) -> None:
        if policy not in POLICIES:
            raise ValueError(f"unknown switching policy {policy!r}; use one of {POLICIES}")
        self.policy = policy
        self.params = LawParams(policy == "hysteresis", max(1, int(release_ticks)))
        # Copies (np.array), never views: a broadcast view of one agent is read-only, another
        # type to numba than the writable copy a warm-up makes, so a node would compile
        # controller_step again at its first tick.
        self.level = np.array(np.broadcast_to(release_level, (n,)), dtype=float)
        #: per agent: whether its alarm switches it to defense mode
        self.defense_enabled = np.array(np.broadcast_to(
            np.asarray(defense_enabled, dtype=np.bool_), (n,)))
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
                   self.params, self.level, raised, released)
        return raised, released


class LawState(NamedTuple):
    """The switching law's state (alarm, ticks quiet) and its release level, per agent."""

    alarm: Array
    quiet: Array
    level: Array


class EsoParams(NamedTuple):
    """The agents' ESOs, padded (hil.core.eso.padded)."""

    Aa: Array
    Ba: Array
    La: Array
    Ca: Array


class ControllerArgs(NamedTuple):
    """What controller_step reads and updates besides (ybar, u^n): the bank's parts."""

    obs: ObserverParams
    xhat: Array
    #: the observer input of the previous tick (what the plant applies over this one)
    u_prev: Array
    G: Array
    uahat: Array
    eso: EsoParams
    #: the ESO's state and input (the command sent at the previous tick)
    z: Array
    c_prev: Array
    #: per agent: the ESO is its estimator (else the paper's, G)
    separate: Array
    det_params: DetectorParams
    det_state: DetectorState
    law_params: LawParams
    law_state: LawState
    defense_enabled: Array


class ControllerOut(NamedTuple):
    """What controller_step writes, per agent: the control and the detector's terms."""

    u: Array
    yhat: Array
    uahat_used: Array
    mode: Array
    terms: DetectorTerms
    raised: Array
    released: Array


@jit
def controller_step(ybar, un, args, out, fixed=False):
    """One controller tick of every agent (the order of ControllerBank.step), in place.

    args: ControllerArgs; out: ControllerOut (records read by field name). With ``fixed``,
    ``un`` holds the command the tick sent (a re-run of a tick whose command crossed the
    network already, hil.core.history): the kernel reproduces it, with u^n = u + the
    compensation of this run.
    """
    Ad, Bd, Hd, C = args.obs.Ad, args.obs.Bd, args.obs.Hd, args.obs.C
    xhat, u_prev, G, uahat = args.xhat, args.u_prev, args.G, args.uahat
    z, c_prev, separate = args.z, args.c_prev, args.separate
    alarm, quiet, level = args.law_state.alarm, args.law_state.quiet, args.law_state.level
    defense_enabled = args.defense_enabled
    since = args.det_state.since
    u, yhat, uahat_used, mode = out.u, out.yhat, out.uahat_used, out.mode
    terms, raised, released = out.terms, out.raised, out.released
    flag, viol = terms.flag, terms.violation
    n, p = un.shape
    off = z.shape[1] - p
    mv(C, xhat, yhat)
    innovation = ybar - yhat
    eso_step(args.eso.Aa, args.eso.Ba, args.eso.La, args.eso.Ca, z, c_prev, ybar)
    defense = np.empty(n, dtype=np.bool_)
    paper = np.empty(n, dtype=np.bool_)
    un_eff = np.empty((n, p))
    for k in range(n):
        defense[k] = alarm[k] and defense_enabled[k]
        paper[k] = defense[k] and not separate[k]
        for j in range(p):
            if separate[k]:
                uahat[k, j] = z[k, off + j]  # the ESO's estimate after this tick's update
            c = uahat[k, j] if defense[k] else 0.0
            uahat_used[k, j] = uahat[k, j]
            if fixed:
                u[k, j] = un[k, j]
                un_eff[k, j] = un[k, j] + c
            else:
                un_eff[k, j] = un[k, j]
                u[k, j] = un[k, j] - c
    detector_step(u_prev, yhat, xhat, innovation, args.det_params, args.det_state, terms)
    estimator_step(G, uahat, innovation, paper)
    nrm = np.empty(n)
    norm_rows(uahat, nrm)
    law_update(flag, viol, nrm, alarm, quiet, args.law_params, level, raised, released)
    changed = np.empty(n, dtype=np.bool_)
    for k in range(n):
        changed[k] = (raised[k] or released[k]) and not separate[k]
    estimator_reset(uahat, changed)
    for k in range(n):
        mode[k] = DEFENSE if (alarm[k] and defense_enabled[k]) else NORMAL
        if mode[k] == DEFENSE:
            since[k] = 0
        elif since[k] < NEVER:
            since[k] += 1
    observer_step(Ad, Bd, Hd, xhat, u_prev, innovation)
    for k in range(n):
        for j in range(p):
            u_prev[k, j] = un_eff[k, j]
            c_prev[k, j] = u[k, j]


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
        self._args: ControllerArgs | None = None

    def kernel_args(self) -> ControllerArgs:
        """The bank's parts as controller_step takes them (views: it updates them; made
        once, since no part's array is ever replaced)."""
        if self._args is None:
            self._args = self._make_args()
        return self._args

    def _make_args(self) -> ControllerArgs:
        law = self.law
        e = self.estimator
        return ControllerArgs(self.observer.params(), self.observer.xhat, self.observer.u_prev,
                              e.G, e.uahat, EsoParams(e.Aa, e.Ba, e.La, e.Ca), e.z, e.c_prev,
                              e.separate, self.detector.params,
                              self.detector.state, law.params,
                              LawState(law.alarm, law.quiet, law.level), law.defense_enabled)

    def new_out(self) -> ControllerOut:
        n, p = self.n, self.p
        b = lambda: np.empty(n, dtype=np.bool_)  # noqa: E731
        return ControllerOut(np.empty((n, p)), np.empty((n, p)), np.empty((n, p)),
                             np.empty(n, dtype=np.int64), self.detector.new_out(), b(), b())

    def step(self, ybar: Array, un: Array) -> ControlStep:
        """One controller tick given the latest authenticated ybar and u^n of every agent.

        Order: the control uses the previous estimate (u = u^n - delta uahat_{k-1}); the
        detector tests the tick's passivity balance (with the input the plant applies over
        this tick, the previous u^n); the estimator steps on ybar - yhat; the law sets delta
        for the next tick; the observer, driven by that applied input and the held
        innovation, steps last.
        """
        out = self.new_out()
        controller_step(np.ascontiguousarray(ybar, dtype=float),
                        np.ascontiguousarray(un, dtype=float), self.kernel_args(), out)
        return step_of(out, self.law.alarm)


def step_of(out: ControllerOut, alarm: Array) -> ControlStep:
    return ControlStep(out.u, out.yhat, out.uahat_used, out.mode, alarm.copy(), out.terms,
                       out.raised, out.released)
