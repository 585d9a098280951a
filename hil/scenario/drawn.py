"""A drawn family of scenarios where the paper's assumptions hold, for claims and sweeps.

``draw(seed)`` writes the scenario a user would write (agents, graph, attacks; every other
constant at its default, so that what is measured is the product's design, not a tuning):

* 4 to 8 strictly passive agents with identity storage: A = (S - S^T) - (R R^T + I/2) (so
  A + A^T < 0), B random, C = B^T; 2 to 4 states, p = 1 or 2 inputs and outputs (one p for
  the whole scenario: output consensus needs it);
* a strongly connected digraph: a directed ring plus random chords with weights in
  [0.5, 2]; one seed in two draws it balanced (every edge both ways with one weight);
* attacks on 2 or 3 agents, starting after the detectors' default arming bound
  (``arm_within_s`` = 1.5 s), one of each kind in turn: a step, a ramp of slope at least 1
  per second (the default ``min_attack`` per second), a sine and a random attack, with
  amplitudes from 2 to 6 times ``min_attack``.

Deterministic in ``seed``. ``hil scenarios gen --seed N`` prints or writes it.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray

KINDS = ("step", "ramp", "sine", "random")


def _m(M: Array) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{float(v):.12g}" for v in row) + "]"
                           for row in np.atleast_2d(M)) + "]"


def _agent(rng: np.random.Generator, p: int) -> tuple[Array, Array, Array]:
    m = int(rng.integers(max(2, p), 5))
    S, R = rng.normal(size=(m, m)), rng.normal(size=(m, m))
    A = (S - S.T) - (R @ R.T + 0.5 * np.eye(m))
    while True:
        B = rng.normal(size=(m, p))
        if np.linalg.matrix_rank(B) == p:
            return A, B, B.T


def _edges(rng: np.random.Generator, n: int, balanced: bool) -> list[tuple[int, int, float]]:
    pairs = {(j, j % n + 1) for j in range(1, n + 1)}
    # a balanced graph adds each edge's reverse: its chords are pairs not yet linked either way
    free = [(j, i) for j in range(1, n + 1) for i in range(1, n + 1) if i != j
            and (j, i) not in pairs and not (balanced and ((i, j) in pairs or j > i))]
    chords = min(int(rng.integers(1, n)), len(free))
    for k in rng.choice(len(free), size=chords, replace=False):
        pairs.add(free[int(k)])
    out = []
    for j, i in sorted(pairs):
        w = round(float(rng.uniform(0.5, 2.0)), 3)
        out.append((j, i, w))
        if balanced:
            out.append((i, j, w))
    return out


def _attack(rng: np.random.Generator, agent: int, kind: str) -> str:
    start = round(float(rng.uniform(2.5, 4.0)), 3)
    stop = round(start + float(rng.uniform(1.5, 3.0)), 3)
    amp = round(float(rng.uniform(2.0, 6.0)) * (1 if rng.uniform() < 0.5 else -1), 3)
    lines = [f"agent = {agent}", f'kind = "{kind}"', f"start_s = {start}", f"stop_s = {stop}"]
    if kind == "ramp":
        lines += [f"slope = {round(float(rng.uniform(1.0, 3.0)), 3) * np.sign(amp):g}",
                  f"amplitude = {abs(amp) * 1.5:g}"]
    elif kind == "sine":
        lines += [f"amplitude = {abs(amp):g}", f"omega = {round(float(rng.uniform(1.0, 12.0)), 3)}",
                  f"phase = {round(float(rng.uniform(0, 6.283)), 3)}"]
    elif kind == "random":
        lines += [f"amplitude = {abs(amp):g}", f"hold_s = {round(float(rng.uniform(0.1, 0.5)), 3)}"]
    else:
        lines += [f"amplitude = {amp:g}"]
    return "\n[[attacks]]\n" + "\n".join(lines) + "\n"


def draw(seed: int) -> str:
    """The TOML text of drawn scenario ``seed`` (module docstring)."""
    rng = np.random.default_rng([seed, 22])
    n = int(rng.integers(4, 9))
    p = 1 if rng.uniform() < 0.5 else 2
    balanced = seed % 2 == 0
    models = [_agent(rng, p) for _ in range(n)]
    edges = _edges(rng, n, balanced)
    attacked = sorted(int(v) for v in rng.choice(np.arange(1, n + 1), size=int(rng.integers(2, 4)),
                                                replace=False))
    first = int(rng.integers(0, len(KINDS)))
    attacks = "".join(_attack(rng, a, KINDS[(first + k) % len(KINDS)])
                      for k, a in enumerate(attacked))
    edge_text = "[" + ", ".join(f"[{j}, {i}, {w:g}]" for j, i, w in edges) + "]"
    agents = "".join(f"\n[[agents]]\nA = {_m(A)}\nB = {_m(B)}\nC = {_m(C)}\n"
                     for A, B, C in models)
    graph = "balanced (every edge both ways)" if balanced else "not balanced"
    return f'''name = "drawn_{seed}"
description = """Drawn scenario {seed} (hil.scenario.drawn): {n} strictly passive agents
(A + A' < 0, B = C', {p} input{"s" if p > 1 else ""}) on a strongly connected digraph, {graph};
attacks on agents {attacked}. Every other constant at its default."""
seed = {seed}
duration_s = 10.0
tick_hz = 1000.0

[graph]                    # edges [j, i, w]: agent i listens to agent j with weight w
edges = {edge_text}
{agents}{attacks}'''
