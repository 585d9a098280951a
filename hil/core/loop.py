"""The exact discrete model of one agent's sampled loop: what the simulator and the nodes run.

Every check and every design of the core is made against this model, never against the
continuous idealisation (docs/design.md, note 8). At the tick dt, for agent i:

* plant (model_complete), u^c held over the tick (exact ZOH), the command of the previous
  tick (the controller runs after the plant's tick; its command reaches the plant for the
  next one, in the networked loop and in the simulator alike):
  x_{k+1} = Ad x_k + Bd (u_{k-1} + u^a_{k-1}),  Ad = e^{A dt}, Bd = Gd B,
  Gd = int_0^dt e^{As} ds;
* gateway (event_cond): ybar_k = y_k = C x_k at an event, else ybar_{k-1}; e_k = ybar_k - y_k;
* observer (observer) with the innovation r_k = ybar_k - C xhat_k held over the tick (the
  controller computes it once per tick, as any digital observer does; with it the error
  dynamics are exact and independent of the plant's state), driven by the input the plant
  applies: xhat_{k+1} = Ad xhat_k + Bd (u_{k-1} + uahat_{k-2}) + Hd r_k,  Hd = Gd H;
* estimator (attack_estimate), causal reading, one step per tick (t_d = dt):
  u_k = u^n_k - uahat_{k-1} in defense mode, then uahat_k = uahat_{k-1} + G r_k, G = B^+ H.

With xi = x - xhat, the plant's effective injection v_k = u^a_{k-1} and the compensation
errors a_k = v_k - uahat_{k-1}, b_k = v_k - uahat_{k-2} (b: what the plant receives beyond
u^n over tick k), subtracting gives the estimation-error loop exactly:

    [xi_{k+1}]   [ F     0  Bd ] [xi_k]   [-Hd]         [0]
    [a_{k+1} ] = [ -G C  I  0  ] [a_k ] + [-G ] e_k  +  [I] (v_{k+1} - v_k),
    [b_{k+1} ]   [ 0     I  0  ] [b_k ]   [ 0 ]         [I]

F = Ad - Hd C; in normal mode (no estimator) xi_{k+1} = F xi_k + Bd v_k - Hd e_k. The
agent's own consensus feedback u^n_i = -K L_ii C xhat_i + (neighbours) makes, in the
coordinates (x, u_{k-1}, xi, a, b), a block-triangular defense loop whose radius is
max(rho([[Ad, Bd], [-K L_ii C, 0]]), rho(M)). So the loop is stable iff rho(M) < 1 and the
sampled consensus loop is; the event error e is a bounded input (|e| < e_max).

A transmission zero at s = 0 (velocity outputs) puts an eigenvalue of M exactly at 1 for
every H: a constant attack with its steady state is invisible at the output (note 9). It is
reported apart (``invisible``) and the other modes decide stability.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from hil.core.jit import jit
from hil.core.model import AgentModel, zero_at_origin, zoh_gramian

Array = np.ndarray

#: Eigenvalues of M this close to 1 are the invisible constant mode of a zero at s = 0.
UNIT_TOL = 1e-7
#: Horizon cap of the summed responses (ticks); they are cut once below 1e-14 of their peak.
MAX_TICKS = 400_000


@jit
def response_sums(F, Hd, Bd, C, M, k_window, k_max, r0=0.0, min_attack=0.0):
    """The summed responses of one agent's loop in one pass, until negligible or ``k_max``
    ticks (norms are Frobenius, an upper bound of the spectral norm; no allocation inside the
    loop: the search calls it for every candidate gain):

    l1 = sum_k ||C F^k Hd|| (innovation gain of the event error), peak = max_k
    ||sum_{j<=k} C F^j Bd|| (the largest innovation a unit step leaves), window = within
    ``k_window`` ticks, the largest smallest-entry magnitude of that sum (p = 1: the step's
    footprint). With ``r0`` and ``min_attack``, also the detector's arming tick: the first k
    with r0 sup_{j>=k} ||C F^j|| <= min_attack * window / 2 (the noise bound of
    hil.core.design). ``M`` is unused (kept for a uniform call)."""
    m = F.shape[0]
    p = Bd.shape[1]
    CF = C.copy()
    nxt = np.empty_like(CF)
    acc = np.zeros((p, p))
    l1 = 0.0
    peak = 0.0
    window = 0.0
    top = 0.0
    early = np.zeros(k_window + 1)
    last = -1  # last tick (after the window) whose initial-error share exceeds the noise
    for k in range(k_max):
        v = 0.0
        c = 0.0
        a = 0.0
        smallest = np.inf
        for i in range(p):
            for j in range(p):
                h = 0.0
                b = 0.0
                for r in range(m):
                    h += CF[i, r] * Hd[r, j]
                    b += CF[i, r] * Bd[r, j]
                v += h * h
                acc[i, j] += b
                a += acc[i, j] * acc[i, j]
                if abs(acc[i, j]) < smallest:
                    smallest = abs(acc[i, j])
            for r in range(m):
                c += CF[i, r] * CF[i, r]
        l1 += np.sqrt(v)
        a = np.sqrt(a)
        if a > peak:
            peak = a
        if k < k_window and smallest > window:
            window = smallest
        c = np.sqrt(c)
        if c > top:
            top = c
        if k <= k_window:
            early[k] = c
        elif r0 * c > min_attack * window / 2.0:
            last = k
        if k > k_window and c < 1e-13 * top:
            break
        for i in range(p):
            for j in range(m):
                w = 0.0
                for r in range(m):
                    w += CF[i, r] * F[r, j]
                nxt[i, j] = w
        for i in range(p):
            for j in range(m):
                CF[i, j] = nxt[i, j]
    noise = min_attack * window / 2.0
    if last < 0:
        for k in range(k_window + 1):
            if r0 * early[k] > noise:
                last = k
    return l1, peak, window, last + 1


@jit
def estimate_noise_gain(M, Bin, m, k_max, limit):
    """sum_k ||[0 I] M^k Bin|| (Frobenius), until negligible, k_max ticks, or the sum passes
    ``limit`` (the search needs to know only by how much a bound is exceeded, up to a
    point). No allocation inside the loop: the search calls it for every candidate gain."""
    n, q = Bin.shape
    Z = Bin.copy()
    W = np.empty_like(Z)
    total = 0.0
    top = 0.0
    for k in range(k_max):
        low = 0.0
        z = 0.0
        for i in range(n):
            for j in range(q):
                v = Z[i, j] * Z[i, j]
                z += v
                if i >= m:
                    low += v
        total += np.sqrt(low)
        z = np.sqrt(z)
        if z > top:
            top = z
        if (k > 10 and z < 1e-12 * top) or total > limit:
            break
        for i in range(n):
            for j in range(q):
                v = 0.0
                for r in range(n):
                    v += M[i, r] * Z[r, j]
                W[i, j] = v
        for i in range(n):
            for j in range(q):
                Z[i, j] = W[i, j]
    return total


def radius(M: Array) -> float:
    """Spectral radius."""
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


@dataclass(frozen=True)
class SampledLoop:
    """The matrices of one agent's loop at tick ``dt`` (see the module docstring)."""

    dt: float
    Ad: Array
    Bd: Array
    Gd: Array
    C: Array
    H: Array
    Hd: Array
    F: Array
    G: Array
    M: Array
    #: the agent has a transmission zero at s = 0 (an eigenvalue of M at 1 for any H)
    invisible: bool

    @classmethod
    def of(cls, model: AgentModel, H: Array, G: Array, dt: float) -> SampledLoop:
        Ad, Gd = zoh_gramian(model.A, dt)
        return cls._build(dt, Ad, Gd @ model.B, Gd, model.C, H, G, zero_at_origin(model))

    def with_gains(self, H: Array, G: Array) -> SampledLoop:
        """The same agent and tick with other gains (what the gain search evaluates)."""
        return self._build(self.dt, self.Ad, self.Bd, self.Gd, self.C, H, G, self.invisible)

    @classmethod
    def _build(cls, dt: float, Ad: Array, Bd: Array, Gd: Array, C: Array, H: Array, G: Array,
               invisible: bool) -> SampledLoop:
        Hd = Gd @ H
        F = Ad - Hd @ C
        p = Bd.shape[1]
        m = F.shape[0]
        M = np.zeros((m + 2 * p, m + 2 * p))
        M[:m, :m], M[:m, m + p:] = F, Bd
        M[m:m + p, :m], M[m:m + p, m:m + p] = -G @ C, np.eye(p)
        M[m + p:, m:m + p] = np.eye(p)
        return cls(dt, Ad, Bd, Gd, C, H, Hd, F, G, M, invisible)

    @property
    def noise_input(self) -> Array:
        """How the event error e enters the estimation loop: [-Hd; -G; 0]."""
        return np.vstack([-self.Hd, -self.G, np.zeros((self.p, self.p))])

    @property
    def attack_input(self) -> Array:
        """How a change of the injection enters it: [0; I; I]."""
        p = self.p
        return np.vstack([np.zeros((self.m, p)), np.eye(p), np.eye(p)])

    @property
    def m(self) -> int:
        return self.Ad.shape[0]

    @property
    def p(self) -> int:
        return self.Bd.shape[1]

    # ----- radii ---------------------------------------------------------------------

    def observer_radius(self) -> float:
        """rho(F): the normal-mode observer error loop."""
        return self._observer_radius

    @cached_property
    def _observer_radius(self) -> float:
        return radius(self.F)

    def estimation_radius(self) -> float:
        """rho(M) over the modes that the output sees (the unit mode of a zero at s = 0
        excluded; see ``invisible``)."""
        return self._estimation_radius

    @cached_property
    def _estimation_radius(self) -> float:
        eig = np.linalg.eigvals(self.M)
        if self.invisible:
            eig = eig[np.abs(eig - 1.0) > UNIT_TOL]
        return float(np.abs(eig).max()) if eig.size else 0.0

    def consensus_radius(self, k_lii: float) -> float:
        """The agent's own consensus feedback on exact outputs, with the tick of delay:
        rho([[Ad, Bd], [-K L_ii C, 0]])."""
        m, p = self.m, self.p
        Z = np.zeros((m + p, m + p))
        Z[:m, :m], Z[:m, m:], Z[m:, :m] = self.Ad, self.Bd, -k_lii * self.C
        return radius(Z)

    def defense_radius(self, k_lii: float) -> float:
        """Radius of the whole defense loop of the agent (block triangular, see above)."""
        return max(self.consensus_radius(k_lii), self.estimation_radius())

    # ----- responses -----------------------------------------------------------------

    def estimate_ise(self) -> float:
        """Integrated squared estimate error after a unit step attack (seconds):
        dt sum_k ||eps_k||^2 from eps_{-1} = unit, averaged over the p input directions.
        Infinite when the loop is unstable or the attack's constant part is invisible."""
        if self.invisible or self.estimation_radius() >= 1.0 - 1e-12:
            return float("inf")
        m, p = self.m, self.p
        E = np.hstack([np.zeros((p, m + p)), np.eye(p)])  # b: the error the plant receives
        try:
            W = sla.solve_discrete_lyapunov(self.M.T, E.T @ E)
        except (np.linalg.LinAlgError, ValueError):
            return float("inf")
        Z0 = self.attack_input  # a unit step of the injection, nothing estimated yet
        value = self.dt * float(np.trace(Z0.T @ W @ Z0)) / p
        return value if np.isfinite(value) and value >= 0 else float("inf")

    def slowest_time_constant(self) -> float:
        """dt / (1 - rho) of the estimation loop (seconds; the invisible mode excluded)."""
        r = self.estimation_radius()
        return float("inf") if r >= 1.0 else self.dt / (1.0 - r)

    def error_gain(self, w: Array) -> Array:
        """sigma_max of the compensation error's response to a sine attack at w (rad/s):
        S(z) = [0 0 I] (z I - M)^-1 [0; I; I] (z - 1), z = exp(j w dt); below 1 the defense's
        estimate removes part of the attack, above 1 it adds to it."""
        m, p = self.m, self.p
        N = self.attack_input
        out = np.empty(len(w))
        eye = np.eye(m + 2 * p)
        for k, wk in enumerate(np.asarray(w, dtype=float)):
            z = np.exp(1j * wk * self.dt)
            S = np.linalg.solve(z * eye - self.M, N)[m + p:] * (z - 1)
            out[k] = np.linalg.svd(S, compute_uv=False).max()
        return out

    def noise_gain(self, limit: float = np.inf) -> float:
        """The estimate's l1 gain of the event error e: sum_k ||[0 I] M^k [-Hd; -G]||
        (infinite when M is not stable; the sum stops once past ``limit``)."""
        if self.estimation_radius() >= 1.0 or self.invisible:
            return float("inf") if not self.invisible else self._noise_gain_visible(limit)
        return float(estimate_noise_gain(np.ascontiguousarray(self.M),
                                         np.ascontiguousarray(self.noise_input), self.m,
                                         MAX_TICKS, limit))

    def _noise_gain_visible(self, limit: float) -> float:
        """For a zero at s = 0: the same sum with the invisible unit mode projected out."""
        w, V = np.linalg.eig(self.M)
        keep = np.abs(w - 1.0) > UNIT_TOL
        Vi = np.linalg.inv(V)
        Bin = self.noise_input
        Mk = (V[:, keep] * w[keep]) @ Vi[keep]  # M restricted to the visible modes
        Bk = V[:, keep] @ (Vi[keep] @ Bin)
        return float(estimate_noise_gain(np.ascontiguousarray(Mk.real),
                                         np.ascontiguousarray(Bk.real), self.m, MAX_TICKS,
                                         limit))

    def noise_ratio(self, cap: float = np.inf) -> float:
        """The estimate's event-noise bound over the release level of the switching law:
        noise_gain * 2 * peak / (1 + l1) (hil.core.design). Above 1 the estimate, without any
        attack, may stay above the level at which the agent returns to normal. The sum stops
        once the ratio passes ``cap`` (then the value returned is just above it)."""
        if self.observer_radius() >= 1.0:
            return float("inf")
        c = np.ascontiguousarray
        l1, peak, _, _ = response_sums(c(self.F), c(self.Hd), c(self.Bd), c(self.C),
                                       c(self.M), 1, MAX_TICKS)
        scale = 2.0 * peak / (1.0 + l1)
        if scale <= 0:
            return 0.0
        return self.noise_gain(cap / scale) * scale

    def arm_ticks(self, r0: float, min_attack: float, within_s: float) -> int:
        """The detector's arming tick (hil.core.design) with the resolution-derived noise."""
        if self.observer_radius() >= 1.0:
            return MAX_TICKS
        c = np.ascontiguousarray
        kd = max(1, round(within_s / self.dt))
        return int(response_sums(c(self.F), c(self.Hd), c(self.Bd), c(self.C), c(self.M), kd,
                                 MAX_TICKS, r0, min_attack)[3])

    def bandwidth(self) -> float:
        """The largest w (rad/s) below which every sine attack is partly removed by the
        defense (error gain < 1); 0 when even slow attacks are not (zero at s = 0)."""
        w = np.geomspace(1e-3, np.pi / self.dt, 600)
        bad = np.flatnonzero(self.error_gain(w) >= 1.0)
        if not bad.size:
            return float(w[-1])
        return 0.0 if bad[0] == 0 else float(w[bad[0] - 1])

    @cached_property
    def _power_stack(self) -> Array:
        """C F^k for k = 0.. until negligible (or MAX_TICKS), stacked (n, p, m)."""
        out, CFk = [], self.C.copy()
        peak = 0.0
        for _ in range(MAX_TICKS):
            out.append(CFk)
            n = float(np.abs(CFk).max())
            peak = max(peak, n)
            if n < 1e-14 * max(peak, 1e-300):
                break
            CFk = CFk @ self.F
        return np.stack(out)

    def powers(self) -> Array:
        """C F^k for k = 0.. until negligible, stacked (K, p, m)."""
        return self._power_stack

    def responses(self) -> LoopResponses:
        """The summed responses the detector's bounds are made of (computed once)."""
        powers = self._power_stack
        cf = _norms(powers)
        l1 = float(_norms(powers @ self.Hd).sum())
        steps = np.cumsum(powers @ self.Bd, axis=0)
        s = np.linalg.svd(steps, compute_uv=False)
        return LoopResponses(cf, l1, s.max(axis=1), s.min(axis=1))


