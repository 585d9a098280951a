"""The capacity suite: the largest N that holds real time at 500 Hz and 1 kHz, < 0.1% misses.

Two measurements. The networked one runs ``hil run`` (when it exists) on generated
scenarios of 1, 2, 3, 4, 6, ... agents for a few seconds each and reads, from the run's
summary.json, the plants' and controllers' ticks, deadline misses and lateness (node
health) and every drop: sequence gaps and messages the recorder did not get per link
(senders' counts against the recording), measurements refused as stale. A size holds when
both kinds miss fewer than the limit and nothing was dropped; two limits, 0.1% and 1% (see
networked_rows), each row naming where it saturates and why (the node that fell behind
most, each drop). It stops at the first size failing 1% (after one retry), and is skipped
with --quick. The in-process one steps N agents' core objects in one process at absolute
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

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from hil.bench.common import Row, Target, load_average, no_gc
from hil.bench.loops import PaceStats, PerAgentLoop, paced
from hil.bench.scenarios import generated, scenario_table, to_toml
from hil.sim.engine import Simulation

SUITE = "capacity"
RATES = (500.0, 1000.0)
MISS_LIMIT = 1e-3
#: The networked runs' second, soft real-time limit (see networked_rows).
SOFT_MISS_LIMIT = 1e-2
MIN_N = 1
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
        per_agent = next(r for r in rows[::-1] if "per-agent" in r.case)
        rows += networked_rows(rate, quick, per_agent.ours)
    return rows


# ----- the networked runtime: hil run as a subprocess -----------------------------------

LADDER = (1, 2, 3, 4, 6, 8, 12, 16)
NET_SECONDS = 3.0
NET_TARGET = Target("ours", ">=", 5.0, "issue 3: case A's 5 agents held at 1 kHz (>= 500 Hz)")


@dataclass(frozen=True)
class NetTrial:
    """One ``hil run``: its pacing and every drop, from its summary.json.

    Real time holds when plants and controllers each miss fewer than MISS_LIMIT of their
    ticks and nothing was dropped: no sequence gap and nothing missing from the recording
    (each link's ``lost`` and ``missing``: what the senders counted against what the
    recorder got), no measurement refused as stale (a controller more than the freshness
    window behind). Every drop is counted here and named in the row's note.
    """

    n: int
    ticks: int
    misses: int
    p99_us: float
    controller_misses: int
    controller_ticks: int
    error: str = ""
    #: the node with the largest share of missed ticks, that share, and its tick's work
    #: and lateness p99 (us): work near the period is CPU-bound, lateness alone is wake-ups
    worst: str = ""
    worst_fraction: float = 0.0
    worst_work_p99_us: float = 0.0
    worst_late_p99_us: float = 0.0
    period_us: float = 0.0
    #: CPU time of all the run's nodes over (duration x cores): near 1, the machine is full
    cpu_share: float = 0.0
    #: link key -> (sequence gaps, sent but not recorded)
    drops: tuple[tuple[str, int, int], ...] = ()
    stale: int = 0
    failsafe: int = 0
    recorder_queue: int = 0

    @property
    def lost(self) -> int:
        return sum(g + m for _, g, m in self.drops) + self.stale

    @property
    def miss_fraction(self) -> float:
        """The larger of the plants' and the controllers' shares of missed ticks."""
        if not self.ticks:
            return 1.0
        return max(self.misses / self.ticks, self.controller_misses / max(1, self.controller_ticks))

    def on_time(self, limit: float = MISS_LIMIT) -> bool:
        return self.miss_fraction < limit

    def holds_at(self, limit: float) -> bool:
        return not self.error and self.on_time(limit) and self.lost == 0

    @property
    def holds(self) -> bool:
        return self.holds_at(MISS_LIMIT)

    def why(self) -> str:
        """Where a size saturates: the node that fell behind, and what was dropped."""
        if self.error:
            return self.error
        parts = [f"N={self.n}: plants {self.misses} misses in {self.ticks} ticks (p99 "
                 f"lateness {self.p99_us:.0f} us), controllers {self.controller_misses} in "
                 f"{self.controller_ticks}; the nodes used {self.cpu_share:.0%} of the "
                 f"{os.cpu_count()} cores"]
        if self.worst:
            parts.append(f"{self.worst} fell behind most ({self.worst_fraction:.1%} of its "
                         f"ticks missed; its tick's work p99 {self.worst_work_p99_us:.0f} us, "
                         f"lateness p99 {self.worst_late_p99_us:.0f} us, period "
                         f"{self.period_us:.0f} us)")
        parts += [f"{key}: {g} gaps, {m} not recorded" for key, g, m in self.drops if g or m]
        if self.stale:
            parts.append(f"{self.stale} measurements refused as stale")
        if self.failsafe:
            parts.append(f"{self.failsafe} plant watchdog fail-safes")
        if any(m for _, _, m in self.drops):
            parts.append(f"recorder queue peaked at {self.recorder_queue}")
        return "; ".join(parts)


def _p99(doc: dict, what: str) -> float:
    return float((doc.get(what) or {}).get("p99_us") or 0.0)


def trial_of(n: int, summary: dict) -> NetTrial:
    """The NetTrial of a finished run's summary.json."""
    nodes = summary["nodes"]
    plants = [v for v in nodes.values() if v.get("kind") == "plant"]
    ctrls = [v for v in nodes.values() if v.get("kind") == "controller"]
    shares = {name: v["deadline_misses"] / v["ticks"] for name, v in nodes.items()
              if v.get("ticks")}
    worst = max(shares, key=shares.__getitem__, default="")
    drops = tuple((key, int(st.get("lost") or 0), int(st.get("missing") or 0))
                  for key, st in summary.get("links", {}).items())
    return NetTrial(
        n, sum(p["ticks"] for p in plants), sum(p["deadline_misses"] for p in plants),
        max(_p99(p, "lateness") for p in plants),
        sum(c["deadline_misses"] for c in ctrls), sum(c["ticks"] for c in ctrls),
        worst=worst if shares.get(worst) else "", worst_fraction=shares.get(worst, 0.0),
        worst_work_p99_us=_p99(nodes.get(worst, {}), "work"),
        worst_late_p99_us=_p99(nodes.get(worst, {}), "lateness"),
        period_us=1e6 / float(summary.get("tick_hz") or 1e6),
        cpu_share=sum(float(v.get("cpu_s") or 0.0) for v in nodes.values())
        / (float(summary.get("duration_s") or 1.0) * (os.cpu_count() or 1)),
        drops=drops, stale=sum(int((c.get("rejected") or {}).get("stale", 0)) for c in ctrls),
        failsafe=sum(int(p.get("failsafe_entries", 0)) for p in plants),
        recorder_queue=int(nodes.get("recorder", {}).get("max_queue", 0)))


