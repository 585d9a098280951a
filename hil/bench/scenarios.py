"""Scenarios of any size, generated in memory, for the scaling and capacity benchmarks.

Agents are passive by construction, so the run exercises the normal code path:

* homogeneous: a mass-spring-damper with velocity output, G(s) = s / (s^2 + s + 1), which is
  positive real;
* heterogeneous: 2 or 3 states, A = (S - S^T) - (R R^T + I/2) (so A + A^T < 0) and C = B^T,
  passive with storage x^T x / 2 (the recipe of scenarios/generate.py ``large``). Mixed state
  sizes make the simulator pad, as real heterogeneous scenarios do.

The graph is a directed ring (strongly connected) plus n/2 random chords. Observers use
``method = "place"`` so that the design is milliseconds an agent, and agents are drawn from a
pool of ``TYPES`` models so that 10,000 agents need 16 designs, not 10,000: the design of
an agent depends only on its model and its observer and trigger settings, which agents of
one type share. Everything is seeded: the same call gives the same scenario.
"""

from __future__ import annotations

import functools
import json

import numpy as np

from hil.scenario.load import Scenario, build
from hil.scenario.schema import ScenarioCfg

TYPES = 16
POLES = (-5.0, -6.0, -7.0)


def _homogeneous_type() -> dict[str, object]:
    return {"A": [[0.0, 1.0], [-1.0, -1.0]], "B": [[0.0], [1.0]], "C": [[0.0, 1.0]]}


@functools.lru_cache(maxsize=8)
def _hetero_types(seed: int) -> tuple[dict[str, object], ...]:
    """TYPES passive models (cached: the capacity search builds many scenarios)."""
    rng = np.random.default_rng([seed, 7])
    out: list[dict[str, object]] = []
    while len(out) < TYPES:
        m = 2 + len(out) % 2
        S, R = rng.normal(size=(m, m)), rng.normal(size=(m, m))
        A = (S - S.T) - (R @ R.T + 0.5 * np.eye(m))
        b = rng.normal(size=(m, 1))
        out.append({"A": A.tolist(), "B": b.tolist(), "C": b.T.tolist()})
    return tuple(out)


def ring_chords(n: int, chords: int, rng: np.random.Generator) -> list[list[int]]:
    """1-based edges [j, i] (i listens to j): the ring j -> j + 1 and random chords.

    A single agent has no edge (its graph is trivially strongly connected)."""
    if n == 1:
        return []
    edges = {(j, j % n + 1) for j in range(1, n + 1)}
    target = n + min(chords, n * (n - 1) - n)
    while len(edges) < target:
        j, i = (int(v) for v in rng.integers(1, n + 1, size=2))
        if i != j:
            edges.add((j, i))
    return [list(e) for e in sorted(edges)]


def generated(n: int, hetero: bool = True, duration_s: float = 1.0, tick_hz: float = 1000.0,
              seed: int = 0, attack: bool = True) -> Scenario:
    """A validated scenario of n agents (see the module docstring), built without a file."""
    raw = scenario_table(n, hetero, duration_s, tick_hz, seed, attack)
    cfg = ScenarioCfg.model_validate(raw)
    # The scenario text would be TOML for a file; JSON of the same table is what exists here.
    sc = build(cfg, f"<generated {n} agents>", json.dumps(raw))
    _share_designs(sc, TYPES if hetero else 1)
    return sc


def scenario_table(n: int, hetero: bool = True, duration_s: float = 1.0,
                   tick_hz: float = 1000.0, seed: int = 0,
                   attack: bool = True) -> dict[str, object]:
    """The scenario file's table (as tomllib would return it) of a generated scenario.

    ``attack`` adds a sine attack on agent 1 over the middle third of the run, so the
    detector, the estimator and the switching law all do real work.
    """
    if n < 1:
        raise ValueError(f"a generated scenario needs at least 1 agent, got {n}")
    types = _hetero_types(seed) if hetero else (_homogeneous_type(),)
    rng = np.random.default_rng([seed, n])
    agents = []
    for i in range(n):
        t = types[i % len(types)]
        m = len(t["A"])  # type: ignore[arg-type]
        agents.append({**t, "observer": {"method": "place", "poles": list(POLES[:m])}})
    raw: dict[str, object] = {
        "name": f"generated_{'hetero' if hetero else 'homo'}_{n}",
        "description": "in-memory benchmark scenario (hil.bench.scenarios)",
        "seed": seed, "duration_s": duration_s, "tick_hz": tick_hz,
        "graph": {"edges": ring_chords(n, n // 2, rng)},
        "agents": agents,
        "control": {"K": 1.0, "policy": "hysteresis", "release_s": 0.5},
        "detector": {"form": "windowed", "window_s": 0.05},
        "attacks": ([{"agent": 1, "kind": "sine", "amplitude": 15.0, "omega": 6.0,
                      "start_s": duration_s / 3, "stop_s": 2 * duration_s / 3}]
                    if attack else []),
    }
    return raw


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is JSON-compatible for these texts
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _toml_table(d: dict[str, object], name: str, header: str) -> list[str]:
    """Lines of one table: its scalars, then its sub-tables (arrays of tables last)."""
    lines = [header] if header else []
    lines += [f"{k} = {_toml_value(v)}" for k, v in d.items()
              if not isinstance(v, dict) and not (isinstance(v, list) and v
                                                  and isinstance(v[0], dict))]
    for k, v in d.items():
        path = f"{name}.{k}" if name else k
        if isinstance(v, dict):
            lines += ["", *_toml_table(v, path, f"[{path}]")]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", *_toml_table(item, path, f"[[{path}]]")]
    return lines


def to_toml(table: dict[str, object]) -> str:
    """A scenario table as TOML text (the subset scenario files use; no writer in stdlib)."""
    return "\n".join(_toml_table(table, "", "")) + "\n"


def _share_designs(sc: Scenario, n_types: int) -> None:
    """Design each agent type once and give every agent its type's design.

    Sets the value of the ``Scenario.designs`` cached property, computed exactly as that
    property would (Scenario.design), once per type instead of once per agent (agents of a
    type differ only in their own consensus weight, which the design uses for the defense
    radius it reports, not for any constant the loop runs with).
    """
    pool = [sc.design(i) for i in range(min(n_types, sc.n))]
    sc.__dict__["designs"] = [pool[i % len(pool)] for i in range(sc.n)]