def _norms(stack: Array) -> Array:
    """Spectral norms of a stack of matrices (n, r, c)."""
    if min(stack.shape[1:]) == 1:
        return np.sqrt(np.sum(stack * stack, axis=(1, 2)))
    return np.linalg.svd(stack, compute_uv=False).max(axis=1)


@dataclass(frozen=True)
class LoopResponses:
    """Responses of the normal-mode observer error loop (F) of one agent.

    ``cf[k] = ||C F^k||`` (the innovation left by an initial error), ``l1 = sum_k ||C F^k Hd||``
    (the innovation gain of the event error e), ``step_norm[k]`` and ``step_min[k]`` the
    largest and smallest singular values of the innovation after k + 1 ticks of a unit step
    attack, sum_{j<=k} C F^j Bd (the attack's footprint in the innovation).
    """

    cf: Array
    l1: float
    step_norm: Array
    step_min: Array

    def transient_envelope(self, r0: float) -> Array:
        """r0 * sup_{j>=k} ||C F^j||: a non-increasing bound of the initial error's share."""
        env = np.maximum.accumulate(self.cf[::-1])[::-1]
        return r0 * env

    def footprint(self, ticks: int) -> float:
        """The smallest innovation a unit step attack leaves within ``ticks`` ticks
        (max over k < ticks of the weakest direction's singular value)."""
        ticks = max(1, min(ticks, len(self.step_min)))
        return float(self.step_min[:ticks].max())

    def step_peak(self) -> float:
        """The largest innovation a unit step leaves, ever (its norm's peak)."""
        return float(self.step_norm.max())


