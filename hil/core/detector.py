"""The passivity-based attack detector (passivity_inequality across the observer).

Definition def_detectable: an attack is detected when the pair (u, yhat) across the observer
violates u^T yhat >= d/dt S(xhat). Readings the paper leaves open, each derived in
hil.core.design and printed by ``hil check``:

* u is the observer's input u + uahat (= u^n in both modes) that the plant applies over the
  tick, i.e. the previous tick's (hil.core.observer); d/dt S is exact, from (observer) at
  the tick with the innovation r = ybar - yhat the controller holds;
* S = (1/2) xhat^T P xhat with P from hil.core.storage (the paper's P = I only with
  ``storage = "identity"``), and the supply u^T yhat - nu u^T u (nu < 0 for an agent with a
  shortage of passivity, 0 otherwise);
* then, exactly, statistic = supply - dS/dt = D(xhat, u) - xhat^T P H r with D >= 0 by the
  storage LMI: the attack enters only through the innovation. Without attack the innovation
  is bounded by r_bar_k = R0 sup_{j>=k} ||C F^j|| + e_max (1 + l1) (hil.core.design), so

      statistic < -( ||H^T P xhat|| r_bar_k + res (|xhat|^2 + |u|^2) + rounding )

  never happens without an attack: that right side is the threshold (the margin, derived,
  not tuned; ``res`` is the storage solver's residual, rounding 1e-9 of the terms' size);
* arming (Assumption assum_obs): the detector tests from tick ``arm_ticks`` (counted from the
  controller's first measurement) on, when the initial error's share of r_bar has decayed
  below its noise share: a fixed time of the design, which no event can reset;
* a decision delay (``delay_ticks``, networked runs only: the history horizon of
  hil.nodes.control_loop): the test of tick k is decided once the caller says that no
  measurement still on its way can change it (``settle``: every measurement up to tick k
  is in), and at the latest ``delay`` ticks after it. A test decided at that deadline
  without its data is *void*: it counts as no violation and is counted (``voided``), so
  that a controller short of data says it was blind instead of guessing; the caller
  re-runs the observer and these tests when a late measurement comes
  (hil.core.history), so a test is decided on the data the gateway sent, never on a
  held ybar that the gateway had already replaced.

Two forms: ``instantaneous`` (the test at every tick) and ``windowed`` (dissipation form: the
statistic and its threshold integrated over the last W ticks). Beside it runs the drift test
of hil.core.drift (the innovation low-passed, against its own derived bound), so that slowly
growing attacks are flagged while they grow. A tick violates when either test does
(``tests``: bit 1 passivity, bit 2 drift, of the ticks decided); a detection is ``confirm``
consecutive violating ticks. The baselines of hil.core.baseline (bit 4 residual, bit 8
chi2) run on the same innovation and arming and are recorded in ``tests``; only the tests
in ``switch`` (default passivity and drift) count towards a detection.

In defense mode and after it both bounds carry an allowance for a compensation error of at
most the release level (``level`` times the innovation it can leave: the full sum in defense
mode, its tail since the return to normal after it; hil.core.eso): the switching law returns
to normal only once the estimate is below that level, so removing it is never itself an
alarm. The widening is finite and derived, and none before the first alarm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from hil.core.batch import pad_stack
from hil.core.jit import jit

Array = np.ndarray

FORMS = ("instantaneous", "windowed")


class DetectorTerms(NamedTuple):
    """Per-agent passivity terms of one tick (recorded in status messages); also the
    ``out`` of detector_step, which fills it in place."""

    S: Array
    dS: Array
    supply: Array
    statistic: Array
    threshold: Array
    violation: Array
    flag: Array
    armed: Array
    #: the drift test's statistic ||z_k|| and bound z_bar_k (hil.core.drift)
    drift: Array
    drift_threshold: Array
    #: which tests violated at the ticks decided (bit 1 passivity, bit 2 drift, and the
    #: baselines of hil.core.baseline: bit 4 residual, bit 8 chi2)
    tests: Array


#: ``DetectorTerms.tests`` bits.
PASSIVITY, DRIFT, RESIDUAL, CHI2 = 1, 2, 4, 8
TESTS = (("passivity", PASSIVITY), ("drift", DRIFT), ("residual", RESIDUAL), ("chi2", CHI2))
#: the tests whose violations raise the alarm that switches the controller, by default
SWITCHING = PASSIVITY | DRIFT


def test_names(bits: int) -> list[str]:
    """The names of the tests in a ``tests`` bit mask."""
    return [n for n, b in TESTS if int(bits) & b]


def test_mask(names: Sequence[str]) -> int:
    """The ``tests`` bit mask of these test names."""
    return sum(b for n, b in TESTS if n in set(names))


class DetectorParams(NamedTuple):
    """The detectors' constants (see detector_step); per agent unless said otherwise."""

    form: int  # 0 instantaneous, 1 windowed (all agents)
    W: int  # window ticks (all agents)
    dt: float
    confirm: int  # consecutive violating ticks of a detection
    A: Array
    B: Array
    H: Array
    P: Array
    nu: Array
    noise: Array
    env: Array  # the initial error's envelope of r_bar, per tick
    env_len: Array
    arm_ticks: Array
    res: Array  # the storage solver's residual
    delay: int  # decision delay, ticks (all agents)
    lam: Array  # the drift filter's pole
    d_noise: Array  # the drift bound's noise share
    d_env: Array  # its initial error share, per tick
    d_env_len: Array
    d_tail: Array  # its compensation allowance per unit of level, per tick since defense
    d_tail_len: Array
    echo: Array  # the passivity bound's compensation allowance per unit of level
    echo_len: Array
    level: Array  # the release level (the compensation error the allowances are for)
    chi_inv: Array  # the chi-square baseline's Sigma_r^-1 (n, p, p)
    chi_thr: Array  # and its threshold
    switch: int  # the tests whose violations count towards a detection (all agents)


