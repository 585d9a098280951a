"""The capacity suite: the largest N that holds real time at 500 Hz and 1 kHz, < 0.1% misses.

What is measured (the networked runtime, ``hil run``, does not exist yet when this was
written; see the TODO row): one process stepping N agents' core objects at absolute
deadlines, paced by the plant node's Pacer (hil.nodes.pacing, when present):

* ``per-agent objects``: hil.bench.loops.PerAgentLoop, N single-agent plants, gateways'
  triggers, controllers and attack schedules, the code a plant, gateway and controller node
  run per tick, minus codec, HMAC and Zenoh;
* ``vectorised bank``: the simulator's objects for all N at once, one tick per deadline
  (``Simulation.run(dt)``; each call restarts scenario time, so no attack fires: the normal
  mode's cost).

A size holds when fewer than 0.1% of its ticks start more than a period late (the nodes'
definition of a deadline miss, hil.nodes.stats). The baseline of each row is the estimate
from the unpaced cost per tick in a hot loop, measured just before: period / cost. The ratio
achieved / estimated is what sleeping between ticks costs (wake-up latency, cold caches).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from hil.bench.common import Row, Target, no_gc
from hil.bench.loops import PaceStats, PerAgentLoop, paced
from hil.bench.scenarios import generated
from hil.sim.engine import Simulation

SUITE = "capacity"
RATES = (500.0, 1000.0)
MISS_LIMIT = 1e-3
MIN_N = 2  # the smallest generated scenario (a ring needs two agents)
Step = Callable[[int], None]


def _per_agent(n: int, tick_hz: float, seconds: float) -> Step:
    return PerAgentLoop(generated(n, True, seconds, tick_hz)).step


def _vectorised(n: int, tick_hz: float, seconds: float) -> Step:
    sim = Simulation(generated(n, True, seconds, tick_hz))
    dt = 1.0 / tick_hz
    return lambda _k: sim.run(dt, trace=False)  # type: ignore[return-value]


VARIANTS: dict[str, tuple[Callable[[int, float, float], Step], tuple[int, int], int]] = {
    # name: (builder, two sizes for the unpaced cost fit, largest N tried)
    "per-agent objects": (_per_agent, (2, 8), 512),
    "vectorised bank": (_vectorised, (100, 1000), 8192),  # L_s is dense: 8192^2 = 512 MiB
}
QUICK_CAP = 256


def unpaced_cost(build: Callable[[int, float, float], Step], n: int, tick_hz: float) -> float:
    """Seconds per tick of N agents in a hot loop (no sleeping), best of a few short runs."""
    step = build(n, tick_hz, 1.0)
    step(0)
    best = float("inf")
    with no_gc():
        for r in range(5):
            t0 = time.perf_counter()
            for k in range(20):
                step(1 + r * 20 + k)
            best = min(best, (time.perf_counter() - t0) / 20)
    return best


def estimate(build: Callable[[int, float, float], Step], sizes: tuple[int, int],
             tick_hz: float, cap: int) -> int:
    """Largest N the unpaced cost allows, from a linear fit cost(N) = a + b N at two sizes."""
    (n1, n2) = sizes
    c1, c2 = unpaced_cost(build, n1, tick_hz), unpaced_cost(build, n2, tick_hz)
    b = max((c2 - c1) / (n2 - n1), 1e-12)
    a = max(0.0, c1 - b * n1)
    return max(0, min(cap, int((1.0 / tick_hz - a) / b)))


def trial(build: Callable[[int, float, float], Step], n: int, tick_hz: float,
          ticks: int) -> PaceStats:
    """One paced run of N agents for ``ticks`` ticks."""
    step = build(n, tick_hz, ticks / tick_hz)
    step(0)  # first-call costs (compilation, caches) are not a deadline miss
    return paced(lambda k: step(k + 1), tick_hz, ticks)


def holds(st: PaceStats) -> bool:
    return st.miss_fraction < MISS_LIMIT


Found = tuple[int, PaceStats | None, int | None, PaceStats | None]


def search(build: Callable[[int, float, float], Step], tick_hz: float, guess: int, cap: int,
           ticks: int, tol: float, confirm: bool) -> Found:
    """Largest N (>= MIN_N, else 0) that holds, by bracketing around ``guess`` and bisecting.

    Returns (N, its stats, the smallest size seen failing or None, that size's stats).
    Bisection stops when the bracket is within ``tol`` (relative) or one agent. With
    ``confirm`` a failing size is tried a second time and fails only if it fails again: on
    a shared machine one burst of another process's work can cost a trial its few allowed
    misses, and one such accident would otherwise cut the search's answer in half.
    """
    tried: dict[int, PaceStats] = {}

    def ok(n: int) -> bool:
        if n not in tried:
            st = trial(build, n, tick_hz, ticks)
            if confirm and not holds(st):
                st = trial(build, n, tick_hz, ticks)
            tried[n] = st
        return holds(tried[n])

    lo, hi = max(MIN_N, guess // 2), max(MIN_N + 1, min(cap, int(guess * 1.25) + 1))
    while not ok(lo):
        if lo == MIN_N:
            return 0, None, MIN_N, tried[MIN_N]
        hi, lo = lo, max(MIN_N, lo // 2)
    while ok(hi):
        if hi >= cap:
            return hi, tried[hi], None, None
        lo, hi = hi, min(cap, hi * 2)
    while hi - lo > max(1, int(lo * tol)):
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, tried[lo], hi, tried[hi]


def _note(st: PaceStats | None, fail_n: int | None, fail: PaceStats | None) -> str:
    parts = []
    if st is not None:
        parts.append(f"at N: p99 lateness {st.lateness_p99 * 1e6:.0f} us "
                     f"({st.lateness_p99 / st.period:.0%} of period), {st.misses} misses "
                     f"in {st.ticks} ticks, work p50 {st.work_p50 * 1e6:.0f} us")
    if fail is not None:
        parts.append(f"N={fail_n}: {fail.misses} misses")
    if st is not None or fail is not None:
        parts.append((st or fail).pacer)  # type: ignore[union-attr]
    return "; ".join(parts)


def pacing_floor(tick_hz: float, ticks: int) -> Row:
    """The pacer with an empty tick: the misses the machine's load causes by itself."""
    st = paced(lambda _k: None, tick_hz, ticks)
    return Row(SUITE, f"{tick_hz:g} Hz, pacing alone (empty tick)", "% missed",
               100 * st.miss_fraction, None, "", "lower",
               Target("ours", "<", 100 * MISS_LIMIT, "the capacity criterion itself"),
               _note(st, None, None).removeprefix("at N: "))


def run(quick: bool) -> list[Row]:
    seconds, tol = (0.1, 1.0) if quick else (2.0, 0.05)
    rows: list[Row] = []
    for rate in RATES:
        ticks = int(seconds * rate)
        rows.append(pacing_floor(rate, ticks))
        for name, (build, sizes, cap) in VARIANTS.items():
            cap = min(cap, QUICK_CAP) if quick else cap
            guess = estimate(build, sizes, rate, cap)
            n, st, fail_n, fail = search(build, rate, guess, cap, ticks, tol, not quick)
            at_cap = " (the largest size tried)" if fail is None and n else ""
            rows.append(Row(SUITE, f"{rate:g} Hz, {name}, 1 process", "agents", float(n),
                            float(guess), "unpaced estimate (period / hot cost)", "higher",
                            None, _note(st, fail_n, fail) + at_cap))
        rows.append(Row(SUITE, f"{rate:g} Hz, networked (hil run)", "agents", float("nan"),
                        None, "", "higher", Target("ours", ">=", 5.0,
                                                  "issue 3: case A, 5 agents, 1 kHz"),
                        "TODO: hil run / hil/runtime does not exist yet; not measured"))
    return rows