def hil_run(n: int, tick_hz: float, seconds: float, workdir: Path) -> NetTrial:
    """One ``hil run`` of a generated scenario; stopped by its process group if it hangs.

    ``hil run`` starts (and stops) its router and 3 N + 2 node processes itself; it runs in
    a session of its own so that a hung run can be stopped with every process it started.
    """
    tag = f"{n}-{tick_hz:g}"
    path = workdir / f"generated-{tag}.toml"
    path.write_text(to_toml(scenario_table(n, True, seconds, tick_hz)))
    out = workdir / f"run-{tag}"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli.main", "run", str(path), "-o",
                             str(out), "--duration", str(seconds)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=90 + 3 * seconds)
    except subprocess.TimeoutExpired:
        _stop_group(proc)
        return NetTrial(n, 0, 0, float("nan"), 0, 0, f"N={n}: hil run timed out")
    if proc.returncode != 0:
        return NetTrial(n, 0, 0, float("nan"), 0, 0,
                        f"N={n}: hil run exit {proc.returncode}: {err.strip()[-200:]}")
    try:
        return trial_of(n, json.loads((out / "summary.json").read_text()))
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError) as exc:
        return NetTrial(n, 0, 0, float("nan"), 0, 0, f"N={n}: summary.json unreadable: {exc!r}")


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM the run's process group (the run and its nodes), SIGKILL after 15 s."""
    for sig, wait in ((signal.SIGTERM, 15.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def ladder(tick_hz: float, seconds: float) -> list[NetTrial]:
    """One ``hil run`` per size of LADDER, up to the first that misses SOFT_MISS_LIMIT or
    drops anything (a failing size is run a second time, the better run kept: one burst
    of another process's work on a shared machine must not end the search)."""
    trials: list[NetTrial] = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-run-") as d:
        for n in LADDER:
            t = hil_run(n, tick_hz, seconds, Path(d))
            if not t.holds and not t.error:
                again = hil_run(n, tick_hz, seconds, Path(d))
                t = min((t, again), key=lambda x: (x.lost, x.miss_fraction))
            trials.append(t)
            if not t.holds_at(SOFT_MISS_LIMIT):
                break
    return trials


def largest(trials: list[NetTrial], limit: float) -> tuple[NetTrial | None, NetTrial | None]:
    """(largest size holding ``limit`` below the first that does not, that first one)."""
    best = None
    for t in trials:
        if not t.holds_at(limit):
            return best, t
        best = t
    return best, None


def networked_rows(tick_hz: float, quick: bool, in_process: float) -> list[Row]:
    """Largest N of the ladder whose plants and controllers hold in ``hil run``, at the
    strict limit (MISS_LIMIT, the in-process rows' criterion) and at SOFT_MISS_LIMIT: on
    the 2-core development machine a single agent's 5 processes already miss about 0.1-0.2%
    of their ticks (occasional wake-ups more than a period late), the machine's floor, so
    the strict answer alone says nothing about how the runtime scales."""
    names = [f"{tick_hz:g} Hz, networked (hil run), < {100 * lim:g}% missed"
             for lim in (MISS_LIMIT, SOFT_MISS_LIMIT)]
    if quick:
        why = (f"not run with --quick (each size is a {NET_SECONDS:g} s hil run of "
               "3 N + 2 processes)")
        return [Row(SUITE, name, "agents", float("nan"), None, "", "higher", NET_TARGET, why)
                for name in names]
    trials = ladder(tick_hz, NET_SECONDS)
    load = load_average()
    extra = {"trials": [{**asdict(t), "holds": t.holds, "holds_soft": t.holds_at(SOFT_MISS_LIMIT),
                         "why": t.why()} for t in trials], "loadavg_1min": load}
    rows = []
    for name, limit in zip(names, (MISS_LIMIT, SOFT_MISS_LIMIT), strict=True):
        best, failed = largest(trials, limit)
        parts = []
        if best is not None:
            parts.append(f"at N: plants {best.misses} misses in {best.ticks} ticks, p99 "
                         f"lateness {best.p99_us:.0f} us; controllers "
                         f"{best.controller_misses} misses in {best.controller_ticks}; "
                         f"nothing dropped; nodes' CPU {best.cpu_share:.0%} of the machine")
        parts.append(f"saturates at {failed.why()}" if failed is not None
                     else f"held up to the ladder's top (N={trials[-1].n})")
        parts.append(f"load average {load:.1f}; node health and links of summary.json")
        rows.append(Row(SUITE, name, "agents", float(best.n if best else 0), in_process,
                        "the same agents' core objects in 1 process", "higher", NET_TARGET,
                        "; ".join(parts), extra))
    return rows