class DetectorState(NamedTuple):
    """The detectors' state, updated in place (see detector_step)."""

    ticks: Array
    streak: Array
    stat_ring: Array
    thr_ring: Array
    filled: Array
    kk: Array  # one value: the ticks run
    pending: Array
    decide: Array
    settled: Array  # one value: the last tick whose test is final
    voided: Array  # per agent: tests decided at the deadline without their data
    zf: Array  # the drift filter's state (n, p)
    #: ticks since the agent was last in defense mode (0: in it; huge: never)
    since: Array


@jit
def detector_step(u_obs, yhat, xhat, innovation, params, state, out):
    """One tick of the passivity test for every agent (see the module docstring).

    params: DetectorParams; state: DetectorState, updated in place
    (``pending[i % (delay + 1), k]``: the violation of tick i, decided in tick order from
    ``decide[k]`` on, up to tick ``settled[0]`` (the caller knows no measurement can change
    their tests) and at the latest ``delay`` ticks after their own, then void unless
    settled); out: a
    DetectorTerms, ``violation`` and ``flag`` of the ticks decided at this one (with delay 0:
    this tick's own). Every record is read by field name.
    """
    form, W, dt, confirm = params.form, params.W, params.dt, params.confirm
    A, B, H, P, nu, noise = params.A, params.B, params.H, params.P, params.nu, params.noise
    env, env_len, arm_ticks, res = params.env, params.env_len, params.arm_ticks, params.res
    delay = params.delay
    ticks, streak, stat_ring, thr_ring = state.ticks, state.streak, state.stat_ring, \
        state.thr_ring
    filled, kk, pending = state.filled, state.kk, state.pending
    decide, settled, voided = state.decide, state.settled, state.voided
    zf, since = state.zf, state.since
    S, dS, supply, stat, thr = out.S, out.dS, out.supply, out.statistic, out.threshold
    violation, flag, armed = out.violation, out.flag, out.armed
    n, m = xhat.shape
    p = yhat.shape[1]
    now = kk[0]
    slot = now % W
    kk[0] += 1
    xdot = np.empty(m)
    px = np.empty(m)
    for k in range(n):
        for i in range(m):
            v = 0.0
            for j in range(m):
                v += A[k, i, j] * xhat[k, j]
            for j in range(p):
                v += B[k, i, j] * u_obs[k, j] + H[k, i, j] * innovation[k, j]
            xdot[i] = v
        s, ds, xx = 0.0, 0.0, 0.0
        for i in range(m):
            v = 0.0
            for j in range(m):
                v += P[k, i, j] * xhat[k, j]
            px[i] = v
            s += xhat[k, i] * v
            ds += v * xdot[i]
            xx += xhat[k, i] * xhat[k, i]
        w, uu = 0.0, 0.0
        for j in range(p):
            w += u_obs[k, j] * yhat[k, j]
            uu += u_obs[k, j] * u_obs[k, j]
        w -= nu[k] * uu
        g = 0.0  # ||H^T P xhat||
        for j in range(p):
            v = 0.0
            for i in range(m):
                v += H[k, i, j] * px[i]
            g += v * v
        g = np.sqrt(g)
        t = ticks[k]
        back = since[k]
        r_bar = noise[k] + (env[k, t] if t < env_len[k] else 0.0) + \
            (params.level[k] * params.echo[k, back] if back < params.echo_len[k] else 0.0)
        th = g * r_bar + res[k] * (xx + uu) + 1e-9 * (abs(w) + abs(ds)) + 1e-300
        st = w - ds
        S[k], dS[k], supply[k] = 0.5 * s, ds, w
        full = True
        if form == 1:
            stat_ring[slot, k] = st * dt
            thr_ring[slot, k] = th * dt
            if filled[k] < W:
                filled[k] += 1
            full = filled[k] >= W
            st, th = 0.0, 0.0
            for q in range(W):
                st += stat_ring[q, k]
                th += thr_ring[q, k]
        stat[k], thr[k] = st, th
        # the drift test (hil.core.drift)
        lam = params.lam[k]
        zz = 0.0
        for j in range(p):
            zf[k, j] = lam * zf[k, j] + (1.0 - lam) * innovation[k, j]
            zz += zf[k, j] * zf[k, j]
        zz = np.sqrt(zz)
        z_bar = params.d_noise[k] + \
            (params.d_env[k, t] if t < params.d_env_len[k] else 0.0) + \
            (params.level[k] * params.d_tail[k, back] if back < params.d_tail_len[k] else 0.0)
        z_bar += 1e-9 * zz + 1e-300
        out.drift[k], out.drift_threshold[k] = zz, z_bar
        # the baselines (hil.core.baseline) on the same innovation and arming
        rr, qq = 0.0, 0.0
        for j in range(p):
            rr += innovation[k, j] * innovation[k, j]
            v = 0.0
            for i in range(p):
                v += params.chi_inv[k, j, i] * innovation[k, i]
            qq += innovation[k, j] * v
        rr = np.sqrt(rr)
        arm = t >= arm_ticks[k]
        armed[k] = arm
        bits = 0
        if arm and full and st < -th:
            bits |= 1
        if arm and zz > z_bar:
            bits |= 2
        if arm and rr > r_bar * (1.0 + 1e-9) + 1e-300:
            bits |= 4
        if arm and qq > params.chi_thr[k]:
            bits |= 8
        pending[now % (delay + 1), k] = bits
        last = max(now - delay, min(settled[0], now))
        v_any, f_any, tests = False, False, 0
        while decide[k] <= last:
            b = pending[decide[k] % (delay + 1), k]
            if delay > 0 and decide[k] > settled[0]:
                voided[k] += 1  # its data never came: no evidence either way
                b = 0
            v = (b & params.switch) != 0
            streak[k] = streak[k] + 1 if v else 0
            v_any = v_any or v
            tests |= b
            f_any = f_any or streak[k] >= confirm
            decide[k] += 1
        violation[k] = v_any
        flag[k] = f_any
        out.tests[k] = tests
        ticks[k] = t + 1


