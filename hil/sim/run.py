"""One ``hil sim`` run: simulate, record, summarise (the imperative shell of the simulator)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from hil.report.metrics import agent_metrics, output_spread, phases_of
from hil.report.summary import build_summary
from hil.report.timing import detector_health
from hil.scenario.load import Scenario
from hil.sim.engine import Simulation
from hil.sim.network import NetworkedSimulation, has_links
from hil.sim.record import to_series, write_mcap


@dataclass
class SimResult:
    summary: dict
    messages: int
    sim_seconds: float


def simulate(sc: Scenario, mcap_path: str | Path | None, duration: float | None = None,
             attacks: bool = True, defense: bool = True, twin: bool = True,
             epoch_ns: int | None = None) -> SimResult:
    """Run the scenario; with ``twin`` also a no-defense copy to measure what defense buys.
    The recording's clock starts at ``epoch_ns`` (default: now, to the millisecond)."""
    if epoch_ns is None:
        epoch_ns = time.time_ns() // 1_000_000 * 1_000_000
    sc.designs  # noqa: B018 - design (and its cache) before the clock starts
    engine = NetworkedSimulation if has_links(sc) else Simulation
    engine(sc).run(sc.dt)  # load the compiled kernels before the clock starts
    t0 = time.perf_counter()
    sim = engine(sc, attacks=attacks, defense=defense)
    trace = sim.run(duration)
    sim_s = time.perf_counter() - t0
    assert trace is not None
    T = float(len(trace.t) * sc.dt)
    ch = to_series(trace, sc, epoch_ns)
    used = sc.attacks if attacks else []
    nodef = None
    if twin and defense and used:
        t2 = engine(sc, attacks=True, defense=False).run(duration)
        assert t2 is not None
        ch2 = to_series(t2, sc)
        agents = list(range(1, sc.n + 1))
        nodef = output_spread(ch2, agents, phases_of([agent_metrics(i, ch2) for i in agents], T))
    messages = 0
    if mcap_path is not None:
        messages = write_mcap(str(mcap_path), trace, sc, {
            "mode": "sim", "seed": sc.seed, "duration_s": T, "tick_hz": sc.cfg.tick_hz,
            "attacks": attacks, "defense": defense, "scenario": sc.name}, epoch_ns)
    extra = {}
    if isinstance(sim, NetworkedSimulation):
        extra = {"links": "sensor and actuator links simulated (hil.sim.network)",
                 "detector_health": detector_health(sim.detector_health(), sc.cfg.tick_hz)}
    summary = build_summary(sc, ch, "sim", T, used, defense, nodef, **extra)
    return SimResult(summary, messages, sim_s)
