"""Evidence that accumulates: the drift test beside the instantaneous passivity test.

The passivity test (hil.core.detector) flags only where ||r_k|| exceeds the innovation bound
r_bar_k (Cauchy-Schwarz on its x^T P H r term) and the innovation is aligned against the
state. A slowly growing attack has no transient: the fast observer absorbs it, and its
innovation stays under r_bar, a bound made for the worst event error at every frequency. At
low frequency the bound is loose: the innovation's DC gain of a constant event error is
T_e(1) = (I + C (I - Ad)^-1 Hd)^-1, and that of a constant injection T_e(1) G0 (G0 the
plant's DC gain): an injection of size a looks like a sensor offset of G0 a, whatever H.

The drift test low-passes the innovation, z_k = lam z_{k-1} + (1 - lam) r_k (Phi), and
flags ||z_k|| > z_bar_k with, exactly as r_bar of the passivity test and on the same
assumptions (|e| <= e_max at every tick, the initial error at most R0):

    z_bar_k = e_max sum_j ||(Phi * T_e)_j|| + R0 sum_{j<=k} (1-lam) lam^(k-j) ||C F^j||
              + level tail_k + rounding,

T_e the event error's innovation response (I, then -C F^(j-1) Hd), and ``level tail_k``
the allowance for a compensation error of at most the release level in defense mode
(tail_0 = sum_j ||(Phi * T_a)_j||, T_a = C F^(j-1) Bd) and its decay after a return to
normal (tail_s, the sum from s on). No attack-free run can cross it.

lam is derived, not chosen: of a ladder of time constants from 2 ticks to 1 s, the one that
flags soonest a ramp of slope ``min_attack`` per second starting at the arming tick (its
filtered innovation, in the weakest input direction, above twice the noise share plus the
initial error's share: the worst event error can cancel one noise share). ``hil check``
prints it and the ramp's predicted delay.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray

#: the ladder of filter time constants (seconds): 2 ticks .. TAU_MAX, RUNGS rungs
TAU_MAX = 1.0
RUNGS = 12
#: how long (seconds) a candidate is given to see the ramp
HORIZON_S = 4.0


@dataclass(frozen=True)
class DriftDesign:
    """The drift test's constants of one agent."""

    lam: float
    tau: float
    #: e_max sum ||(Phi * T_e)_j||: the attack-free bound's noise share
    noise: float
    #: R0 times the filtered initial-error envelope, per tick from the first
    envelope: Array
    #: the compensation allowance per unit of level, per tick since defense (0: in defense)
    tail: Array
    #: the predicted delay (seconds) of a ramp of slope min_attack per second from arming
    ramp_delay: float
    #: the noise share over the passivity test's (how much tighter at low frequency)
    ratio: float


def _filter(lam: float, seq: Array) -> Array:
    import scipy.signal as ssig  # imported here: 0.5 s that cached designs skip

    return ssig.lfilter([1.0 - lam], [1.0, -lam], seq, axis=0)


def _norms(stack: Array) -> Array:
    """Frobenius norms of a stack (K, r, c): an upper bound of the spectral norms."""
    return np.sqrt(np.sum(stack * stack, axis=(1, 2)))


def _tail(norms: Array) -> Array:
    """sum_{j>=s} norms[j], per s."""
    return np.cumsum(norms[::-1])[::-1]


def _cut(arr: Array, floor: float) -> Array:
    """``arr`` up to the last entry above ``floor`` (then zero is its value)."""
    above = np.flatnonzero(arr > floor)
    return arr[: int(above[-1]) + 2] if above.size else arr[:1]


def design_drift(powers: Array, Hd: Array, Bd: Array, dt: float, e_max: float, r0: float,
                 min_attack: float, arm_ticks: int, passivity_noise: float) -> DriftDesign:
    """The drift test of the module docstring; ``powers`` = C F^k, k = 0.. (K, p, m), until
    negligible (hil.core.loop)."""
    p = Bd.shape[1]
    taus = np.geomspace(2.0 * dt, max(TAU_MAX, 4.0 * dt), RUNGS)
    horizon = max(int(HORIZON_S / dt), 1)
    best: tuple[float, float, Array, Array, float] | None = None
    for tau in taus:
        lam = float(np.exp(-dt / tau))
        length = len(powers) + int(40.0 * tau / dt) + horizon + arm_ticks
        he = np.zeros((length, p, p))
        ha = np.zeros((length, p, p))
        he[0] = np.eye(p)
        k = min(len(powers), length - 1)
        he[1: k + 1] = -(powers[:k] @ Hd)
        ha[1: k + 1] = powers[:k] @ Bd
        cf = np.zeros(length)
        cf[: len(powers)] = np.linalg.norm(powers.reshape(len(powers), -1), axis=1)
        noise = e_max * float(_norms(_filter(lam, he)).sum())
        env = r0 * _filter(lam, cf)
        # a ramp of slope min_attack from the arming tick: the double sum of T_a, filtered
        ramp = min_attack * dt * np.cumsum(np.cumsum(ha[:horizon], axis=0), axis=0)
        resp = _filter(lam, ramp)
        weakest = np.abs(resp[:, 0, 0]) if p == 1 else \
            np.linalg.svd(resp, compute_uv=False).min(axis=1)
        need = 2.0 * noise + env[arm_ticks: arm_ticks + horizon]
        seen = np.flatnonzero(weakest > need[: len(weakest)])
        delay = float(seen[0] * dt) if seen.size else float("inf")
        if best is None or delay < best[1]:
            tail = _tail(_norms(_filter(lam, ha)))
            best = (float(tau), delay, env, tail, noise)
    assert best is not None
    tau, delay, env, tail, noise = best
    return DriftDesign(
        lam=float(np.exp(-dt / tau)), tau=tau, noise=noise,
        envelope=_cut(env, 1e-6 * max(noise, 1e-300)),
        tail=_cut(tail, 1e-9 * max(tail[0], 1e-300)), ramp_delay=delay,
        ratio=noise / passivity_noise if passivity_noise > 0 else float("nan"))


def echo_tail(powers: Array, Bd: Array) -> Array:
    """sum_{j>=s} ||C F^j Bd|| per s (the passivity test's allowance per unit of level: the
    innovation a compensation error leaves, in defense mode and after it)."""
    t = _tail(_norms(powers @ Bd))
    return _cut(np.concatenate([t, [0.0]]), 1e-9 * max(t[0], 1e-300))
