"""The defense mode's attack estimator, apart from the detector's observer (extension).

The paper's estimator (attack_estimate, hil.core.estimator) integrates the *detector's*
innovation, so one gain H serves two masters: the detector wants a fast observer, the
estimator a stable loop through the plant's tick of command delay, and for many agents no H
serves both (``hil check`` found none for strictly passive agents on a ring, at 1 kHz).
This module gives defense mode its own estimator of u^a: an extended-state observer (ESO)
that runs beside the detector's observer, on the same authenticated ybar, with its own state
and its own gain. Not in the paper; labelled so wherever it is printed.

Model (the exact sampled plant of hil.core.loop, its injection held as a state):

    z = [x; d],  z_{k+1} = Aa z_k + Ba c_k + L (ybar_k - Ca z_k),
    Aa = [[Ad, Bd], [0, I]],  Ba = [Bd; 0],  Ca = [C, 0],

with c_k the command the plant applies over tick k (the one the controller sent at tick
k - 1: it knows it), so d_k estimates the injection on that command. Its error
[x - x~; u^a - d] obeys E = Aa - L Ca whatever the controller does: it does not depend on
the compensation, the consensus or the mode. In defense mode the command of tick k is
u^n_k - d_{k+1} (the estimate after this tick's update, of the injection on this very
command), so the plant receives u^n + (u^a - d): the ESO's error. The defense loop is then
block triangular: radius max(rho(consensus), rho(F), rho(E)) (hil.core.loop), each printed
by ``hil check``.

The ESO runs in both modes (its estimate is what says an attack is still there: the
switching law returns to normal once it is below the release level). A constant injection is
estimable iff (Aa, Ca) has no unobservable mode at z = 1, i.e. rank [[Ad - I, Bd], [C, 0]]
= m + p: a transmission zero at s = 0 (velocity outputs) fails it, and the check prints that
rank as its proof.

Gain: the steady-state Kalman gain of the augmented model with the injection a random walk,
L = Aa P Ca' (Ca P Ca' + I)^-1, P from the discrete Riccati equation with process noise
q I on d only and unit measurement noise (the plant's own modes stay where they are: only
the injection is learnt). Unlike placing all m + p eigenvalues at one speed (an earlier
design: its error gain for sines peaked at 2-4x above a third of its bandwidth, so the
compensation amplified attacks there), this keeps the error gain's peak near 1. q is the
largest of a geometric ladder (then refined by bisection) whose estimate noise bound
n_d = e_max sum_k ||[0 I] E^k L|| is at most a quarter of the resolution ``min_attack``:
the release level, 2 n_d, is then at most half of it, so a compensated attack of the
resolution size is never taken for noise. The larger q, the faster and the noisier the
estimate, so the rule binds from above. ``hil check`` prints the bandwidth (the lowest
frequency at which the error gain for sines reaches 1/sqrt(2)), the peak of that gain,
and what the noise costs the detector in defense mode (the allowance of
hil.core.detector, level sum_k ||C F^k Bd||) beside the detector's own bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from hil.core.jit import jit
from hil.core.loop import MAX_TICKS, estimate_noise_gain, radius

Array = np.ndarray

#: the estimate's noise bound at most this fraction of the resolution min_attack
NOISE_SHARE = 0.25
#: the ladder of process noise intensities q of the injection's random walk
Q_LADDER = np.geomspace(1e-8, 1e12, 41)


@dataclass(frozen=True)
class EsoDesign:
    """The ESO of one agent, or why it has none (``reason``)."""

    available: bool
    reason: str = ""
    #: the bandwidth (rad/s: the error gain for sines reaches 1/sqrt 2) and the error loop's
    #: radius rho(E)
    omega: float = 0.0
    radius: float = float("nan")
    L: Array | None = None
    #: sum_k ||[0 I] E^k L||: the estimate's l1 gain of the event error e
    noise_gain: float = float("inf")
    #: e_max times noise_gain: the estimate's bound without an attack
    noise: float = float("inf")
    #: the switching law's release level, 2 noise
    level: float = 0.0
    #: what bound q ("resolution": the noise rule; "ladder": its top)
    bound_by: str = ""
    rank: int = 0
    #: the Riccati design's q, and the error gain's peak over frequency
    q: float = 0.0
    peak: float = float("nan")


def augmented(Ad: Array, Bd: Array, C: Array) -> tuple[Array, Array, Array]:
    """(Aa, Ba, Ca) of the module docstring."""
    m, p = Bd.shape
    Aa = np.block([[Ad, Bd], [np.zeros((p, m)), np.eye(p)]])
    Ba = np.vstack([Bd, np.zeros((p, p))])
    Ca = np.hstack([C, np.zeros((p, p))])
    return Aa, Ba, Ca


def constant_rank(Ad: Array, Bd: Array, C: Array, tol: float = 1e-9) -> int:
    """rank [[Ad - I, Bd], [C, 0]]: m + p iff a constant injection is observable."""
    m, p = Bd.shape
    R = np.block([[Ad - np.eye(m), Bd], [C, np.zeros((p, p))]])
    scale = max(1.0, float(np.linalg.norm(R, 2)))
    return int(np.linalg.matrix_rank(R, tol=tol * scale))


def kalman_gain(Ad: Array, Bd: Array, C: Array, q: float) -> Array:
    """L of the module docstring: the injection a random walk of intensity q."""
    m, p = Bd.shape
    Aa, _, Ca = augmented(Ad, Bd, C)
    Q = np.zeros((m + p, m + p))
    Q[m:, m:] = q * np.eye(p)
    P = sla.solve_discrete_are(Aa.T, Ca.T, Q, np.eye(p))
    return Aa @ P @ Ca.T @ np.linalg.inv(Ca @ P @ Ca.T + np.eye(p))


def error_gain(Ad: Array, Bd: Array, C: Array, L: Array, w: Array, dt: float) -> Array:
    """sigma_max of the transfer from u^a to the estimate's error u^a - d at each w (rad/s):
    below 1 the compensation removes part of a sine attack, above 1 it adds to it."""
    m, p = Bd.shape
    Aa, _, Ca = augmented(Ad, Bd, C)
    E = Aa - L @ Ca
    N = np.vstack([np.zeros((m, p)), np.eye(p)])
    out = np.empty(len(w))
    for k, wk in enumerate(w):
        z = np.exp(1j * wk * dt)
        G = np.linalg.solve(z * np.eye(m + p) - E, N)[m:] * (z - 1)
        out[k] = np.linalg.svd(G, compute_uv=False).max()
    return out


def noise_gain(Ad: Array, Bd: Array, C: Array, L: Array, limit: float = np.inf) -> float:
    """sum_k ||[0 I] E^k L|| (the estimate's l1 gain of e), cut once past ``limit``."""
    m = Ad.shape[0]
    Aa, _, Ca = augmented(Ad, Bd, C)
    E = np.ascontiguousarray(Aa - L @ Ca)
    return float(estimate_noise_gain(E, np.ascontiguousarray(-L), m, MAX_TICKS, limit))


def design_eso(Ad: Array, Bd: Array, C: Array, dt: float, e_max: float,
               min_attack: float) -> EsoDesign:
    """The ESO of the module docstring (e_max: the event trigger's error bound)."""
    m, p = Bd.shape
    rank = constant_rank(Ad, Bd, C)
    if rank < m + p:
        return EsoDesign(False, f"rank [[Ad - I, Bd], [C, 0]] = {rank} < m + p = {m + p}: "
                         "a transmission zero at s = 0, so a constant injection with its "
                         "steady state leaves y unchanged and no observer can estimate it",
                         rank=rank)
    cap = NOISE_SHARE * min_attack

    def trial(q: float) -> tuple[Array, float, float] | None:
        try:
            L = kalman_gain(Ad, Bd, C, q)
        except (ValueError, np.linalg.LinAlgError):
            return None
        Aa, _, Ca = augmented(Ad, Bd, C)
        rho = radius(Aa - L @ Ca)
        if not rho < 1.0:
            return None
        return L, rho, noise_gain(Ad, Bd, C, L, limit=4.0 * cap / max(e_max, 1e-300))

    best: tuple[float, Array, float, float] | None = None
    nxt = None
    for q in Q_LADDER:
        t = trial(float(q))
        if t is None:
            continue
        if t[2] * e_max > cap:
            nxt = float(q)
            break
        best = (float(q), *t)
    if best is None:
        return EsoDesign(False, f"even the slowest ESO of the ladder (q = {Q_LADDER[0]:g}) has "
                         f"an estimate noise above {cap:.3g} (a quarter of min_attack)",
                         rank=rank)
    bound = "ladder"
    if nxt is not None:  # bisect between the last admissible rung and the next
        lo, hi = best[0], nxt
        for _ in range(12):
            mid = float(np.sqrt(lo * hi))
            t = trial(mid)
            if t is not None and t[2] * e_max <= cap:
                lo, best = mid, (mid, *t)
            else:
                hi = mid
        bound = "resolution"
    q, L, rho, g = best
    w = np.geomspace(0.01, np.pi / dt, 400)
    gain = error_gain(Ad, Bd, C, L, w, dt)
    above = np.flatnonzero(gain >= 1.0 / np.sqrt(2.0))
    omega = float(w[above[0]]) if above.size else float(w[-1])
    noise = g * e_max
    return EsoDesign(True, "", omega, rho, L, g, noise, 2.0 * noise, bound, rank, q,
                     float(gain.max()))


@jit
def eso_step(Aa, Ba, La, Ca, z, c_in, ybar):
    """z <- Aa z + Ba c_in + La (ybar - Ca z) for every agent, in place (padded: the agents
    without an ESO have zero matrices and keep z = 0)."""
    n, q = z.shape
    p = ybar.shape[1]
    r = np.empty(p)
    nz = np.empty(q)
    for k in range(n):
        for i in range(p):
            s = ybar[k, i]
            for j in range(q):
                s -= Ca[k, i, j] * z[k, j]
            r[i] = s
        for i in range(q):
            s = 0.0
            for j in range(q):
                s += Aa[k, i, j] * z[k, j]
            for j in range(p):
                s += Ba[k, i, j] * c_in[k, j] + La[k, i, j] * r[j]
            nz[i] = s
        for i in range(q):
            z[k, i] = nz[i]


def padded(parts: list[tuple[Array, Array, Array, Array] | None], M: int,
           p: int) -> tuple[Array, Array, Array, Array]:
    """(Aa, Ba, La, Ca) of N agents for eso_step, each (Ad, Bd, C, L) or None (no ESO:
    zeros), padded so that every agent's estimate d sits at z[:, M:M + p]."""
    n, q = len(parts), M + p
    Aa, Ba, La, Ca = (np.zeros((n, q, q)), np.zeros((n, q, p)), np.zeros((n, q, p)),
                      np.zeros((n, p, q)))
    for k, part in enumerate(parts):
        if part is None:
            continue
        Ad, Bd, C, L = part
        m = Ad.shape[0]
        idx = np.r_[np.arange(m), M + np.arange(p)]
        a, b, c = augmented(Ad, Bd, C)
        Aa[k][np.ix_(idx, idx)] = a
        Ba[k][idx] = b
        La[k][idx] = L
        Ca[k][:, idx] = c
    return Aa, Ba, La, Ca