@dataclass(frozen=True)
class DetectorConstants:
    """One agent's detector constants (from hil.core.design.AgentDesign)."""

    A: Array
    B: Array
    H: Array
    P: Array
    nu: float
    noise: float
    envelope: Array
    arm_ticks: int
    residual: float
    #: the drift test (hil.core.drift): its pole, noise share, envelope and allowance tail
    lam: float = 0.0
    drift_noise: float = float("inf")
    drift_envelope: Array = field(default_factory=lambda: np.zeros(1))
    drift_tail: Array = field(default_factory=lambda: np.zeros(1))
    #: the passivity bound's allowance per unit of level (hil.core.drift.echo_tail)
    echo: Array = field(default_factory=lambda: np.zeros(1))
    #: the release level the allowances are for
    level: float = 0.0
    #: the chi-square baseline (hil.core.baseline): Sigma_r^-1 and its threshold (inf: off)
    chi_inv: Array | None = None
    chi_thr: float = float("inf")


#: ``DetectorState.since`` before any defense: no allowance
NEVER = 1 << 62


def _rows(arrays: Sequence[Array]) -> tuple[Array, Array]:
    """Ragged 1-d arrays as zero-padded rows, and their lengths."""
    lens = np.array([len(a) for a in arrays], dtype=np.int64)
    out = np.zeros((len(arrays), max(1, int(lens.max()))))
    for k, a in enumerate(arrays):
        out[k, : len(a)] = a
    return out, lens


