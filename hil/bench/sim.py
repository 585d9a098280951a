"""The simulator suite: x real time of the paper's cases and the cost per agent-step in N.

Baselines, each measured in the same process right next to ours:

* ``solve_ivp``: scipy's RK45 on the same closed loop without events, i.e. continuous plants,
  continuous observers fed by the true output, the consensus law on yhat and the same attack
  signals, with the matrices taken from the same scenario objects (models, designed H, the
  Laplacian). It is what one would write first to "just simulate the ODE"; it does not
  produce a sample per tick, and it has neither trigger, detector nor switching, so it does
  less work than we do.
* ``per-agent loop``: hil.bench.loops.PerAgentLoop, the same core objects built for one agent
  at a time and stepped in a Python loop over agents (the naive implementation, and what N
  network nodes execute between them). Its trajectory is checked against ours (max |dx|).

Timings are the best of a few repeats (noise on a shared machine only ever adds time). The
suite runs with OpenBLAS on one thread (hil.bench.common.blas_threads): that changes no
result bit, and a dense matrix product on two threads of a loaded two-core machine swung
by 50x between calls (the simulator's consensus law was one, before it became sparse).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from hil.bench.common import Row, Target, blas_threads, no_gc
from hil.bench.loops import PerAgentLoop
from hil.bench.scenarios import generated
from hil.core.controller import Consensus
from hil.scenario import assemble, load_scenario
from hil.scenario.load import Scenario
from hil.sim.engine import Simulation

Array = np.ndarray
SUITE = "sim"
CASES = ("paper_case_a", "paper_case_c")
X_RT_TARGET = Target("ours", ">=", 100.0, "issue 2/7: paper cases >= 100x real time")
N1000_TARGET = Target("ours", ">=", 1.0, "issue 2/7: N = 1000 >= 1x real time at 1 kHz")
FLAT_TARGET = Target("ratio", "<=", 2.0, "issue 2: cost per agent-step roughly flat in N")
IVP_RTOL, IVP_ATOL = 1e-6, 1e-9


def scenario_dir() -> Path:
    """The repository's scenarios/ (editable install), else ./scenarios."""
    here = Path(__file__).resolve().parents[2] / "scenarios"
    return here if here.is_dir() else Path("scenarios")


def best_of(repeats: int, f: Callable[[], object]) -> float:
    """Shortest wall time of ``repeats`` calls of f, with the collector paused."""
    best = float("inf")
    for _ in range(max(1, repeats)):
        with no_gc():
            t0 = time.perf_counter()
            f()
            best = min(best, time.perf_counter() - t0)
    return best


def closed_loop_ode(sc: Scenario) -> tuple[Array, Array, Array]:
    """(M, E, z0) of z' = M z + E u^a(t), z = [x; xhat], the event-free closed loop.

    x' = A x + B (u + u^a), xhat' = A xhat + B u + H C (x - xhat), u = -K (L (x) I_p) C xhat:
    the observer of (observer) with the true output in place of ybar, in normal mode.
    """
    A = sla.block_diag(*[m.A for m in sc.models])
    B = sla.block_diag(*[m.B for m in sc.models])
    C = sla.block_diag(*[m.C for m in sc.models])
    H = sla.block_diag(*[d.gains.H for d in sc.designs])
    F = -sc.cfg.control.K * B @ np.kron(sc.graph.laplacian, np.eye(sc.p)) @ C
    M = np.block([[A, F], [H @ C, A - H @ C + F]])
    E = np.vstack([B, np.zeros_like(B)])
    x0 = np.concatenate(sc.x0)
    return M, E, np.concatenate([x0, np.zeros_like(x0)])


def ivp_run(sc: Scenario, duration: float) -> int:
    """Integrate the event-free closed loop over [0, duration]; returns the f-evaluations."""
    M, E, z0 = closed_loop_ode(sc)
    schedule = assemble.schedule(sc)

    def rhs(t: float, z: Array) -> Array:
        return M @ z + E @ schedule.inject(t).ravel()

    sol = solve_ivp(rhs, (0.0, duration), z0, method="RK45", rtol=IVP_RTOL, atol=IVP_ATOL)
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp failed on {sc.name}: {sol.message}")
    return int(sol.nfev)


def _deviation(sim: Simulation, loop: PerAgentLoop) -> float:
    """Largest |x_vectorised - x_per_agent| over agents and states after the same ticks."""
    return max(float(np.max(np.abs(sim.plants.x[i, : len(x)] - x)))
               for i, x in enumerate(loop.states()))