def simulate_agent(loop: SampledLoop, model: AgentModel, x0: Array, u_ext: Array, ua: Array,
                   events: Array, defense: Array, k_lii: float,
                   eso_gain: Array | None = None) -> dict[str, Array]:
    """The exact model of one agent's loop over T ticks, from its exogenous inputs.

    ``u_ext[k]`` is the neighbours' share of u^n_k (-K sum_{j != i} L_ij yhat_j), ``ua[k]``
    the injection the attacker adds to the command of tick k, ``events[k]`` whether the
    gateway fired at tick k and ``defense[k]`` whether the agent was in defense mode at
    tick k (the switching law's output). Written as the recursion of the module docstring,
    independently of the core's kernels, so that a test can hold it against the simulator's
    trajectory (to round-off). With ``eso_gain`` (L of hil.core.eso) the estimate is the
    ESO's, which runs in both modes on the command sent: z_{k+1} = Aa z_k + Ba u_{k-1} +
    L (ybar_k - Ca z_k), uahat_k = d_{k+1}, u_k = u^n_k - uahat_k in defense mode.
    """
    T = len(ua)
    m, p = model.m, model.p
    x = np.asarray(x0, dtype=float).copy()
    xhat = np.zeros(m)
    uahat = np.zeros(p)
    ybar = np.zeros(p)
    applied = np.zeros(p)  # the command the plant applies over this tick (fail-safe zero)
    u_obs_prev = np.zeros(p)
    out = {k: np.zeros((T, p)) for k in ("y", "yhat", "u", "uahat")}
    was_defense = False
    z = np.zeros(m + p)
    sent_prev = np.zeros(p)
    for k in range(T):
        y = model.C @ x
        if events[k]:
            ybar = y.copy()
        yhat = model.C @ xhat
        r = ybar - yhat
        un = -k_lii * yhat + u_ext[k]
        if eso_gain is not None:
            z = np.concatenate([loop.Ad @ z[:m] + loop.Bd @ (sent_prev + z[m:]), z[m:]]) + \
                eso_gain @ (ybar - model.C @ z[:m])
            uahat = z[m:].copy()
        elif not defense[k] or not was_defense:
            uahat = np.zeros(p)  # off in normal mode; started from zero at each alarm
        u = un - uahat if defense[k] else un
        sent_prev = u
        out["y"][k], out["yhat"][k], out["u"][k], out["uahat"][k] = y, yhat, u, uahat
        if defense[k] and eso_gain is None:
            uahat = uahat + loop.G @ r
        xhat = loop.Ad @ xhat + loop.Bd @ u_obs_prev + loop.Hd @ r
        u_obs_prev = un
        x = loop.Ad @ x + loop.Bd @ applied
        applied = u + ua[k]
        was_defense = bool(defense[k])
    return out