class PassivityDetector:
    """N detectors sharing a form; per-agent constants from hil.core.design."""

    def __init__(self, agents: Sequence[DetectorConstants], dt: float, form: str,
                 window_ticks: int, confirm_ticks: int = 1, delay_ticks: int = 0,
                 switch: int = SWITCHING) -> None:
        if form not in FORMS:
            raise ValueError(f"unknown detector form {form!r}; use one of {FORMS}")
        n = len(agents)
        self.n = n
        self.form = form
        M = max(a.A.shape[0] for a in agents)
        p = agents[0].B.shape[1]
        W = max(1, int(window_ticks)) if form == "windowed" else 1
        f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
        env, env_len = _rows([a.envelope for a in agents])
        d_env, d_env_len = _rows([a.drift_envelope for a in agents])
        d_tail, d_tail_len = _rows([a.drift_tail for a in agents])
        echo, echo_len = _rows([a.echo for a in agents])
        self.params = DetectorParams(
            FORMS.index(form), W, float(dt), max(1, int(confirm_ticks)),
            pad_stack([a.A for a in agents], M, M), pad_stack([a.B for a in agents], M, p),
            pad_stack([a.H for a in agents], M, p), pad_stack([a.P for a in agents], M, M),
            f([a.nu for a in agents]), f([a.noise for a in agents]), env, env_len,
            np.array([a.arm_ticks for a in agents], dtype=np.int64),
            f([max(0.0, a.residual) for a in agents]), max(0, int(delay_ticks)),
            f([a.lam for a in agents]), f([a.drift_noise for a in agents]), d_env, d_env_len,
            d_tail, d_tail_len, echo, echo_len, f([a.level for a in agents]),
            f(np.stack([np.zeros((p, p)) if a.chi_inv is None else a.chi_inv
                        for a in agents])), f([a.chi_thr for a in agents]), int(switch))
        self.state = DetectorState(
                      np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64),
                      np.zeros((W, n)), np.zeros((W, n)), np.zeros(n, dtype=np.int64),
                      np.zeros(1, dtype=np.int64),
                      np.zeros((max(0, int(delay_ticks)) + 1, n), dtype=np.int64),
                      np.zeros(n, dtype=np.int64), np.full(1, -1, dtype=np.int64),
                      np.zeros(n, dtype=np.int64), np.zeros((n, p)),
                      np.full(n, NEVER, dtype=np.int64))

    def settle(self, back: int) -> None:
        """The tests of the ticks up to ``back`` ticks before this one (0: this one too) are
        final: no measurement still on its way can change them (the caller has every
        measurement up to that tick)."""
        self.state.settled[0] = int(self.state.kk[0]) - max(0, back)

    def withdraw(self, first_back: int, last_back: int) -> None:
        """Void the tests of the ticks ``first_back..last_back`` ticks before this one (1:
        the previous tick) that are not decided yet: their data is lost for good (a hole in
        the gateway's sequence), so they are no evidence either way (counted in
        ``voided``)."""
        delay, now = int(self.params.delay), int(self.state.kk[0])
        pending, decide, voided = self.state.pending, self.state.decide, self.state.voided
        for back in range(max(1, first_back), min(last_back, delay, now) + 1):
            i = now - back
            for k in range(self.n):
                if i >= decide[k] and pending[i % (delay + 1), k]:
                    pending[i % (delay + 1), k] = 0
                    voided[k] += 1

    @property
    def ticks(self) -> Array:
        """Ticks each detector has run (since its controller's first measurement)."""
        return self.state.ticks

    def new_out(self) -> DetectorTerms:
        n = self.n
        b = lambda: np.empty(n, dtype=np.bool_)  # noqa: E731
        return DetectorTerms(np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                             b(), b(), b(), np.empty(n), np.empty(n),
                             np.empty(n, dtype=np.int64))

    def step(self, u_obs: Array, yhat: Array, xhat: Array, innovation: Array) -> DetectorTerms:
        """Evaluate the passivity inequality for one tick."""
        out = self.new_out()
        c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        detector_step(c(u_obs), c(yhat), c(xhat), c(innovation), self.params, self.state, out)
        return out
