"""The link impairment model (hil.net.impair) and the jam gate (hil.net.jam): pure, seeded.

Statistical bounds are 5 standard errors of the estimator, each derived in the test (a
fixed seed makes every check deterministic; 5 sigma is what a fresh seed would fail with
probability below 1e-6 per check).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.net.impair import Jitter, LinkModel, LinkSpec, link_rng
from hil.net.jam import JamError, JamGate, JamWindow, parse_state, state, window_of

N = 100_000
MS = 1_000_000


def _delays_ms(spec: LinkSpec, n: int = N, name: str = "t") -> np.ndarray:
    m = LinkModel(spec, link_rng(0, name))
    return np.array([m.fate(k * MS, 10)[0] - k * MS for k in range(n)], dtype=float) / MS


@pytest.mark.parametrize("jitter, mu4", [
    # mu4: the fourth central moment, for the standard error of the sample variance
    (Jitter("uniform", 2.0, 8.0), 6.0 ** 4 / 80),
    (Jitter("exponential", 3.0), 9 * 3.0 ** 4),
    (Jitter("normal", 2.0), 3 * 2.0 ** 4),
])
def test_jitter_moments(jitter: Jitter, mu4: float) -> None:
    lat = 50.0 if jitter.dist == "normal" else 0.0  # 25 sigma: the clip at 0 never acts
    d = _delays_ms(LinkSpec(latency_ns=round(lat * MS), jitter=jitter)) - lat
    var = jitter.var_ms2()
    # sample mean: standard error sqrt(var / N); sample variance: sqrt((mu4 - var^2) / N)
    assert abs(d.mean() - jitter.mean_ms()) < 5 * math.sqrt(var / N)
    assert abs(d.var() - var) < 5 * math.sqrt((mu4 - var ** 2) / N)


def test_pareto_median() -> None:
    """Lomax(scale s, shape a): the sample median's standard error is 1 / (2 f(m) sqrt N),
    f(m) = (a / s) 2^(-(a + 1) / a) the density at the median m = s (2^(1/a) - 1)."""
    j = Jitter("pareto", 4.0, 2.5)
    d = _delays_ms(LinkSpec(jitter=j))
    f_m = (j.b / j.a) * 2 ** (-(j.b + 1) / j.b)
    assert abs(np.median(d) - j.median_ms()) < 5 / (2 * f_m * math.sqrt(N))
    assert d.min() >= 0


def test_gilbert_elliott_stationary_loss() -> None:
    """Loss indicator Y_k = X_k B_k, X the bad state (a two-state chain whose second
    eigenvalue is lam = 1 - p - r), B Bernoulli(loss_bad). Var Y = pi b (1 - pi b) and
    Cov(Y_0, Y_j) = b^2 pi (1 - pi) lam^j, so the loss ratio's variance is
    (pi b (1 - pi b) + 2 b^2 pi (1 - pi) lam / (1 - lam)) / N."""
    p, r, b = 0.05, 0.25, 0.8
    spec = LinkSpec(burst_p=p, burst_r=r, burst_loss=b)
    m = LinkModel(spec, link_rng(7, "burst"))
    n = 200_000
    lost = sum(not m.fate(k, 10) for k in range(n))
    pi, lam = p / (p + r), 1 - p - r
    var = (pi * b * (1 - pi * b) + 2 * b * b * pi * (1 - pi) * lam / (1 - lam)) / n
    assert spec.expected_loss() == pytest.approx(pi * b)
    assert abs(lost / n - pi * b) < 5 * math.sqrt(var)
    assert m.dropped["burst"] == lost and m.dropped["loss"] == 0
    assert m.arrived == n


def test_random_and_burst_loss_combine() -> None:
    spec = LinkSpec(loss=0.1, burst_p=0.02, burst_r=0.5, burst_loss=1.0)
    pi = 0.02 / 0.52
    assert spec.expected_loss() == pytest.approx(0.1 + 0.9 * pi)


def test_seeded_repeatability() -> None:
    spec = LinkSpec(latency_ns=5 * MS, jitter=Jitter("exponential", 2.0), loss=0.2,
                    burst_p=0.1, burst_r=0.3, duplicate=0.1, reorder=0.1, reorder_ns=MS)

    def fates(seed: int, name: str) -> list[tuple[int, ...]]:
        m = LinkModel(spec, link_rng(seed, name))
        return [m.fate(k * MS, 50) for k in range(2000)]

    assert fates(3, "sensor/1") == fates(3, "sensor/1")
    assert fates(3, "sensor/1") != fates(3, "sensor/2")
    assert fates(3, "sensor/1") != fates(4, "sensor/1")


def test_duplication_and_reordering() -> None:
    """Copies and holds at their configured rates (binomial: 5 sqrt(q (1 - q) / N)); a held
    message is overtaken by the ones arriving within reorder_ms; nothing leaves early."""
    q = 0.1
    m = LinkModel(LinkSpec(latency_ns=2 * MS, duplicate=q, reorder=q, reorder_ns=5 * MS),
                  link_rng(1, "dup"))
    fates = [m.fate(k * MS, 10) for k in range(N)]
    bound = 5 * math.sqrt(q * (1 - q) / N)
    assert abs(sum(len(f) == 2 for f in fates) / N - q) < bound
    assert abs(m.reordered / (N + m.duplicated) - q) < bound  # one draw per copy
    assert all(t >= k * MS for k, f in enumerate(fates) for t in f)
    first = np.array([f[0] for f in fates])
    overtaken = np.flatnonzero(first[:-1] > first[1:])
    assert len(overtaken) and np.all(first[overtaken] - overtaken * MS == 7 * MS)


def test_bandwidth_queue_and_tail_drop() -> None:
    """100-byte messages every 50 ms into 1000 B/s: each takes 100 ms, so the k-th leaves
    at 100 (k + 1) ms while the queue holds; with 300 bytes of queue a message that finds
    more than 300 bytes ahead of it is dropped."""
    m = LinkModel(LinkSpec(bandwidth=1000.0), link_rng(0, "bw"))
    out = [m.fate(k * 50 * MS, 100) for k in range(10)]
    assert [f[0] for f in out] == [100 * (k + 1) * MS for k in range(10)]
    m = LinkModel(LinkSpec(bandwidth=1000.0, queue_bytes=300), link_rng(0, "bw"))
    out = [m.fate(k * 50 * MS, 100) for k in range(40)]
    assert m.dropped["queue"] > 0
    backlog = [max(0, f[0] - 100 * MS - k * 50 * MS) for k, f in enumerate(out) if f]
    assert max(backlog) * 1000 / 1e9 <= 300  # bytes ahead of a message when it was queued


def test_identity_spec_passes_everything_at_once() -> None:
    m = LinkModel(LinkSpec(), link_rng(0, "x"))
    assert LinkSpec().identity and [m.fate(k, 1) for k in range(5)] == [(k,) for k in range(5)]


def test_jam_gate_modes() -> None:
    g = JamGate((JamWindow("j1", 2, "drop", 1.0, 2.0),
                 JamWindow("j2", 2, "delay", 3.0, 4.0, 40.0),
                 JamWindow("j3", 2, "replay", 5.0, 6.0)))
    assert g.extra_ns(0.5, 0.5) == 0 and g.extra_ns(1.5, 1.5) is None
    assert g.extra_ns(3.5, 3.5) == 40 * MS
    assert g.extra_ns(5.5, 5.4) is None  # an authentic one sent in the window: lost
    assert g.extra_ns(5.5, 4.2) == 0  # a replayed old one: on the medium
    assert (g.dropped, g.delayed) == (2, 1)


def test_jam_commands_and_state() -> None:
    w = window_of({"op": "jam", "agent": 2, "mode": "delay", "delay_ms": 30,
                   "duration": 2}, 5, 1.5, "j1")
    assert (w.start_s, w.stop_s, w.delay_ms) == (1.5, 3.5, 30.0)
    assert parse_state(state(2, [w]), 2) == (w,)
    for bad, why in [({"agent": 9}, "agent"), ({"agent": 1, "mode": "x"}, "mode"),
                     ({"agent": 1, "delay_ms": 5}, "delay_ms"),
                     ({"agent": 1, "duration": 99}, "duration"),
                     ({"agent": 1, "what": 1}, "unknown")]:
        with pytest.raises(JamError, match=why):
            window_of(bad, 5, 0.0, "j")
    with pytest.raises(JamError):
        parse_state(b"[1, 2]", 2)
