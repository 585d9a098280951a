"""summary.json: the same document for ``hil sim`` (mode "sim") and ``hil run`` (mode "hil").

``summarise`` is the scenario-free core (what ``hil report`` falls back to when a recording's
scenario cannot be parsed): it needs only the channels; the agents' designs, when given, add
the MIET bound and the estimate-error bound. ``build_summary`` adds the scenario's facts.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence

import numpy as np

from hil.core.attacks import AttackSpec
from hil.core.design import AgentDesign
from hil.core.detector import SWITCHING, test_mask
from hil.net import keyexpr as kx
from hil.recording.reader import Series
from hil.report import claims as claims_mod
from hil.report.metrics import agent_metrics, event_rates, output_spread, phases_of
from hil.scenario.load import Scenario


def summarise(ch: dict[str, Series], agents: list[int], duration: float,
              designs: Sequence[AgentDesign] | None = None, dt: float | None = None,
              decaying: set[int] | frozenset[int] = frozenset(), defense: bool = True,
              spread_without_defense: dict | None = None, tail_from: float | None = None,
              switch: int = SWITCHING) -> dict:
    """Per-agent rows, output spread, event rates and the claims of one run's channels.

    ``designs[i - 1]`` is agent i's design. ``tail_from``: each agent's event rate is also
    given over [tail_from, duration] (one second after the scenario's last attack ends, in
    attacked and attack-free runs alike, so that the two can be compared).
    """
    grace = {i: designs[i - 1].arm_s for i in agents} if designs is not None else {}
    metrics = [agent_metrics(i, ch, grace_s=grace.get(i, 0.0), switch=switch) for i in agents]
    phases = phases_of(metrics, duration)
    spread = output_spread(ch, agents, phases)
    rates = event_rates(ch, agents, phases)
    miet: dict[int, float] = {}
    bound: dict[int, float] = {}
    if designs is not None:
        miet = {m.id: designs[m.id - 1].miet(m.sigma) for m in metrics if m.sigma}
        bound = {m.id: designs[m.id - 1].trigger.psi * designs[m.id - 1].dt for m in metrics}
    rows = []
    for m in metrics:
        d = m.as_dict()
        d["miet_bound_s"] = miet.get(m.id)
        d["event_rate_after_hz"] = _rate(ch, m.id, tail_from, duration)
        rows.append(d)
    return {
        "agents": rows,
        "output_spread": spread,
        "event_rate_per_agent_hz": rates,
        "claims": claims_mod.evaluate(metrics, spread, rates, miet, bound, set(decaying),
                                      spread_without_defense, defense),
    }


def _rate(ch: dict[str, Series], i: int, a: float | None, b: float) -> float | None:
    meas = ch.get(kx.agent_channel(i, "meas"))
    if a is None or b - a <= 0 or meas is None:
        return None
    return float(((meas.t_sim >= a) & (meas.t_sim < b)).sum() / (b - a))


def tail_start(attacks: list[AttackSpec]) -> float | None:
    """One second after the last (finite) attack window ends."""
    stops = [a.stop for a in attacks if a.when == "time" and np.isfinite(a.stop)]
    return max(stops) + 1.0 if stops else None


def decaying_agents(attacks: list[AttackSpec]) -> set[int]:
    """1-based ids of the agents under a decaying (passivity-preserving) attack."""
    return {a.agent + 1 for a in attacks if a.kind == "decaying"}


def detector_facts(sc: Scenario) -> dict:
    """The detector's form and derived constants, as summary.json and the report show them."""
    det = sc.cfg.detector
    return {"form": det.form, "storage": det.storage, "min_attack": det.min_attack,
            "detect_within_s": det.detect_within_s,
            "arm_s": {str(i + 1): d.arm_s for i, d in enumerate(sc.designs)},
            "noise_bound": {str(i + 1): d.noise_bound for i, d in enumerate(sc.designs)}}


#: The distributions whose versions decide a run's numbers (recorded so it can be reproduced).
SOFTWARE = ("numpy", "scipy", "numba", "cvxpy", "eclipse-zenoh", "cryptography", "mcap")


def software_versions() -> dict[str, str]:
    """hil's, Python's and the numeric and transport libraries' versions, as installed."""
    from importlib import metadata

    import hil

    out = {"hil": hil.__version__, "python": platform.python_version()}
    for name in SOFTWARE:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def build_summary(sc: Scenario, ch: dict[str, Series], mode: str, duration: float,
                  attacks: list[AttackSpec], defense: bool = True,
                  spread_without_defense: dict | None = None, **extra: object) -> dict:
    body = summarise(ch, list(range(1, sc.n + 1)), duration, sc.designs, sc.dt,
                     decaying_agents(attacks), defense, spread_without_defense,
                     tail_start(sc.attacks), test_mask(sc.cfg.detector.switch_on))
    doc = {
        "scenario": sc.name,
        "scenario_path": sc.path,
        "mode": mode,
        "seed": sc.seed,
        "duration_s": duration,
        "tick_hz": sc.cfg.tick_hz,
        "defense": defense,
        "detector": detector_facts(sc),
        "software": software_versions(),
        **extra,
        **body,
    }
    # The in-memory summary is exactly what summary.json holds (string keys, plain types).
    return json.loads(json.dumps(doc))