def paper_case_rows(name: str, quick: bool) -> list[Row]:
    """Ours with and without trace against solve_ivp, and against the per-agent loop."""
    sc = load_scenario(scenario_dir() / f"{name}.toml")
    sc.designs  # noqa: B018 - design (disk-cached search) before any clock starts
    T = 1.0 if quick else sc.duration
    ticks = sc.ticks(T)
    reps = 1 if quick else 3
    nfev: list[int] = []
    ivp = best_of(reps, lambda: nfev.append(ivp_run(sc, T)))
    plain = best_of(reps, lambda: Simulation(sc).run(T, trace=False))
    traced = best_of(reps, lambda: Simulation(sc).run(T, trace=True))
    sim = Simulation(sc)
    sim.run(T, trace=False)
    loop = PerAgentLoop(sc)
    with no_gc():
        t0 = time.perf_counter()
        loop.run(ticks)
        looped = time.perf_counter() - t0
    dev = _deviation(sim, loop)
    span = f"{T:g} s at {sc.cfg.tick_hz:g} Hz, {sc.n} agents"
    ivp_note = f"{span}; wall {{:.3g}} s vs {ivp:.3g} s ({nfev[-1]} f-evals, rtol {IVP_RTOL:g})"
    return [
        Row(SUITE, f"{name} run(trace=False)", "x RT", T / plain, T / ivp,
            "solve_ivp RK45, no events", "higher", X_RT_TARGET, ivp_note.format(plain)),
        Row(SUITE, f"{name} run(trace=True)", "x RT", T / traced, T / ivp,
            "solve_ivp RK45, no events", "higher", X_RT_TARGET, ivp_note.format(traced)),
        Row(SUITE, f"{name} run(trace=False)", "x RT", T / plain, T / looped,
            "per-agent Python loop", "higher", None,
            f"{span}; loop wall {looped:.3g} s; max |dx| vs ours {dev:.2g}"),
    ]


def _cost_per_tick(step: Callable[[int], None], budget_s: float, cap: int) -> tuple[float, int]:
    """Seconds per call of step(ticks) after a calibration: (best per-tick cost, ticks).

    ``step(n)`` runs n ticks. A first short call sizes the timed call to about ``budget_s``
    (at least one tick, at most ``cap``), which bounds every case in time and in count.
    """
    with no_gc():
        t0 = time.perf_counter()
        step(1)
        first = time.perf_counter() - t0
    n = int(min(cap, max(1, budget_s / max(first, 1e-7))))
    return best_of(2 if n > 1 else 1, lambda: step(n)) / n, n


def scaling_rows(quick: bool) -> list[Row]:
    """Cost per agent-step and x real time at 1 kHz for growing N, ours against the loop."""
    sizes = (10, 100) if quick else (10, 100, 1000, 10000)
    budget, loop_budget = (0.2, 0.2) if quick else (1.5, 1.5)
    rows: list[Row] = []
    ours_cost: dict[int, float] = {}
    for n in sizes:
        kinds = [True] if (quick or n > 1000) else [True, False]
        for hetero in kinds:
            sc = generated(n, hetero, duration_s=1.0)
            sim = Simulation(sc)
            ours, ticks = _cost_per_tick(
                lambda k, sim=sim, sc=sc: sim.run(k * sc.dt, trace=False), budget, 2000)
            loop = PerAgentLoop(sc)
            base, lticks = _cost_per_tick(loop.run, loop_budget, 500)
            kind = "hetero" if hetero else "homo"
            if hetero:
                ours_cost[n] = ours
            us, us_b = ours / n * 1e6, base / n * 1e6
            xrt, xrt_b = sc.dt / ours, sc.dt / base
            rows.append(Row(SUITE, f"N={n} {kind}", "µs/agent-step", us, us_b,
                            "per-agent Python loop", "lower", None,
                            f"{xrt:.3g}x RT at 1 kHz (loop {xrt_b:.3g}x); {ticks} ticks timed "
                            f"(loop {lticks})"))
            if n == 1000 and hetero:
                rows.append(Row(SUITE, f"N={n} {kind} at 1 kHz", "x RT", xrt, xrt_b,
                                "per-agent Python loop", "higher", N1000_TARGET,
                                f"{ours * 1e3:.3g} ms per tick"))
            if n == sizes[-1] and hetero:
                rows.append(_consensus_row(sc))
    big, small = sizes[-1], sizes[-2]
    rows.append(Row(SUITE, f"flatness: N={big} vs N={small}", "µs/agent-step",
                    ours_cost[big] / big * 1e6, ours_cost[small] / small * 1e6,
                    f"ours at N={small}", "lower", FLAT_TARGET,
                    "a ratio above 1 means the cost per agent grows with N"))
    return rows


def _consensus_row(sc: Scenario) -> Row:
    """The consensus law u^n = -K L_s yhat at this N, per tick: the engine's sparse kernel
    (hil.core.controller.Consensus) against the dense numpy product a first version would
    write (O(N^2) per tick, and L_s alone is N^2 floats)."""
    L = sc.graph.laplacian
    cons = Consensus(sc.cfg.control.K, L)
    yhat = np.random.default_rng(0).normal(size=(sc.n, sc.p))
    reps = 20 if sc.n <= 1000 else 5
    K = sc.cfg.control.K
    ours = best_of(3, lambda: [cons.apply(yhat) for _ in range(reps)]) / reps
    dense = best_of(3, lambda: [-K * (L @ yhat) for _ in range(reps)]) / reps
    return Row(SUITE, f"consensus -K L yhat, N={sc.n}", "µs/tick", ours * 1e6, dense * 1e6,
               "dense numpy L @ yhat", "lower", None,
               f"{len(cons.data)} non-zeros; dense L is {L.nbytes / 2**20:.0f} MiB")


def run(quick: bool) -> list[Row]:
    """Every row of the suite, with OpenBLAS on one thread (see common.blas_threads)."""
    rows: list[Row] = []
    with blas_threads(1):
        for name in CASES:
            rows += paper_case_rows(name, quick)
        rows += scaling_rows(quick)
    return rows
